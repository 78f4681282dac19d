"""The controller design check that gates ENABLE: computed off the tick, cached, asked at enable.

Before a clinician may enable, the sampled torque loop the controller is about to run (the chosen
torque controller at the configured loop rate, the fixed-load plant of CEP 2015 eq. 14, the 50 Hz
Butterworth on the torque estimate of CEP 2015 sec. 4.1 and the loop's transport delay) must be
stable with at least `min_gain_margin_db` and `min_phase_margin_deg` (controller/control/design_check.py,
dense-grid margins). One check takes tens of milliseconds, far more than a tick, so it never runs
inside one: `prime()` runs it at start-up, before the loop (the runtime primes every kind it can
build), and `request()` hands it to a worker thread when an unknown controller appears while the
loop runs. Results are cached by the controller's
matrices, so switching back to a controller already checked costs nothing.

The delay: the set-point computed in tick k goes out in the RPDO before SYNC k and the drive applies
it at that SYNC (CiA 301 synchronous RPDO); its effect on the spring is first sampled by the TPDO set
answering SYNC k+1, read at tick k+2. Beyond the zero-order hold that is one sample, the default.
A loop whose feedback regularly arrives a tick late has one more (`LoopModel.delay_samples`).
"""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import dataclass, replace
from typing import Any

from controller.control.design_check import DesignCheck, LoopPlant, check_torque_controller
from controller.control.published import TORQUE_FILTER_CUTOFF_HZ, actuator_model
from controller.control.torque import TorqueController
from controller.errors import CommandRejected, ControlDesignError
from controller.modes import TorqueControllerKind

log = logging.getLogger(__name__)

#: Classical minimum margins for a loop that must tolerate model error (Skogestad & Postlethwaite,
#: sec. 2.4: GM > 2 (6 dB), PM > 30 deg), the reference of the CEP 2015 H-infinity design.
MIN_GAIN_MARGIN_DB = 6.0
MIN_PHASE_MARGIN_DEG = 30.0


@dataclass(frozen=True, slots=True)
class LoopModel:
    """The loop the check is run on, besides the controller."""

    plant: LoopPlant
    measurement_cutoff_hz: float | None = TORQUE_FILTER_CUTOFF_HZ
    delay_samples: int = 1
    min_gain_margin_db: float = MIN_GAIN_MARGIN_DB
    min_phase_margin_deg: float = MIN_PHASE_MARGIN_DEG

    @classmethod
    def for_spring(cls, spring_number: int, **overrides: Any) -> LoopModel:
        """CEP 2015 eq. 14 with the Table 3 values of the fitted spring."""
        return replace(cls(plant=LoopPlant(actuator_model(spring_number))), **overrides)


@dataclass(frozen=True, slots=True)
class GateVerdict:
    """A design check and whether it allows enabling; `reason` is what a refusal says."""

    controller: TorqueControllerKind
    loop_rate_hz: float
    delay_samples: int
    check: DesignCheck
    passed: bool
    reason: str
    min_gain_margin_db: float
    min_phase_margin_deg: float

    def as_status(self) -> dict[str, Any]:
        """For STATUS: margins as numbers, None where infinite (the loop never crosses)."""
        c = self.check
        return {
            "state": "passed" if self.passed else "failed",
            "controller": self.controller.value,
            "loop_rate_hz": self.loop_rate_hz,
            "delay_samples": self.delay_samples,
            "stable": c.stable,
            "gain_margin_db": _finite_or_none(c.gain_margin_db),
            "phase_margin_deg": _finite_or_none(c.phase_margin_deg),
            "crossover_hz": _finite_or_none(c.crossover_hz),
            "spectral_radius": _finite_or_none(c.spectral_radius),
            "bandwidth_hz": _finite_or_none(c.bandwidth_hz),
            "min_gain_margin_db": self.min_gain_margin_db,
            "min_phase_margin_deg": self.min_phase_margin_deg,
            "reason": self.reason,
        }


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def verdict_of(
    check: DesignCheck, model: LoopModel, kind: TorqueControllerKind, rate_hz: float
) -> GateVerdict:
    """Judge a check against the model's minimum margins; the reason names the margin and its limit."""
    gm_min, pm_min = model.min_gain_margin_db, model.min_phase_margin_deg
    passed = False
    if not check.stable:
        reason = (
            f"design check: {kind.value} controller {check.reason} (a stable loop needs every "
            "closed-loop pole inside the unit circle, |z| < 1)"
        )
    elif not check.gain_margin_db >= gm_min:
        reason = (
            f"design check: {kind.value} controller gain margin {check.gain_margin_db:.1f} dB is below "
            f"the minimum {gm_min:.1f} dB at {rate_hz:.0f} Hz with {model.delay_samples} sample(s) of delay"
        )
    elif not check.phase_margin_deg >= pm_min:
        reason = (
            f"design check: {kind.value} controller phase margin {check.phase_margin_deg:.1f} deg is below "
            f"the minimum {pm_min:.1f} deg at {rate_hz:.0f} Hz with {model.delay_samples} sample(s) of delay"
        )
    else:
        passed = True
        reason = f"design check: {kind.value} controller {check.reason}"
    return GateVerdict(kind, rate_hz, model.delay_samples, check, passed, reason, gm_min, pm_min)


