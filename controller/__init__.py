"""Genu controller: the real-time process that owns one orthosis (EPOS drive over CANopen)."""
