"""Control chain: sensing, torque controllers, impedance, gait phase, schedules."""
