"""Fast construction of the frozen records a control tick produces.

A frozen slots dataclass sets each field through `object.__setattr__` in its generated `__init__`
(the class's own `__setattr__` refuses writes), which costs several times a plain attribute store:
for the 56 fields the lockstep path once built every tick it was about a sixth of the tick. `builder(cls)`
returns a constructor taking the same arguments as `cls` (positional or by name, all required)
that fills a layout-identical mutable twin with plain stores and then re-labels the object as `cls`
(`__class__` assignment, which CPython allows between classes with the same slots). The result is
an ordinary, frozen instance of `cls`: equal to, and hashing like, one built by `cls(...)`.

Only for records without `__post_init__` (nothing to validate; `builder` refuses the others).
Every field must be given: defaults are not applied.

A class compiled by mypyc (controller/compiled.py) is returned as it is: its constructor is native
code already, and its instances have no slots to re-label.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, TypeVar

T = TypeVar("T")


def builder(cls: type[T]) -> Callable[..., T]:
    """A fast constructor for the frozen slots dataclass `cls` (see the module docstring)."""
    if not (dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen):  # type: ignore[attr-defined]
        raise TypeError(f"{cls.__name__}: not a frozen dataclass")
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"{cls.__name__}: has __post_init__; its checks would be skipped")
    if "__mypyc_attrs__" in cls.__dict__:
        return cls
    slots = cls.__dict__.get("__slots__")
    if slots is None:
        raise TypeError(f"{cls.__name__}: must be a slots dataclass")
    names = tuple(f.name for f in dataclasses.fields(cls))
    if tuple(slots) != names:
        raise TypeError(f"{cls.__name__}: slots {slots} differ from the fields {names}")
    twin = type(f"_{cls.__name__}Twin", (), {"__slots__": names})
    params = ", ".join(names)
    body = "".join(f"    o.{n} = {n}\n" for n in names)
    # `_twin()` (no __init__ of its own) is cheaper than object.__new__(_twin).
    source = f"def build({params}):\n    o = _twin()\n{body}    o.__class__ = _cls\n    return o\n"
    namespace: dict[str, Any] = {"_twin": twin, "_cls": cls}
    exec(source, namespace)  # generated from the dataclass field names
    build: Callable[..., T] = namespace["build"]
    build.__qualname__ = build.__name__ = f"build_{cls.__name__}"
    build.__doc__ = f"Construct a {cls.__name__} (fast path; same arguments as the class)."
    return build
