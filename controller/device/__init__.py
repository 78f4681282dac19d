"""Device layer: the EPOS CANopen master and the simulated EPOS node.

- epos24.eds: the object dictionary of the EPOS 24/5 (its header says what was chosen and why)
- epos_objects: object addresses, units, EPOS error codes
- cia402: the drive state machine (statusword, controlword, transitions)
- epos_master: `EposMaster`, the controller's DriveIO over canopen
- sim_node: `SimulatedEpos`, the drive as a canopen LocalNode around a DrivePhysics
- sim_bus: frame loss, delay and silence for the simulated drive
- sim_process: `genu sim`, the simulated drive behind python-can-remote, with a control endpoint
- drive_io: the per-tick contract shared with the lockstep path
"""
