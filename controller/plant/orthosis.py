"""The simulated orthosis: motor under the EPOS velocity loop, worm gear, spring, leg and patient.

Implements controller.plant.interface.DrivePhysics. Equations (CEP 2015 eq. 5-9 at the motor shaft,
Kong 2009 eq. 5 at the knee):

    J_eq/N^2 omega_m' = k_t i - tau_s/N - friction(omega_m, tau_s)
    I_H theta_l''     = tau_s + tau_human + gravity + hard stops - C_H theta_l'
    tau_s = spring(theta_m/N - theta_l)   (backlash dead zone, direction-dependent k_s)

integrated semi-implicitly (velocities first, then positions with the new velocities) at
`physics_rate_hz`; the friction terms are taken implicitly so that the smoothed Coulomb friction
stays stable whatever the step. With the leg held (I_H -> infinity) the knee does not move.
"""

from __future__ import annotations

import math
from collections import deque

from controller.contract.motion import smoothstep
from controller.errors import ConfigurationError
from controller.plant.encoders import IncrementalEncoder
from controller.plant.epos_velocity_loop import EposVelocityLoop
from controller.plant.leg import THIGH_SEATED_RAD, Leg
from controller.plant.parameters import PlantParameters, default_parameters
from controller.plant.patient import HeldPatient, Patient
from controller.plant.sea import spring_deflection_rad

_TWO_PI = 2.0 * math.pi
_RAD_PER_S_PER_RPM = _TWO_PI / 60.0
#: rad/s per rpm (the motor velocity readings divide by it).
RAD_PER_S_PER_RPM = _RAD_PER_S_PER_RPM


# (n_sub, h, h/J, 1 + h B/J, h/I_H, 1/N, k_t, Coulomb, eps, -eps, loss, backlash, -backlash)
_StepTerms = tuple[int, float, float, float, float, float, float, float, float, float, float, float, float]

#: Fade-in of a newly selected patient's muscle torque, s.
PATIENT_ONSET_S = 1.5


