"""One control tick, from the drive's measurement to the motor velocity set-point.

Per-tick data flow (CEP 2015 sec. 4, Fig. 9-11):

    DriveMeasurement (SI, controller/control/drive_units.py: motor and knee angle [rad], motor
      │  velocity [rad/s], current [A], statusword)
      │  sensing.TorqueSensing: theta_m, theta_ww = theta_m/N, theta_l, deflection with backlash
      │  compensation, tau_l = k_s(theta_ww - theta_l) by direction, 50 Hz Butterworth, knee velocity
      ▼
    SensedState
      │  gait_phase: progress 0..1 and Perry phase, from the reference timing (TimedGaitPhase) or
      │  estimated from the knee angle and velocity (OnlineGaitPhase)
      ▼
    mode (ControlMode):
      TRANSPARENT          tau_d = 0
      TORQUE_TRACKING      tau_d = sine / chirp / step generator (torque_signals.py)
      FIXED_IMPEDANCE      constant k_v, b_v about the gait trajectory or an angle
      VARIABLE_IMPEDANCE   schedule.ScheduleFollower: k_v, b_v, theta_d per phase, ramped transitions
                           (online timing: theta_d = knee while the estimator is not locked on)
      POSITION_HOLD        stiff spring about the knee angle held when the mode was entered
      │  engagement: a spring that starts with the knee far from theta_d takes theta_d from the knee
      │  into the mode's reference at a bounded speed (engagement.py)
      │  impedance law tau_d = k_v(theta_d - theta) + b_v(dtheta_d - dtheta)   (CEP 2015 eq. 17)
      │  mode changes blend tau_d from its previous value over `mode_transition_s` (no torque step)
      │  optional `desired_torque_limiter` hook: the safety supervisor clamps tau_d here
      ▼
    tau_d ─► torque controller (H-infinity K(z), PI or Kong DOB; torque.py) ─► omega_m^d [rad/s]
      ▼
    TickOutput (every channel of link.messages.TelemetrySample the chain knows)

The chain does no safety limiting of its own beyond the torque controller's motor-speed saturation:
the supervisor (controller/safety) reads `TickOutput.desired_torque_nm` and
`motor_velocity_command_rad_per_s`, clamps them, and reports an overridden set-point back with
`applied_command()` so the torque controller continues bumplessly from what was really sent. The
chain sees SI only, in and out: the drive layer turns the set-point into the drive's units
(controller/control/drive_units.py).
While disabled the chain keeps sensing and estimating and outputs 0; enabling aligns the torque
controller with that 0, blends tau_d in from zero (no jump) and starts the online gait estimate afresh.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from mypy_extensions import mypyc_attr

from controller.contract.enums import GaitTiming
from controller.control.engagement import ENGAGEMENT_SPEED_RAD_PER_S, Engagement
from controller.control.gait_phase import OnlineGaitPhase, TimedGaitPhase
from controller.control.gait_reference import GaitReference, phase_at
from controller.control.impedance import ImpedanceParameters, impedance_torque_nm
from controller.control.schedule import ScheduleFollower, StiffnessSchedule
from controller.control.sensing import SensedState, TorqueSensing
from controller.control.torque import TorqueController
from controller.control.torque_signals import TorqueSignal
from controller.errors import CommandRejected, ConfigurationError
from controller.modes import ControlMode, GaitPhase, TorqueControllerKind
from controller.records import builder

if TYPE_CHECKING:  # the per-tick record only types the chain: no import of device/ at run time
    from controller.control.drive_units import DriveMeasurement

#: Position hold: the paper's stiffest stiffness-control trial (CEP 2015 Table 5, 60 N m/rad) with a
#: little damping to settle.
POSITION_HOLD_STIFFNESS_NM_PER_RAD = 60.0
POSITION_HOLD_DAMPING_NM_S_PER_RAD = 1.0


# Module constants for the tick's identity tests (cheaper than an enum attribute lookup per tick).
_ONLINE = GaitTiming.ONLINE
_TORQUE_TRACKING = ControlMode.TORQUE_TRACKING
_TRANSPARENT = ControlMode.TRANSPARENT
_VARIABLE_IMPEDANCE = ControlMode.VARIABLE_IMPEDANCE
_FIXED_IMPEDANCE = ControlMode.FIXED_IMPEDANCE
_POSITION_HOLD = ControlMode.POSITION_HOLD
_isfinite = math.isfinite


# A Python class even when compiled: built every tick by records.builder (faster than a native one).
@mypyc_attr(native_class=False)
@dataclass(frozen=True, slots=True)
class TickOutput:
    """Everything one tick produced."""

    t_s: float
    enabled: bool
    mode: ControlMode
    torque_controller: TorqueControllerKind
    gait_phase: GaitPhase | None  # None outside gait-related modes
    gait_progress: float
    knee_angle_rad: float
    knee_velocity_rad_per_s: float
    reference_angle_rad: float
    reference_velocity_rad_per_s: float
    stiffness_nm_per_rad: float
    damping_nm_s_per_rad: float
    desired_torque_nm: float  # after the limiter hook, what the torque controller tracked
    unlimited_desired_torque_nm: float  # before the limiter hook
    measured_torque_nm: float
    deflection_rad: float
    motor_velocity_command_rad_per_s: float  # omega_m^d, motor shaft
    motor_velocity_rad_per_s: float  # motor shaft, as the drive measured it
    current_a: float
    signal_finished: bool  # torque-tracking test generator has run out
    sensed: SensedState


_make_tick_output = builder(TickOutput)


class ControlChain:
    """Sensing -> gait phase -> mode -> impedance law -> torque controller, once per tick."""

    # Slots: the tick reads most of these every period (plain slot loads, no instance dictionary).
    __slots__ = (
        "_blend_elapsed_s",
        "_blend_from_nm",
        "_controller",
        "_controller_kind",
        "_enabled",
        "_engagement",
        "_fixed",
        "_fixed_angle",
        "_follower",
        "_gait_restart_pending",
        "_hold_angle",
        "_last_command_rad_per_s",
        "_last_desired_nm",
        "_last_measured_nm",
        "_last_sensed",
        "_last_t",
        "_limiter",
        "_mode",
        "_mode_pending_start",
        "_mode_transition_s",
        "_online",
        "_schedule",
        "_signal",
        "_signal_t0",
        "_timed",
        "dt_s",
        "gait_timing",
        "pace_locked",
        "reference",
        "sensing",
    )

    def __init__(
        self,
        sensing: TorqueSensing,
        torque_controller: TorqueController,
        *,
        reference: GaitReference | None = None,
        schedule: StiffnessSchedule | None = None,
        gait_timing: GaitTiming = GaitTiming.TRAJECTORY,
        mode_transition_s: float = 0.2,
        desired_torque_limiter: Callable[[float], float] | None = None,
        engagement_speed_rad_per_s: float | None = ENGAGEMENT_SPEED_RAD_PER_S,
    ) -> None:
        if abs(sensing.dt_s - torque_controller.dt_s) > 1e-9:
            raise ConfigurationError(
                f"sensing period {sensing.dt_s} s differs from the torque controller's "
                f"{torque_controller.dt_s} s"
            )
        if not (math.isfinite(mode_transition_s) and 0.0 < mode_transition_s <= 5.0):
            raise ConfigurationError(f"mode_transition_s={mode_transition_s}: must lie in (0, 5] s")
        self.sensing = sensing
        self.dt_s = sensing.dt_s
        self._controller = torque_controller
        self._controller_kind = torque_controller.kind  # reported every tick
        self.reference = reference or GaitReference()
        self._schedule = schedule or StiffnessSchedule.template()
        self._follower = ScheduleFollower(self._schedule, self.reference)
        self._timed = TimedGaitPhase(self.reference)
        self._online = OnlineGaitPhase(self.reference)
        self.pace_locked = False  # online timing: the estimate is locked on (the tick sets it)
        self.gait_timing = gait_timing
        self._mode = ControlMode.TRANSPARENT
        self._signal: TorqueSignal | None = None
        self._signal_t0 = 0.0
        self._fixed: ImpedanceParameters | None = None
        self._fixed_angle: float | None = None
        self._hold_angle: float | None = None
        self._mode_pending_start = True
        self._gait_restart_pending = True
        self._blend_from_nm = 0.0
        self._blend_elapsed_s = math.inf
        self._mode_transition_s = mode_transition_s
        # A spring that engages far from the knee takes its reference there from the knee
        # (engagement.py); None only for a test rig whose reference is its excitation.
        self._engagement = Engagement(engagement_speed_rad_per_s)
        self._limiter = desired_torque_limiter
        self._enabled = False
        self._last_command_rad_per_s = 0.0
        self._last_desired_nm = 0.0
        self._last_measured_nm = 0.0
        self._last_t: float | None = None
        self._last_sensed: SensedState | None = None

    # -- configuration (called between ticks, from the command handler) ----------------------------

    @property
    def mode(self) -> ControlMode:
        return self._mode

    @property
    def torque_controller(self) -> TorqueController:
        return self._controller

    @property
    def enabled(self) -> bool:
        return self._enabled

    @property
    def schedule(self) -> StiffnessSchedule:
        return self._schedule

    @property
    def engagement_remaining_s(self) -> float:
        """Time left of the blend that takes the reference from the knee into the mode's, s."""
        return self._engagement.remaining_s

    @property
    def last_sensed(self) -> SensedState:
        """The sensed state of the tick in progress (or the last one); for the limiter hook."""
        if self._last_sensed is None:
            raise ConfigurationError("no tick has run yet")
        return self._last_sensed

    def set_desired_torque_limiter(self, limiter: Callable[[float], float] | None) -> None:
        """The hook between tau_d and the torque controller (the safety supervisor's clamp)."""
        self._limiter = limiter

    def enable(self) -> None:
        """Start commanding; tau_d blends in from zero."""
        if not self._enabled:
            self._enabled = True
            self._start_blend(0.0)
            self._online.reset()  # a session locks on afresh, never on the last walk's lock
            self.pace_locked = False
            # Position hold holds the knee where it is now: a resume must not pull a moved leg back.
            self._hold_angle = None
            self._engagement.arm()
            self._controller.reset_bumpless(0.0, 0.0, self._last_measured_nm)
            self._last_command_rad_per_s = 0.0

    def disable(self) -> None:
        self._enabled = False

    def set_mode(
        self,
        mode: ControlMode,
        *,
        signal: TorqueSignal | None = None,
        impedance: ImpedanceParameters | None = None,
        equilibrium_angle_rad: float | None = None,
        gait_timing: GaitTiming | None = None,
    ) -> None:
        """Change the outer-loop mode; parameters are checked before anything changes.

        `gait_timing` (None keeps the present one) chooses where the gait progress comes from: the
        reference's own clock, which the patient follows (CEP 2015 sec. 5.2), or the knee, for a
        patient who sets the pace.
        """
        if not isinstance(mode, ControlMode):
            raise CommandRejected(f"mode={mode!r}: not a control mode", field="mode")
        if gait_timing is not None and not isinstance(gait_timing, GaitTiming):
            raise CommandRejected(f"gait_timing={gait_timing!r}: not a gait timing", field="gait_timing")
        if mode is ControlMode.TORQUE_TRACKING and signal is None:
            raise CommandRejected("signal: torque tracking needs a sine, chirp or step", field="signal")
        if mode is ControlMode.FIXED_IMPEDANCE and impedance is None:
            raise CommandRejected("impedance: fixed impedance needs stiffness and damping", field="impedance")
        if equilibrium_angle_rad is not None and not math.isfinite(equilibrium_angle_rad):
            raise CommandRejected(
                f"equilibrium_angle_rad={equilibrium_angle_rad}: must be finite",
                field="equilibrium_angle_rad",
            )
        if mode in (ControlMode.VARIABLE_IMPEDANCE, ControlMode.FIXED_IMPEDANCE) and mode is not self._mode:
            # A walking session starts at heel strike of the reference (progress 0).
            self._gait_restart_pending = True
        self._mode = mode
        if gait_timing is not None and gait_timing is not self.gait_timing:
            self.gait_timing, self.pace_locked = gait_timing, False  # told afresh by the next tick
        self._signal = signal if mode is ControlMode.TORQUE_TRACKING else None
        self._fixed = impedance if mode is ControlMode.FIXED_IMPEDANCE else None
        self._fixed_angle = equilibrium_angle_rad if mode is ControlMode.FIXED_IMPEDANCE else None
        self._hold_angle = None
        self._mode_pending_start = True
        self._follower.reset()
        self._start_blend(self._last_desired_nm)
        self._engagement.arm()

    def set_reference(self, reference: GaitReference) -> None:
        """New gait reference (cycle time, range of motion); the reference clock restarts."""
        self.reference = reference
        self._follower.reference = reference
        self._timed = TimedGaitPhase(reference)
        self._online = OnlineGaitPhase(reference)
        self.pace_locked = False
        self._gait_restart_pending = True
        self._start_blend(self._last_desired_nm)
        self._engagement.arm()

    def set_impedance(self, impedance: ImpedanceParameters) -> None:
        """Live change of k_v, b_v in fixed-impedance mode (blended like a mode change)."""
        if self._mode is not ControlMode.FIXED_IMPEDANCE:
            raise CommandRejected(
                f"set_impedance: only in fixed_impedance mode (now {self._mode.value})", field="mode"
            )
        self._fixed = impedance
        self._start_blend(self._last_desired_nm)

    def load_schedule(self, schedule: StiffnessSchedule) -> None:
        """New schedule; the follower ramps from the present k_v, b_v, theta_d."""
        self._schedule = schedule
        self._follower.set_schedule(schedule)

    def set_torque_controller(self, controller: TorqueController) -> None:
        """Bumpless switch: the new controller starts from the set-point the old one gave."""
        if abs(controller.dt_s - self.dt_s) > 1e-9:
            raise ConfigurationError(
                f"torque controller period {controller.dt_s} s differs from {self.dt_s} s"
            )
        controller.reset_bumpless(self._last_command_rad_per_s, self._last_desired_nm, self._last_measured_nm)
        self._controller = controller
        self._controller_kind = controller.kind

    def applied_command(self, rad_per_s: float) -> None:
        """The set-point actually sent (after the supervisor's clamps); keeps the controller aligned."""
        if not math.isfinite(rad_per_s):
            raise CommandRejected(
                f"motor_velocity_command_rad_per_s={rad_per_s}: must be finite",
                field="motor_velocity_command_rad_per_s",
            )
        if rad_per_s != self._last_command_rad_per_s:
            self._controller.reset_bumpless(rad_per_s, self._last_desired_nm, self._last_measured_nm)
            self._last_command_rad_per_s = rad_per_s

    def _start_blend(self, from_nm: float) -> None:
        self._blend_from_nm = from_nm
        self._blend_elapsed_s = 0.0

    # -- the tick -------------------------------------------------------------------------------------

    def tick(self, feedback: DriveMeasurement, t_s: float) -> TickOutput:
        # The hot path of every loop: modes are compared by identity with module constants, the
        # per-tick records are built with the fast constructors of controller.records, and
        # the gait estimators advance without building their GaitEstimate records.
        if not _isfinite(t_s):
            raise ConfigurationError(f"t_s={t_s}: must be finite")
        last_t = self._last_t
        if last_t is None:
            dt = self.dt_s
        else:
            dt = t_s - last_t
            if not dt > 1e-9:  # as max(dt, 1e-9)
                dt = 1e-9
        self._last_t = t_s
        sensed = self.sensing.update(feedback)
        self._last_sensed = sensed
        knee = sensed.knee_angle_rad
        knee_velocity = sensed.knee_velocity_rad_per_s
        mode = self._mode

        # Gait progress: the online estimator runs every tick so that it stays locked on.
        if self._gait_restart_pending:
            self._timed.restart(t_s)
            self._gait_restart_pending = False
        online = self._online
        progress = online.advance(t_s, knee, knee_velocity)
        # A patient who sets the pace: before the estimator locks on and once it lets go (the patient
        # stopped) its progress is a guess, so no spring (theta_d = knee); the spring blends in and out.
        unlocked = False
        if self.gait_timing is _ONLINE:
            locked = online.confident
            unlocked = not locked
            if locked != self.pace_locked and mode is _VARIABLE_IMPEDANCE:  # lock-on or let-go
                self._start_blend(self._last_desired_nm)
                if locked:
                    self._engagement.arm()
            self.pace_locked = locked
        else:
            progress = self._timed.progress(t_s)

        # Impedance target (k_v, b_v, theta_d, dtheta_d) and the mode's desired torque.
        finished = False
        if mode is _TORQUE_TRACKING or mode is _TRANSPARENT:
            # No virtual spring; the knee is reported as its own reference.
            k_v = b_v = 0.0
            theta_d = knee
            dtheta_d = knee_velocity
            self._engagement.interrupt()
            if mode is _TORQUE_TRACKING:
                signal = self._signal
                assert signal is not None
                if self._mode_pending_start:
                    self._signal_t0 = t_s
                    self._mode_pending_start = False
                ts = t_s - self._signal_t0
                tau_mode = signal.value(ts)
                finished = signal.finished(ts)
            else:
                tau_mode = 0.0
        else:
            if mode is _VARIABLE_IMPEDANCE:
                target = self._follower.follow(progress, dt)
                k_v = target.stiffness_nm_per_rad
                b_v = target.damping_nm_s_per_rad
                if unlocked:
                    theta_d, dtheta_d = knee, knee_velocity
                else:
                    theta_d = target.reference_angle_rad
                    dtheta_d = target.reference_velocity_rad_per_s
            elif mode is _FIXED_IMPEDANCE:
                fixed = self._fixed
                assert fixed is not None
                k_v = fixed.stiffness_nm_per_rad
                b_v = fixed.damping_nm_s_per_rad
                if self._fixed_angle is None:
                    theta_d, dtheta_d = self.reference.angle_and_velocity(progress)
                else:
                    theta_d, dtheta_d = self._fixed_angle, 0.0
            else:  # position hold
                if self._hold_angle is None:
                    self._hold_angle = knee
                k_v = POSITION_HOLD_STIFFNESS_NM_PER_RAD
                b_v = POSITION_HOLD_DAMPING_NM_S_PER_RAD
                theta_d = self._hold_angle
                dtheta_d = 0.0
            engagement = self._engagement
            # Not while no spring about a reference of its own is rendered (the online estimate not
            # locked on; position hold, whose reference is where the knee was).
            if engagement.active:
                if (
                    self._enabled
                    and not (unlocked and mode is _VARIABLE_IMPEDANCE)
                    and mode is not _POSITION_HOLD
                ):
                    theta_d, dtheta_d = engagement.blend(theta_d, dtheta_d, knee, dt)
                else:
                    engagement.interrupt()
            tau_mode = impedance_torque_nm(k_v, b_v, theta_d, knee, dtheta_d, knee_velocity)

        tau_d = tau_mode if self._blend_elapsed_s >= self._mode_transition_s else self._blend(tau_mode, dt)
        enabled = self._enabled
        if not enabled:
            tau_d = 0.0
        unlimited = tau_d
        limiter = self._limiter
        if limiter is not None:
            tau_d = limiter(tau_d)
            if not _isfinite(tau_d):
                raise ConfigurationError("desired_torque_limiter returned a non-finite torque")

        measured = sensed.torque_nm
        if enabled:
            # The controllers are discretised at the nominal period; the measured dt only checks it.
            period = self.dt_s
            command = self._controller.update(tau_d, measured, dt if dt < period else period)
        else:
            # The controller is not stepped; enable() aligns it with the 0 being sent.
            command = 0.0
        self._last_command_rad_per_s = command
        self._last_desired_nm = tau_d
        self._last_measured_nm = measured

        # The gait-related modes (variable and fixed impedance, transparent) report the gait phase.
        return _make_tick_output(
            t_s,
            enabled,
            mode,
            self._controller_kind,
            phase_at(progress)
            if mode is _VARIABLE_IMPEDANCE or mode is _FIXED_IMPEDANCE or mode is _TRANSPARENT
            else None,
            progress,
            knee,
            knee_velocity,
            theta_d,
            dtheta_d,
            k_v,
            b_v,
            tau_d,
            unlimited,
            measured,
            sensed.deflection_rad,
            command,
            sensed.motor_velocity_rad_per_s,
            sensed.current_a,
            finished,
            sensed,
        )

    def _blend(self, tau_mode: float, dt: float) -> float:  # the caller has checked it is still on
        self._blend_elapsed_s += dt
        w = min(1.0, self._blend_elapsed_s / self._mode_transition_s)
        return (1.0 - w) * self._blend_from_nm + w * tau_mode
