"""Frequency-response and motor-impedance tests on the running controller (START_TEST).

The runtime's side of CEP 2015 sec. 4.3.1 / 4.4 and Kong 2009 sec. V-B, built like CALIBRATE
(controller/identify/controller_calibration.py): START_TEST starts one test in a worker thread on a
`ControllerDut`; each tick the runtime asks `before_tick` whether the procedure's command replaces
the chain's (it never does for these tests: their commands are desired torques and impedances, so
the chain's torque controller and the safety supervisor act on every tick), and reports the tick
with `after_tick`. A fault or a stop of the session aborts the test. The result (bandwidth with its
uncertainty and the FRF, or the fitted coefficients) is kept for STATUS and the `result` query and
written as JSON by the worker (file I/O stays off the loop thread).
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controller import commands
from controller.contract.enums import CharacterizationTest, TestState
from controller.contract.limits import LIMITS
from controller.contract.motion import motion_to_wire
from controller.control.chain import TickOutput
from controller.device.drive_io import DriveFeedback
from controller.errors import CommandRejected, ConfigurationError, GenuError
from controller.identify.controller_dut import ControllerDut, FixtureConfirmation, fixture_name
from controller.identify.dut import (
    DesiredTorque,
    ImposedKneeMotion,
    KneeFixture,
    run_for,
)
from controller.identify.frequency_response import (
    FrfRun,
    ImpedanceTest,
    ImposedChirpSpec,
    impedance_bandwidth,
    torque_bandwidth,
)
from controller.identify.motor_impedance import ImpedanceTestResult, motor_impedance_test
from controller.identify.procedure_drive import enable_when_allowed
from controller.identify.procedure_host import ProcedureHost
from controller.identify.progress import ProgressCallback, scaled
from controller.identify.signals import ChirpSpec

#: Points of the FRF kept in the result payload (log-spaced), enough for a Bode plot.
RESULT_FRF_POINTS = 200


@dataclass(frozen=True, slots=True)
class TestRequest:
    """One START_TEST, its arguments re-validated in the controller."""

    __test__ = False

    test: CharacterizationTest
    chirp: ChirpSpec | None = None  # torque bandwidth: the desired-torque chirp
    gain: float | None = None  # damping (N m s/rad) or stiffness (N m/rad) of the impedance law
    imposed: ImposedChirpSpec | None = None  # damping / stiffness: the imposed angle chirp


def parse_request(args: Mapping[str, Any], *, torque_limit_nm: float, loop_rate_hz: float) -> TestRequest:
    """START_TEST {test, ...}: the paper's protocol by default; every given value range-checked."""
    test = commands.enum_value(args, "test", CharacterizationTest)

    def opt(name: str, default: float, low: float, high: float, unit: str) -> float:
        value = commands.optional_number(args, name, low=low, high=high, unit=unit)
        return default if value is None else value

    try:
        if test is CharacterizationTest.TORQUE_BANDWIDTH:
            default = ChirpSpec()
            paper = min(default.amplitude, torque_limit_nm)
            amplitude = opt("amplitude_nm", paper, 0.1, torque_limit_nm, "N m")
            chirp = _chirp(args, default, amplitude, loop_rate_hz)
            return TestRequest(test, chirp=chirp)
        if test in (CharacterizationTest.DAMPING, CharacterizationTest.STIFFNESS):
            unit = "N m s/rad" if test is CharacterizationTest.DAMPING else "N m/rad"
            gain = commands.number(args, "gain", low=0.1, high=LIMITS.characterization_gain.high, unit=unit)
            base = ImposedChirpSpec()
            amplitude_rad = opt("amplitude_rad", base.amplitude_rad, 0.01, 0.3, "rad")
            imposed = ImposedChirpSpec(
                amplitude_rad=amplitude_rad,
                centre_rad=base.centre_rad,
                chirp=_chirp(args, base.chirp, base.chirp.amplitude, loop_rate_hz),
            )
            return TestRequest(test, gain=gain, imposed=imposed)
    except ConfigurationError as exc:  # a combination ChirpSpec refuses
        raise CommandRejected(str(exc), field="test") from exc
    return TestRequest(test)


def _chirp(args: Mapping[str, Any], default: ChirpSpec, amplitude: float, rate_hz: float) -> ChirpSpec:
    def opt(name: str, fallback: float, low: float, high: float, unit: str) -> float:
        value = commands.optional_number(args, name, low=low, high=high, unit=unit)
        return fallback if value is None else value

    stop = opt("stop_hz", default.stop_hz, 0.5, rate_hz / 5.0, "Hz")
    sweep = opt("sweep_s", default.sweep_s, 1.0, 120.0, "s")
    repetitions = round(opt("repetitions", default.repetitions, 1, 10, ""))
    return ChirpSpec(amplitude=amplitude, start_hz=0.0, stop_hz=stop, sweep_s=sweep, repetitions=repetitions)