class SimulatedOrthosis:
    """One orthosis with one patient, stepped in simulated time (no wall clock anywhere)."""

    # Slots: the physics step reads and writes these every sub-step period; with more than 30
    # attributes an instance dictionary would lose CPython's shared-key fast path.
    __slots__ = (
        "_b",
        "_bm",
        "_coulomb",
        "_eps",
        "_h_max",
        "_i_leg",
        "_inv_n",
        "_jm",
        "_k_comp",
        "_k_ext",
        "_kt",
        "_loss",
        "_n",
        "_onset_since_s",
        "_patient",
        "_patient_since_s",
        "_pending_setpoints",
        "_setpoint_delay_s",
        "_step_dt_s",
        "_step_terms",
        "_thigh_move",
        "human_torque_nm",
        "knee_angle_rad",
        "knee_velocity_rad_per_s",
        "leg",
        "loop",
        "motor_angle_rad",
        "motor_encoder",
        "motor_velocity_rad_per_s",
        "output_encoder",
        "overcurrent_forced",
        "overcurrent_limit_a",
        "params",
        "powered",
        "spring_broken",
        "spring_torque_nm",
        "time_s",
    )

    def __init__(
        self,
        params: PlantParameters | None = None,
        patient: Patient | None = None,
        *,
        knee_angle_rad: float = 0.0,
        thigh_angle_rad: float = THIGH_SEATED_RAD,
    ) -> None:
        self.params = params or default_parameters()
        p = self.params
        d = p.drive
        self.leg = Leg(p.leg, thigh_angle_rad=thigh_angle_rad)
        self.loop = EposVelocityLoop(d)
        self.motor_encoder = IncrementalEncoder(d.motor_encoder_counts_per_rev)
        self.output_encoder = IncrementalEncoder(d.output_encoder_counts_per_rev)
        self._n = d.gear_ratio
        self._jm = d.motor_inertia_kg_m2
        self._bm = d.motor_damping_nm_s_per_rad
        self._kt = d.torque_constant_nm_per_a
        self._coulomb = d.coulomb_friction_motor_nm
        self._eps = d.friction_smoothing_rad_per_s
        self._loss = 1.0 / d.gear_efficiency - 1.0
        self._h_max = 1.0 / p.physics_rate_hz
        self._inv_n = 1.0 / self._n
        self._k_ext = p.spring.stiffness_extension_nm_per_rad
        self._k_comp = p.spring.stiffness_compression_nm_per_rad
        self._b = p.spring.backlash_rad
        self._i_leg = p.leg.inertia_kg_m2
        #: Current magnitude above which the drive faults (`overcurrent`): 5 % over the peak rating.
        self.overcurrent_limit_a = 1.05 * d.peak_current_a
        self._step_dt_s = self._h_max  # the step length `_step_terms` are for
        self._step_terms = self._terms_for_step(self._h_max)
        self._setpoint_delay_s = d.setpoint_delay_s
        # Set-points not yet acting on the velocity loop: (time due, rad/s), oldest first.
        self._pending_setpoints: deque[tuple[float, float]] = deque()
        self._patient: Patient = patient or HeldPatient()
        self._patient_since_s = 0.0  # the patient's own time origin
        self._onset_since_s = -math.inf  # the patient present at start is fully engaged
        if not math.isfinite(knee_angle_rad):
            raise ConfigurationError(f"knee_angle_rad={knee_angle_rad}: must be finite")
        # Start with the spring unloaded and the worm wheel centred in the backlash.
        self.knee_angle_rad = knee_angle_rad
        self.knee_velocity_rad_per_s = 0.0
        self.motor_angle_rad = knee_angle_rad * self._n
        self.motor_velocity_rad_per_s = 0.0
        self.time_s = 0.0
        self.powered = False
        self.spring_broken = False
        self.overcurrent_forced = False
        self.human_torque_nm = 0.0
        self.spring_torque_nm = 0.0
        # A thigh turning to a new posture: (start time, duration, from, to), or None when still.
        self._thigh_move: tuple[float, float, float, float] | None = None

    # -- patient ---------------------------------------------------------------------------------

    @property
    def patient(self) -> Patient:
        return self._patient

    def set_patient(self, patient: Patient) -> None:
        """Change the patient behaviour at run time; a held leg stops where it is.

        The patient's own time starts now (a walker starts at heel strike), and its muscle torque
        fades in over `PATIENT_ONSET_S`: a person starts walking or pushing within a second or so,
        never with a step of effort.
        """
        self._patient = patient
        self._patient_since_s = self.time_s
        # A test rig's drive (ImposedMotionPatient) engages at once: a faded-in hold would let the
        # shank drop under gravity and load the spring before the test begins.
        self._onset_since_s = -math.inf if getattr(patient, "engages_at_once", False) else self.time_s
        if patient.constrains_leg:
            self.knee_velocity_rad_per_s = 0.0

    # -- DrivePhysics ----------------------------------------------------------------------------

    def set_power_stage(self, enabled: bool) -> None:
        if self.powered and not enabled:
            self.loop.power_off()
            self._pending_setpoints.clear()
        self.powered = enabled

    def set_target_velocity_rpm(self, rpm: float) -> None:
        """New set-point; it reaches the velocity loop `setpoint_delay_s` later (DriveParameters)."""
        if not math.isfinite(rpm):
            raise ConfigurationError(f"target velocity {rpm} rpm: must be finite")
        self.apply_target_velocity_rpm(rpm)

    def apply_target_velocity_rpm(self, rpm: float) -> None:
        """`set_target_velocity_rpm` for a set-point already known finite (the lockstep drive's
        integer RPDO value, every SYNC): the check is not repeated."""
        if self._setpoint_delay_s > 0.0:
            self._pending_setpoints.append((self.time_s + self._setpoint_delay_s, rpm * _RAD_PER_S_PER_RPM))
            return
        # EposVelocityLoop.set_target inlined for a finite value: clamped to the maximum speed.
        loop = self.loop
        v = rpm * _RAD_PER_S_PER_RPM
        m = loop.max_speed_rad_per_s
        loop.target_velocity_rad_per_s = m if v > m else (-m if v < -m else v)

    def set_current_limit_a(self, limit_a: float, peak_a: float | None = None) -> None:
        """The drive's configured continuous current limit (EPOS 0x6410.1) and output limit (0x6410.2).

        The output (peak) limit defaults to twice the continuous one, as the EPOS set-up proposes;
        both are capped by the EPOS 24/5 ratings in the parameters (5 A and 10 A).
        """
        d = self.params.drive
        peak = 2.0 * limit_a if peak_a is None else peak_a
        for name, value in (("limit_a", limit_a), ("peak_a", peak)):
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigurationError(f"{name}={value}: current limit must be finite and > 0")
        cont = min(limit_a, d.continuous_current_a)
        self.loop.continuous_current_a = cont
        self.loop.peak_current_a = max(cont, min(peak, d.peak_current_a))

    def _terms_for_step(self, dt_s: float) -> _StepTerms:
        """Sub-step count and length, and the fixed coefficients of the loop below, for one step length."""
        n_sub = math.ceil(dt_s / self._h_max - 1e-9)
        h = dt_s / n_sub
        return (
            n_sub,
            h,
            h / self._jm,
            1.0 + h * self._bm / self._jm,
            h / self._i_leg,
            self._inv_n,
            self._kt,
            self._coulomb,
            self._eps,
            -self._eps,
            self._loss,
            self._b,
            -self._b,
        )

    def step(self, dt_s: float) -> None:
        """Advance by dt_s in sub-steps no longer than 1 / physics_rate_hz."""
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ConfigurationError(f"dt_s={dt_s}: must be finite and >= 0")
        if dt_s == 0.0:
            return
        if self._thigh_move is not None:
            self._turn_thigh()
        # Locals: this loop is the simulator's hot path. The EPOS PI (EposVelocityLoop.update) is
        # inlined on its state, which is written back after the loop. What depends only on the step
        # length and the fixed parameters is computed once per length (`_step_terms`); the loop's
        # gains and limits are read every step (set_current_limit_a changes them).
        if dt_s != self._step_dt_s:
            self._step_terms = self._terms_for_step(dt_s)
            self._step_dt_s = dt_s
        (n_sub, h, h_over_jm, visc, h_over_il, inv_n, kt, coulomb, eps, neg_eps, loss, b, neg_b) = (
            self._step_terms
        )
        # A broken spring carries nothing: both stiffnesses zero for this step.
        if self.spring_broken:
            k_ext = k_comp = 0.0
        else:
            k_ext = self._k_ext
            k_comp = self._k_comp
        loop = self.loop
        leg = self.leg
        patient = self._patient
        held = patient.constrains_leg or leg.constrained
        if not held:  # only a moving knee needs the leg's and the patient's torques
            passive = leg.passive_torque_nm
            human = patient.torque_nm
        since = self._patient_since_s
        onset = self._onset_since_s
        powered = self.powered
        kp = loop.kp_a_per_rad_s
        ki_h = loop.ki_a_per_rad * h
        a_f = loop.filter_rad_per_s * h
        if a_f > 1.0:  # min(1.0, filter x h)
            a_f = 1.0
        heat_rate = h / loop.thermal_time_constant_s
        i_peak = loop.peak_current_a
        i_cont = loop.continuous_current_a
        i_cont_sq = i_cont * i_cont
        neg_i_peak = -i_peak
        neg_i_cont = -i_cont
        target = loop.target_velocity_rad_per_s
        vm = loop.measured_velocity_rad_per_s
        integ = loop.integral_a
        heat = loop.heat_a2
        current = 0.0
        qm = self.motor_angle_rad
        wm = self.motor_velocity_rad_per_s
        ql = self.knee_angle_rad
        wl = self.knee_velocity_rad_per_s
        t = self.time_s
        tau_s = 0.0
        tau_h = 0.0
        pending = self._pending_setpoints
        # Set-points are queued only between steps: an empty queue stays empty for the whole step.
        has_pending = bool(pending)
        for _ in range(n_sub):
            if has_pending and pending[0][0] <= t + 1e-9:
                # A delayed set-point falls due at the start of this sub-step.
                while pending and pending[0][0] <= t + 1e-9:
                    loop.set_target(pending.popleft()[1])
                target = loop.target_velocity_rad_per_s
                has_pending = bool(pending)
            # Spring behind the backlash; friction magnitude: Coulomb + gear losses growing with
            # the load (|tau_s| taken from the branch rather than by abs()).
            d = qm * inv_n - ql
            if d > b:
                tau_s = k_comp * (d - b)
                f_mag = coulomb + loss * tau_s * inv_n
            elif d < neg_b:
                tau_s = k_ext * (d + b)
                f_mag = coulomb + loss * -tau_s * inv_n
            else:
                tau_s = 0.0
                f_mag = coulomb
            vm += a_f * (wm - vm)
            if powered:
                err = target - vm
                if heat < i_cont_sq:
                    limit = i_peak
                    neg_limit = neg_i_peak
                else:
                    limit = i_cont
                    neg_limit = neg_i_cont
                new_integ = integ + ki_h * err
                current = kp * err + new_integ
                if current > limit:
                    current = limit
                    if err > 0.0:
                        new_integ = integ
                elif current < neg_limit:
                    current = neg_limit
                    if err < 0.0:
                        new_integ = integ
                integ = limit if new_integ > limit else neg_limit if new_integ < neg_limit else new_integ
                heat += (current * current - heat) * heat_rate
            else:
                current = 0.0
                heat -= heat * heat_rate
            # Motor: drive minus load; friction (and the viscous term) taken implicitly so the
            # smoothing slope never destabilises the step.
            drive = kt * current - tau_s * inv_n
            if wm > eps:
                wm = (wm + h_over_jm * (drive - f_mag)) / visc
            elif wm < neg_eps:
                wm = (wm + h_over_jm * (drive + f_mag)) / visc
            else:
                wm = (wm + h_over_jm * drive) / (visc + h_over_jm * f_mag / eps)
            qm += h * wm
            t += h
            if not held:
                tau_h = human(t - since, ql, wl)
                if t - onset < PATIENT_ONSET_S:
                    tau_h *= max(0.0, (t - onset) / PATIENT_ONSET_S)
                wl += h_over_il * (tau_s + tau_h + passive(ql, wl))
                ql += h * wl
        if held:
            wl = 0.0
            tau_h = 0.0
        loop.measured_velocity_rad_per_s = vm
        loop.integral_a = integ
        loop.heat_a2 = heat
        loop.current_a = current
        self.motor_angle_rad = qm
        self.motor_velocity_rad_per_s = wm
        self.knee_angle_rad = ql
        self.knee_velocity_rad_per_s = wl
        self.time_s = t
        self.spring_torque_nm = tau_s
        self.human_torque_nm = tau_h

    @property
    def motor_position_counts(self) -> int:
        return self.motor_encoder.counts(self.motor_angle_rad)

    @property
    def motor_velocity_rpm(self) -> float:
        """The EPOS "velocity actual value averaged" (filtered encoder velocity), motor shaft."""
        return self.loop.measured_velocity_rad_per_s / _RAD_PER_S_PER_RPM

    @property
    def output_position_counts(self) -> int:
        return self.output_encoder.counts(self.knee_angle_rad)

    @property
    def current_a(self) -> float:
        if self.overcurrent_forced:
            return 2.0 * self.params.drive.peak_current_a
        return self.loop.current_a if self.powered else 0.0

    # -- ground truth (tests, identification) ------------------------------------------------------

    @property
    def measured_deflection_rad(self) -> float:
        """theta_m / N - theta_l from the true angles: what the encoders would see without quantisation."""
        return self.motor_angle_rad / self._n - self.knee_angle_rad

    @property
    def true_deflection_rad(self) -> float:
        """Deflection of the spring itself (the backlash play removed)."""
        return spring_deflection_rad(self.measured_deflection_rad, self._b)

    @property
    def true_spring_torque_nm(self) -> float:
        """Torque the spring puts on the knee now (positive flexes)."""
        if self.spring_broken:
            return 0.0
        # true_deflection_rad inlined: the identification procedures read this every tick.
        m = self.motor_angle_rad / self._n - self.knee_angle_rad
        b = self._b
        d = m - b if m > b else (m + b if m < -b else 0.0)
        return (self._k_comp if d > 0.0 else self._k_ext) * d

    @property
    def true_knee_angle_rad(self) -> float:
        return self.knee_angle_rad

    @property
    def true_knee_velocity_rad_per_s(self) -> float:
        return self.knee_velocity_rad_per_s

    @property
    def gait_progress(self) -> float | None:
        """Ground-truth gait progress of a walking patient, None for the others."""
        return self._patient.gait_progress(self.time_s - self._patient_since_s)

    # -- fault injection (called by the simulated EPOS node) --------------------------------------

    def inject_spring_break(self) -> None:
        """The spring snaps: no torque reaches the knee, the motor runs free."""
        self.spring_broken = True

    def freeze_output_encoder(self) -> None:
        self.output_encoder.freeze(self.knee_angle_rad)

    def jump_output_encoder(self, counts: int) -> None:
        self.output_encoder.jump(counts)

    def force_overcurrent(self) -> None:
        """The current reading goes to twice the peak limit (shorted winding, stalled motor)."""
        self.overcurrent_forced = True

    @property
    def overcurrent(self) -> bool:
        """Current above the drive's peak limit: the EPOS would fault."""
        return self.overcurrent_forced or abs(self.loop.current_a) > self.overcurrent_limit_a

    def clear_faults(self) -> None:
        """Repair everything injected: spring, encoders, current."""
        self.spring_broken = False
        self.overcurrent_forced = False
        # The encoder keeps counting from where the knee is now, as after a re-home.
        self.output_encoder.clear()
        self.motor_encoder.clear()

    # -- set-up ----------------------------------------------------------------------------------

    def set_thigh_angle(self, thigh_angle_rad: float, over_s: float = 0.0) -> None:
        """The thigh's orientation from the vertical; with `over_s` > 0 it turns there from where it
        is along a smoothstep over that time (a patient who stands up), one step at a time."""
        if not (math.isfinite(over_s) and 0.0 <= over_s <= 10.0):
            raise ConfigurationError(f"over_s={over_s}: must lie in [0, 10] s")
        if over_s == 0.0:
            self._thigh_move = None
            self.leg.set_thigh_angle(thigh_angle_rad)
            return
        start = self.leg.thigh_angle_rad
        self.leg.set_thigh_angle(thigh_angle_rad)  # the leg checks the target
        self.leg.set_thigh_angle(start)
        self._thigh_move = (self.time_s, over_s, start, thigh_angle_rad)

    @property
    def thigh_angle_rad(self) -> float:
        return self.leg.thigh_angle_rad

    def _turn_thigh(self) -> None:
        move = self._thigh_move
        assert move is not None
        start_s, over_s, start, end = move
        u = (self.time_s - start_s) / over_s
        if u >= 1.0:
            self._thigh_move = None
            self.leg.set_thigh_angle(end)
        else:
            self.leg.set_thigh_angle(smoothstep(start, end, u, over_s)[0])

    def constrain_leg(self, constrained: bool) -> None:
        """Hold the knee still whatever the patient does (I_H -> infinity), or release it."""
        self.leg.constrained = constrained
        if constrained:
            self.knee_velocity_rad_per_s = 0.0
