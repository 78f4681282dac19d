"""Assessments of a seated patient's knee run by the orthosis: passive range of motion, passive
stiffness over that range and velocity-dependent resistance (a robotic analogue of the Tardieu scale
and the modified Ashworth scale). Each is a procedure on a DeviceUnderTest (controller.identify.dut),
so the lockstep twin and the running controller (host.py) drive the same code."""
