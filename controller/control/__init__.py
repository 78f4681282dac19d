"""Control chain: sensing, torque controllers, impedance, gait phase, schedules.

Run time (numpy and scipy only): statespace, filters, sensing, published, gait_reference,
gait_phase, impedance, schedule, torque_signals, torque, hinf_store, design_check, chain.
Design time (python-control + slycot): hinf, which writes hinf_design.json.
"""
