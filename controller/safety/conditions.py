"""The fault conditions read straight off one tick's inputs: the drive's reports and the sensed state.

Each check appends a `Condition` (the fault code, its values, a detail) for every fault true this
tick; the supervisor records a condition only on its onset.
"""

from __future__ import annotations

from controller.safety.faults import FaultCode
from controller.safety.limits import SafetyLimits
from controller.safety.tick_io import SafetyInputs

#: A fault true this tick: its code, its named values, a detail for the message.
Condition = tuple[FaultCode, tuple[tuple[str, float], ...], str]


def cond(code: FaultCode, detail: str = "", **values: float) -> Condition:
    return code, tuple((name, float(value)) for name, value in values.items()), detail


def drive_checks(inputs: SafetyInputs, limits: SafetyLimits, found: list[Condition]) -> None:
    if inputs.time_since_drive_heartbeat_s > limits.drive_heartbeat_timeout_s:
        found.append(
            cond(
                FaultCode.DRIVE_HEARTBEAT_LOST,
                since_s=inputs.time_since_drive_heartbeat_s,
                timeout_s=limits.drive_heartbeat_timeout_s,
            )
        )
    if inputs.emcy_codes:
        # EMCY code 0x0000 is "error reset or no error" (CiA 301): not a fault.
        emcy = tuple(int(code) for code in inputs.emcy_codes if int(code) != 0)
        if emcy:
            detail = ", ".join(f"0x{code & 0xFFFF:04X}" for code in emcy)
            values = tuple((f"emcy_{i}", float(code)) for i, code in enumerate(emcy))
            found.append((FaultCode.DRIVE_EMCY, values, detail))
    if inputs.consecutive_overruns > limits.max_consecutive_overruns:
        found.append(
            cond(
                FaultCode.LOOP_OVERRUN,
                consecutive_overruns=inputs.consecutive_overruns,
                limit=limits.max_consecutive_overruns,
            )
        )


def sensor_checks(inputs: SafetyInputs, limits: SafetyLimits, found: list[Condition]) -> None:
    torque = inputs.measured_torque_nm
    if abs(torque) > limits.measured_torque_trip_nm and torque - torque == 0.0:
        found.append(
            cond(FaultCode.TORQUE_LIMIT, measured_torque_nm=torque, trip_nm=limits.measured_torque_trip_nm)
        )
    knee = inputs.knee_angle_rad
    if knee - knee == 0.0:  # finite
        if not (
            limits.device_knee_min_rad - limits.device_range_margin_rad
            <= knee
            <= limits.device_knee_max_rad + limits.device_range_margin_rad
        ):
            found.append(
                cond(
                    FaultCode.KNEE_OUT_OF_DEVICE_RANGE,
                    knee_angle_rad=knee,
                    min_rad=limits.device_knee_min_rad,
                    max_rad=limits.device_knee_max_rad,
                )
            )
        elif not (
            limits.knee_min_rad - limits.patient_range_margin_rad
            <= knee
            <= limits.knee_max_rad + limits.patient_range_margin_rad
        ):
            found.append(
                cond(
                    FaultCode.KNEE_OUT_OF_PATIENT_RANGE,
                    knee_angle_rad=knee,
                    min_rad=limits.knee_min_rad,
                    max_rad=limits.knee_max_rad,
                    margin_rad=limits.patient_range_margin_rad,
                )
            )
    velocity = inputs.knee_velocity_rad_per_s
    if abs(velocity) > limits.knee_speed_limit_rad_per_s and velocity - velocity == 0.0:
        found.append(
            cond(
                FaultCode.KNEE_VELOCITY_LIMIT,
                knee_velocity_rad_per_s=velocity,
                limit_rad_per_s=limits.knee_speed_limit_rad_per_s,
            )
        )
    deflection = inputs.deflection_rad
    if (
        not limits.deflection_min_rad <= deflection <= limits.deflection_max_rad
        and deflection - deflection == 0.0
    ):
        found.append(
            cond(
                FaultCode.DEFLECTION_IMPLAUSIBLE,
                deflection_rad=deflection,
                min_rad=limits.deflection_min_rad,
                max_rad=limits.deflection_max_rad,
            )
        )
