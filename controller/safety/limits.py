"""Safety limits: the device's, narrowed per patient, with the thresholds of every watchdog.

Every value is validated when the limits are built; a bad value raises CommandRejected naming the
field and its limit, so a SET_LIMITS command from the console is refused with a readable reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from controller.contract.orthosis import ORTHOSIS
from controller.errors import CommandRejected
from controller.settings import (
    DEVICE_KNEE_MAX_RAD,
    DEVICE_KNEE_MIN_RAD,
    DEVICE_KNEE_SPEED_LIMIT_RAD_PER_S,
    DEVICE_TORQUE_LIMIT_NM,
    ControllerSettings,
)

#: Worm gear ratio N (CEP 2015 sec. 3).
GEAR_RATIO = ORTHOSIS.gear_ratio  # controller/contract/orthosis.py
MOTOR_COUNTS_PER_REV = ORTHOSIS.motor_counts_per_rev
OUTPUT_COUNTS_PER_REV = ORTHOSIS.knee_counts_per_rev
#: Maxon RE 40 maximum speed (CEP 2015 sec. 3).
MOTOR_MAX_SPEED_RPM = ORTHOSIS.motor_max_speed_rpm
MOTOR_MAX_SPEED_RAD_PER_S = ORTHOSIS.motor_max_speed_rad_per_s
#: Worm-gear backlash amplitude, rad (CEP 2015 sec. 3.1, Fig. 7d).
BACKLASH_RAD = 0.0044
#: Torque the springs are built to carry: the 15 N m requirement times the 1.8 stress safety
#: factor of the FEM design (CEP 2015 sec. 3.1).
SPRING_TORQUE_CAPACITY_NM = DEVICE_TORQUE_LIMIT_NM * 1.8
#: Measured stiffness per spring, N m/rad: (extension, compression) (CEP 2015 Table 2).
SPRING_STIFFNESS_NM_PER_RAD: dict[int, tuple[float, float]] = {
    s.number: (s.stiffness_extension_nm_per_rad, s.stiffness_compression_nm_per_rad) for s in ORTHOSIS.springs
}
#: Fastest a human can move the knee, used only to size the output-encoder jump threshold
#: (well above gait's peak knee speed of about 6 rad/s).
HUMAN_KNEE_SPEED_MAX_RAD_PER_S = 15.0
#: Jump thresholds sit this far above the fastest physically possible motion per tick.
JUMP_MARGIN = 1.5

#: Motor torque constant, N m/A: maxon RE 40 (CEP 2015 Table 3 prints 0.03).
MOTOR_TORQUE_CONSTANT_NM_PER_A = 0.0302
#: Rotor and worm inertia at the motor shaft, kg m^2: J_eq = 0.47 kg m^2 at the worm wheel
#: (CEP 2015 Table 3) divided by N^2.
MOTOR_SIDE_INERTIA_KG_M2 = 0.47 / GEAR_RATIO**2
#: How long (s) the motor must load the spring with too little current before the spring counts as
#: broken: 10 ticks at 200 Hz, a quarter of the loading phase of a 1 Hz torque sine.
SPRING_CHECK_WINDOW_S = 0.05


def spring_deflection_range_rad(spring: int) -> tuple[float, float]:
    """(min, max) deflection an intact spring can show: capacity / stiffness plus the backlash.

    Positive deflection compresses the spring (stiffer, CEP 2015 Table 2). Anything beyond means a
    broken spring or an encoder fault.
    """
    if spring not in SPRING_STIFFNESS_NM_PER_RAD:
        raise CommandRejected(f"spring={spring}: must be one of 1, 2, 3", field="spring")
    k_extension, k_compression = SPRING_STIFFNESS_NM_PER_RAD[spring]
    return (
        -(SPRING_TORQUE_CAPACITY_NM / k_extension + BACKLASH_RAD),
        SPRING_TORQUE_CAPACITY_NM / k_compression + BACKLASH_RAD,
    )


def knee_speed_to_motor_rad_per_s(knee_speed_rad_per_s: float) -> float:
    """Motor shaft speed at which the worm wheel turns at `knee_speed_rad_per_s` (omega_m = N omega_ww)."""
    return knee_speed_rad_per_s * GEAR_RATIO


@dataclass(frozen=True, slots=True)
class PatientLimits:
    """Per-patient narrowing of the configured limits; None keeps the configured value."""

    torque_limit_nm: float | None = None
    knee_min_rad: float | None = None
    knee_max_rad: float | None = None
    knee_speed_limit_rad_per_s: float | None = None


@dataclass(frozen=True, slots=True)
class SafetyLimits:
    """Every threshold the supervisor checks, in SI units (counts and ticks where the drive counts)."""

    torque_limit_nm: float
    measured_torque_trip_nm: float
    device_knee_min_rad: float
    device_knee_max_rad: float
    knee_min_rad: float
    knee_max_rad: float
    knee_speed_limit_rad_per_s: float
    motor_velocity_limit_rad_per_s: float
    deflection_min_rad: float
    deflection_max_rad: float
    motor_jump_counts: int
    output_jump_counts: int
    range_taper_rad: float = 0.05
    patient_range_margin_rad: float = 0.1
    device_range_margin_rad: float = 0.02
    frozen_window_s: float = 0.1
    frozen_min_command_rad_per_s: float = 10.5  # about 100 rpm
    max_consecutive_overruns: int = 3
    max_stale_ticks: int = 5
    drive_heartbeat_timeout_s: float = 0.3
    console_timeout_s: float = 1.0
    backend_timeout_s: float = 2.0
    enable_ramp_s: float = 1.0
    stop_ramp_s: float = 0.5
    loop_period_s: float = 0.005
    #: A TPDO set not in by this long after its SYNC counts as missing; read sooner, it is not judged.
    pdo_answer_window_s: float = 0.0025
    #: Spring consistency check (docs/safety.md): evaluated while the motor loads the spring beyond
    #: this torque at this speed or more; trips when the motor-side torque stays below the fraction
    #: of the spring torque for this many consecutive loading samples.
    spring_check_min_torque_nm: float = 3.0
    spring_check_min_speed_rad_per_s: float = 10.5  # about 100 rpm
    spring_check_fraction: float = 0.5
    spring_check_samples: int = 10

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not math.isfinite(value):
                _reject(f.name, value, "must be a finite number")
        self._check_torque()
        self._check_range()
        self._check_speed()
        self._check_watchdogs()

    def _check_torque(self) -> None:
        if not 0.0 < self.torque_limit_nm <= DEVICE_TORQUE_LIMIT_NM:
            _reject("torque_limit_nm", self.torque_limit_nm, f"must lie in (0, {DEVICE_TORQUE_LIMIT_NM}] N m")
        if not self.torque_limit_nm < self.measured_torque_trip_nm <= SPRING_TORQUE_CAPACITY_NM:
            _reject(
                "measured_torque_trip_nm",
                self.measured_torque_trip_nm,
                f"must lie in ({self.torque_limit_nm}, {SPRING_TORQUE_CAPACITY_NM}] N m "
                "(above the torque limit, within the spring's capacity)",
            )
        if not -0.5 < self.deflection_min_rad < 0.0:
            _reject("deflection_min_rad", self.deflection_min_rad, "must lie in (-0.5, 0) rad")
        if not 0.0 < self.deflection_max_rad < 0.5:
            _reject("deflection_max_rad", self.deflection_max_rad, "must lie in (0, 0.5) rad")

    def _check_range(self) -> None:
        low, high = self.device_knee_min_rad, self.device_knee_max_rad
        if not DEVICE_KNEE_MIN_RAD <= low < high <= DEVICE_KNEE_MAX_RAD:
            _reject(
                "device_knee_min_rad",
                self.device_knee_min_rad,
                f"the device range [{self.device_knee_min_rad}, {self.device_knee_max_rad}] rad must lie "
                f"inside the mechanism's [{DEVICE_KNEE_MIN_RAD}, {DEVICE_KNEE_MAX_RAD}] rad",
            )
        if not self.device_knee_min_rad <= self.knee_min_rad:
            _reject("knee_min_rad", self.knee_min_rad, f"must be at least {self.device_knee_min_rad} rad")
        if not self.knee_max_rad <= self.device_knee_max_rad:
            _reject("knee_max_rad", self.knee_max_rad, f"must be at most {self.device_knee_max_rad} rad")
        if not self.knee_max_rad - self.knee_min_rad > 2.0 * self.range_taper_rad:
            _reject(
                "knee_max_rad",
                self.knee_max_rad,
                f"must exceed knee_min_rad={self.knee_min_rad} by more than twice "
                f"range_taper_rad={self.range_taper_rad} rad",
            )
        if not 0.0 <= self.range_taper_rad <= 0.2:
            _reject("range_taper_rad", self.range_taper_rad, "must lie in [0, 0.2] rad")
        if not 0.0 < self.patient_range_margin_rad <= 0.3:
            _reject("patient_range_margin_rad", self.patient_range_margin_rad, "must lie in (0, 0.3] rad")
        if not 0.0 < self.device_range_margin_rad <= 0.1:
            _reject("device_range_margin_rad", self.device_range_margin_rad, "must lie in (0, 0.1] rad")

    def _check_speed(self) -> None:
        if not 0.0 < self.knee_speed_limit_rad_per_s <= DEVICE_KNEE_SPEED_LIMIT_RAD_PER_S:
            _reject(
                "knee_speed_limit_rad_per_s",
                self.knee_speed_limit_rad_per_s,
                f"must lie in (0, {DEVICE_KNEE_SPEED_LIMIT_RAD_PER_S}] rad/s",
            )
        if not 0.0 < self.motor_velocity_limit_rad_per_s <= MOTOR_MAX_SPEED_RAD_PER_S:
            _reject(
                "motor_velocity_limit_rad_per_s",
                self.motor_velocity_limit_rad_per_s,
                f"must lie in (0, {MOTOR_MAX_SPEED_RAD_PER_S:.1f}] rad/s (RE 40 maximum speed)",
            )

    def _check_watchdogs(self) -> None:
        bounds: tuple[tuple[str, float, float], ...] = (
            ("frozen_window_s", 0.0, 1.0),
            ("frozen_min_command_rad_per_s", 0.0, 210.0),
            ("drive_heartbeat_timeout_s", 0.0, 1.0),
            ("console_timeout_s", 0.0, 5.0),
            ("backend_timeout_s", 0.0, 10.0),
            ("stop_ramp_s", 0.0, 1.0),
            ("loop_period_s", 0.0009, 0.011),
            ("spring_check_min_torque_nm", 0.5, DEVICE_TORQUE_LIMIT_NM),
            ("spring_check_min_speed_rad_per_s", 1.0, 210.0),
            ("spring_check_fraction", 0.0, 1.0),
        )
        for name, low, high in bounds:
            value = getattr(self, name)
            if not low < value <= high:
                _reject(name, value, f"must lie in ({low}, {high}]")
        if not 0.0 < self.pdo_answer_window_s < self.loop_period_s:
            _reject(
                "pdo_answer_window_s",
                self.pdo_answer_window_s,
                f"must lie in (0, loop_period_s={self.loop_period_s}) s: "
                "an on-time tick must judge its feedback",
            )
        if not 1.0 <= self.enable_ramp_s <= 10.0:
            _reject(
                "enable_ramp_s", self.enable_ramp_s, "must lie in [1, 10] s: torque returns over at least 1 s"
            )
        int_bounds: tuple[tuple[str, int, int], ...] = (
            ("motor_jump_counts", 1, 1_000_000),
            ("output_jump_counts", 1, 10_000),
            ("max_consecutive_overruns", 1, 100),
            ("max_stale_ticks", 1, 100),
            ("spring_check_samples", 1, 1000),
        )
        for name, ilow, ihigh in int_bounds:
            ivalue = getattr(self, name)
            if not isinstance(ivalue, int) or not ilow <= ivalue <= ihigh:
                _reject(name, ivalue, f"must be an integer in [{ilow}, {ihigh}]")

    @classmethod
    def from_settings(
        cls, settings: ControllerSettings, patient: PatientLimits | None = None
    ) -> SafetyLimits:
        """The configured limits, narrowed by the patient's; a patient may only narrow, never widen."""
        patient = patient or PatientLimits()
        torque = _narrow("torque_limit_nm", patient.torque_limit_nm, settings.torque_limit_nm, upper=True)
        knee_min = _narrow("knee_min_rad", patient.knee_min_rad, settings.knee_min_rad, upper=False)
        knee_max = _narrow("knee_max_rad", patient.knee_max_rad, settings.knee_max_rad, upper=True)
        speed = _narrow(
            "knee_speed_limit_rad_per_s",
            patient.knee_speed_limit_rad_per_s,
            settings.knee_speed_limit_rad_per_s,
            upper=True,
        )
        deflection_min, deflection_max = spring_deflection_range_rad(settings.spring)
        tick_s = 1.0 / settings.loop_rate_hz
        motor_counts_per_tick = MOTOR_MAX_SPEED_RPM / 60.0 * MOTOR_COUNTS_PER_REV * tick_s
        output_counts_per_tick = (
            HUMAN_KNEE_SPEED_MAX_RAD_PER_S / (2.0 * math.pi) * OUTPUT_COUNTS_PER_REV * tick_s
        )
        return cls(
            torque_limit_nm=torque,
            # Trips on the measured torque a little above the commanded limit, so that tracking
            # overshoot does not stop a session but a patient or a fault overloading the knee does.
            measured_torque_trip_nm=min(torque + max(1.0, 0.2 * torque), SPRING_TORQUE_CAPACITY_NM),
            device_knee_min_rad=settings.knee_min_rad,
            device_knee_max_rad=settings.knee_max_rad,
            knee_min_rad=knee_min,
            knee_max_rad=knee_max,
            knee_speed_limit_rad_per_s=speed,
            motor_velocity_limit_rad_per_s=min(
                knee_speed_to_motor_rad_per_s(speed), MOTOR_MAX_SPEED_RAD_PER_S
            ),
            deflection_min_rad=deflection_min,
            deflection_max_rad=deflection_max,
            motor_jump_counts=max(2, math.ceil(JUMP_MARGIN * motor_counts_per_tick)),
            output_jump_counts=max(3, math.ceil(JUMP_MARGIN * output_counts_per_tick)),
            console_timeout_s=settings.console_timeout_s,
            loop_period_s=tick_s,
            # The EPOS answers a SYNC with both TPDOs within a fraction of a millisecond at 1 Mbit/s; an
            # on-time tick reads about a period after the SYNC, a catch-up tick after a late one reads
            # at once and says nothing about the drive.
            pdo_answer_window_s=0.5 * tick_s,
            spring_check_samples=max(1, math.ceil(SPRING_CHECK_WINDOW_S / tick_s - 1e-9)),
        )


def _narrow(name: str, patient_value: float | None, configured: float, *, upper: bool) -> float:
    """The patient's value if it narrows the configured one; CommandRejected if it would widen it."""
    if patient_value is None:
        return configured
    if not math.isfinite(patient_value):
        _reject(name, patient_value, "must be a finite number")
    if upper and patient_value > configured:
        _reject(name, patient_value, f"may not exceed the configured {configured}")
    if not upper and patient_value < configured:
        _reject(name, patient_value, f"may not be below the configured {configured}")
    return float(patient_value)


def _reject(name: str, value: object, rule: str) -> None:
    raise CommandRejected(f"{name}={value!r}: {rule}", field=name)
