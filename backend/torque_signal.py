"""The desired-torque signal of a torque-tracking session, as the console sends it.

Sine (CEP 2015 Fig. 19: 6 N m at 0.1 Hz), up-down linear chirp (CEP 2015 Fig. 14: 5 N m,
0 -> 20 -> 0 Hz in 20 s, repeated 4 times) and step. The bounds are the controller's
(controller/control/torque_signals.py), checked here first so that bad input is a 422 naming the field;
the controller checks them again. `controller_args` is what SET_MODE's `signal` takes.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictFloat, model_validator

from backend.text_fields import JsonInt
from controller.contract.limits import LIMITS

MAX_SIGNAL_FREQUENCY_HZ = LIMITS.torque_signal_frequency_hz.high
DEVICE_TORQUE_LIMIT_NM = LIMITS.torque_amplitude_nm.high

_CONFIG = ConfigDict(extra="forbid", allow_inf_nan=False)


class SineSignal(BaseModel):
    model_config = _CONFIG

    kind: Literal["sine"]
    amplitude_nm: StrictFloat = Field(gt=0.0, le=DEVICE_TORQUE_LIMIT_NM)
    frequency_hz: StrictFloat = Field(gt=0.0, le=MAX_SIGNAL_FREQUENCY_HZ)
    offset_nm: StrictFloat = Field(default=0.0, ge=-DEVICE_TORQUE_LIMIT_NM, le=DEVICE_TORQUE_LIMIT_NM)

    @model_validator(mode="after")
    def _peak_within_device(self) -> SineSignal:
        if abs(self.offset_nm) + self.amplitude_nm > DEVICE_TORQUE_LIMIT_NM:
            raise ValueError(
                f"offset_nm: |offset_nm| + amplitude_nm = {abs(self.offset_nm) + self.amplitude_nm:g} N m"
                f" exceeds the device limit {DEVICE_TORQUE_LIMIT_NM:g} N m"
            )
        return self

    def peak_nm(self) -> float:
        return abs(self.offset_nm) + self.amplitude_nm


class ChirpSignal(BaseModel):
    model_config = _CONFIG

    kind: Literal["chirp"]
    amplitude_nm: StrictFloat = Field(default=5.0, gt=0.0, le=DEVICE_TORQUE_LIMIT_NM)
    start_frequency_hz: StrictFloat = Field(default=0.0, ge=0.0, le=MAX_SIGNAL_FREQUENCY_HZ)
    peak_frequency_hz: StrictFloat = Field(default=20.0, gt=0.0, le=MAX_SIGNAL_FREQUENCY_HZ)
    sweep_s: StrictFloat = Field(default=20.0, ge=0.1, le=600.0)
    repeats: JsonInt = Field(default=4, ge=1, le=100)

    def peak_nm(self) -> float:
        return self.amplitude_nm


class StepSignal(BaseModel):
    model_config = _CONFIG

    kind: Literal["step"]
    amplitude_nm: StrictFloat = Field(ge=-DEVICE_TORQUE_LIMIT_NM, le=DEVICE_TORQUE_LIMIT_NM)
    start_s: StrictFloat = Field(default=0.0, ge=0.0, le=600.0)

    def peak_nm(self) -> float:
        return abs(self.amplitude_nm)


TorqueSignalIn = Annotated[SineSignal | ChirpSignal | StepSignal, Field(discriminator="kind")]


def controller_args(signal: SineSignal | ChirpSignal | StepSignal) -> dict[str, Any]:
    """The `signal` object of SET_MODE {mode: "torque_tracking", signal: {...}}."""
    return signal.model_dump(mode="json")