def _fingerprint(controller: TorqueController) -> bytes:
    """What identifies a controller's loop: its kind, period and both linear paths."""
    parts = [controller.kind.value.encode(), repr(controller.dt_s).encode()]
    for model in (controller.feedback_model(), controller.reference_model()):
        for matrix in (model.A, model.B, model.C, model.D):
            parts.append(repr(matrix.shape).encode())
            parts.append(matrix.tobytes())
    return b"|".join(parts)


class DesignGate:
    """Design checks of torque controllers, computed off the tick and cached (see the module docstring).

    Thread-safety: every method may be called from any thread; the check itself runs in the caller
    (`prime`) or in a worker thread (`request`), never while the lock is held.
    """

    def __init__(self, model: LoopModel) -> None:
        self.model = model
        self._lock = threading.Lock()
        self._done: dict[bytes, GateVerdict] = {}
        self._pending: set[bytes] = set()
        self._keys: dict[int, tuple[TorqueController, bytes]] = {}
        self._idle = threading.Condition(self._lock)

    def _key(self, controller: TorqueController) -> bytes:
        with self._lock:
            known = self._keys.get(id(controller))
            if known is not None and known[0] is controller:
                return known[1]
        key = _fingerprint(controller)
        with self._lock:
            if len(self._keys) > 64:
                self._keys.clear()
            self._keys[id(controller)] = (controller, key)
        return key

    def _compute(self, controller: TorqueController) -> GateVerdict:
        m = self.model
        rate_hz = 1.0 / controller.dt_s
        try:
            check = check_torque_controller(
                controller,
                m.plant,
                delay_samples=m.delay_samples,
                measurement_cutoff_hz=m.measurement_cutoff_hz,
            )
        except ControlDesignError as exc:
            check = DesignCheck(False, math.nan, math.nan, math.nan, str(exc))
        return verdict_of(check, m, controller.kind, rate_hz)

    def prime(self, controller: TorqueController) -> GateVerdict:
        """Check now, in the calling thread (start-up, before the loop), and cache the result."""
        key = self._key(controller)
        with self._lock:
            cached = self._done.get(key)
        if cached is not None:
            return cached
        verdict = self._compute(controller)
        with self._lock:
            self._done[key] = verdict
        log.info("%s", verdict.reason)
        return verdict

    def request(self, controller: TorqueController) -> None:
        """Make sure a check of `controller` is cached or under way; returns at once."""
        key = self._key(controller)
        with self._lock:
            if key in self._done or key in self._pending:
                return
            self._pending.add(key)

        def work() -> None:
            try:
                verdict = self._compute(controller)
            except Exception:  # a worker must never die silently: the refusal says so
                log.exception("design check failed to run")
                check = DesignCheck(False, math.nan, math.nan, math.nan, "the design check could not run")
                verdict = verdict_of(check, self.model, controller.kind, 1.0 / controller.dt_s)
            with self._idle:
                self._done[key] = verdict
                self._pending.discard(key)
                self._idle.notify_all()
            log.info("%s", verdict.reason)

        threading.Thread(target=work, name="design-check", daemon=True).start()

    def verdict(self, controller: TorqueController) -> GateVerdict | None:
        """The cached verdict, or None while it is being computed (or was never asked for)."""
        key = self._key(controller)
        with self._lock:
            return self._done.get(key)

    def wait_idle(self, timeout_s: float) -> bool:
        """Block until no check is under way (start-up helpers and tests); False on timeout."""
        with self._idle:
            return self._idle.wait_for(lambda: not self._pending, timeout_s)

    def require_enable(self, controller: TorqueController) -> GateVerdict:
        """The verdict if it allows enabling; CommandRejected (field "torque_controller") otherwise."""
        verdict = self.verdict(controller)
        if verdict is None:
            self.request(controller)
            raise CommandRejected(
                f"design check of the {controller.kind.value} controller is still running: enable again "
                "in a moment",
                field="torque_controller",
            )
        if not verdict.passed:
            raise CommandRejected(f"cannot enable: {verdict.reason}", field="torque_controller")
        return verdict