def _finite_or_none(value: float) -> float | None:
    """JSON has no NaN: a bandwidth that was not reached travels as null."""
    return value if math.isfinite(value) else None


def frf_payload(run: FrfRun) -> dict[str, Any]:
    """Bandwidth, its uncertainty, the coherence verdict and a log-spaced FRF for plotting."""
    bw = run.bandwidth
    f = run.frf.frequency_hz
    keep = np.flatnonzero(f > 0.0)
    if keep.size > RESULT_FRF_POINTS:
        idx = np.unique(np.geomspace(1, keep.size, RESULT_FRF_POINTS).astype(int) - 1)
        keep = keep[idx]
    return {
        "bandwidth_hz": _finite_or_none(bw.bandwidth_hz),
        "lower_hz": _finite_or_none(bw.lower_hz),
        "upper_hz": _finite_or_none(bw.upper_hz),
        "uncertainty_hz": _finite_or_none(bw.uncertainty_hz),
        "reference_gain": bw.reference_gain,
        "estimator": bw.estimator.value,
        "coherence_ok": bw.coherence_ok,
        "low_coherence_bands_hz": [list(b) for b in bw.low_coherence_bands_hz],
        "repetition_bandwidths_hz": [_finite_or_none(b) for b in bw.repetition_bandwidths_hz],
        "warnings": list(bw.warnings),
        "frequency_hz": f[keep].tolist(),
        "magnitude_db": run.frf.magnitude_db(bw.estimator)[keep].tolist(),
        "phase_deg": run.frf.phase_deg(bw.estimator)[keep].tolist(),
        "coherence": np.nan_to_num(run.frf.coherence[keep], nan=0.0).tolist(),
    }


def impedance_payload(result: ImpedanceTestResult) -> dict[str, Any]:
    """Kong 2009 eq. 35 coefficients a1, a2, a3 of the resistive torque."""
    fit = result.fit
    return {
        "bias_nm": fit.bias_nm,
        "friction_nm": fit.friction_nm,
        "damping_nm_s_per_rad": fit.damping_nm_s_per_rad,
        "residual_rms_nm": fit.residual_rms_nm,
        "points": fit.points,
        "motion_offset_s": result.motion_offset_s,
    }


def store_result(directory: Path, payload: Mapping[str, Any]) -> Path:
    """Write one result atomically as JSON (temporary file + rename)."""
    directory.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(float(payload["finished_unix_s"])))
    path = directory / f"{payload['test']}-{stamp}.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(payload, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path


