"""Device layer: the EPOS CANopen master and the simulated EPOS node."""