class ControllerCharacterization(ProcedureHost):
    """One test at a time on the running controller; see the module docstring."""

    def __init__(
        self,
        loop_rate_hz: float,
        *,
        has_reference_torque: bool = False,
        reference_torque: Callable[[], float] | None = None,
        fixture_setter: Callable[[KneeFixture], None] | None = None,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        super().__init__(
            loop_rate_hz, name="characterization", what="test", reference_torque=reference_torque
        )
        self._has_reference = has_reference_torque or reference_torque is not None
        self._confirmation = FixtureConfirmation()
        self._fixture_setter = fixture_setter or self._confirmation
        self._wall = wall_clock
        self._test: CharacterizationTest | None = None
        self._state = TestState.IDLE
        self._results: dict[CharacterizationTest, dict[str, Any]] = {}

    def start(
        self,
        request: TestRequest,
        context: Mapping[str, Any],
        *,
        enable: Callable[[], None],
        disable: Callable[[], None],
        settle_s: float,
        store: Callable[[Mapping[str, Any]], Path],
    ) -> None:
        """Start `request` in a worker thread (called from the loop thread).

        `context` (torque controller, spring, ...) is copied into the result; `settle_s` is waited
        at zero torque after enabling so that the supervisor's enable ramp is over before the test.
        """
        if self._dut is not None:
            raise CommandRejected(f"test={request.test.value}: a {self._test} test is running", field="test")
        dut = ControllerDut(self._rate, self._fixture_setter, has_reference_torque=self._has_reference)
        with self._lock:
            self._test, self._state = request.test, TestState.RUNNING
            self._progress, self._message = 0.0, "starting"
        self._confirmation.reset()
        self._launch(
            dut, functools.partial(self._work, dut, request, dict(context), enable, disable, settle_s, store)
        )

    def confirm_fixture(self) -> bool:
        return self._confirmation.confirm()

    def _aborted(self, reason: str) -> None:
        self._confirmation.cancel(reason)

    def result(self, test: CharacterizationTest) -> dict[str, Any] | None:
        """The newest successful result of `test`, or None."""
        with self._lock:
            found = self._results.get(test)
            return dict(found) if found is not None else None

    # -- the loop thread ------------------------------------------------------------------------------

    def after_tick(
        self,
        out: TickOutput,
        feedback: DriveFeedback,
        sent_rad_per_s: float,
        fault: str | None,
        moving: bool,
    ) -> bool:
        """Report the tick; True once, when the test has ended and the drive stopped."""
        return self._tick_ends_procedure(out, feedback, sent_rad_per_s, fault, moving)

    def status(self) -> dict[str, Any]:
        with self._lock:
            pending = self._confirmation.pending
            test = self._test
            return {
                "test": test.value if test is not None else "",
                "progress": self._progress,
                "message": self._message,
                "state": self._state.value,
                "fixture": fixture_name(pending) if pending is not None else "",
                # What the rig (or the simulated patient) is to impose, for the one who confirms.
                "fixture_motion": (
                    motion_to_wire(pending.motion) if isinstance(pending, ImposedKneeMotion) else None
                ),
                "results": sorted(t.value for t in self._results),
            }

    # -- the worker thread ----------------------------------------------------------------------------

    def _run(self, dut: ControllerDut, request: TestRequest, progress: ProgressCallback) -> dict[str, Any]:
        if request.test is CharacterizationTest.TORQUE_BANDWIDTH:
            chirp = request.chirp or ChirpSpec()
            run = torque_bandwidth(dut, chirp, progress=progress)
            # The top of the sweep: above it the response is noise, which a plot must leave out.
            return frf_payload(run) | {"sweep_stop_hz": chirp.stop_hz}
        if request.test is CharacterizationTest.MOTOR_IMPEDANCE:
            return impedance_payload(motor_impedance_test(dut, progress=progress))
        damping = request.test is CharacterizationTest.DAMPING
        test = ImpedanceTest.DAMPING if damping else ImpedanceTest.STIFFNESS
        assert request.gain is not None
        imposed = request.imposed or ImposedChirpSpec()
        run = impedance_bandwidth(dut, test, request.gain, imposed, progress=progress)
        return frf_payload(run) | {"gain": request.gain, "sweep_stop_hz": imposed.chirp.stop_hz}

    def _work(
        self,
        dut: ControllerDut,
        request: TestRequest,
        context: dict[str, Any],
        enable: Callable[[], None],
        disable: Callable[[], None],
        settle_s: float,
        store: Callable[[Mapping[str, Any]], Path],
    ) -> None:
        name = request.test.value
        try:
            progress = scaled(self._report, 0.0, 0.95)
            dut.apply(DesiredTorque(0.0))
            enable_when_allowed(dut, enable, self._rate)
            progress(0.0, f"{name}: waiting {settle_s:.1f} s for the enable ramp")
            run_for(dut, settle_s)
            payload = self._run(dut, request, progress)
            payload = {"test": name, "finished_unix_s": self._wall(), **context, **payload}
            path = store(payload)
            with self._lock:
                self._results[request.test] = payload | {"stored_in": str(path)}
                self._state, self._progress = TestState.SUCCEEDED, 1.0
                self._message = f"{name}: {_summary(request.test, payload)}; stored on the controller"
        except (GenuError, OSError) as exc:
            with self._lock:
                self._state, self._message = TestState.FAILED, f"{name}: {exc}"
        finally:
            with contextlib.suppress(GenuError):  # aborted: the loop sends zero torque anyway
                dut.apply(DesiredTorque(0.0))
            disable()


def _summary(test: CharacterizationTest, payload: Mapping[str, Any]) -> str:
    if test is CharacterizationTest.MOTOR_IMPEDANCE:
        return (
            f"a1 {payload['bias_nm']:.3g} N m, a2 {payload['friction_nm']:.3g} N m, "
            f"a3 {payload['damping_nm_s_per_rad']:.3g} N m s/rad"
        )
    verdict = "" if payload["coherence_ok"] else " (low coherence: see warnings)"
    bw, spread = payload["bandwidth_hz"], payload["uncertainty_hz"]
    if bw is None:
        return f"bandwidth not reached within the sweep{verdict}"
    return f"bandwidth {bw:.2f} Hz ± {spread or 0.0:.2f} Hz{verdict}"
