"""Genu controller: the real-time process that owns one orthosis (EPOS drive over CANopen)."""

from controller import compiled

# Before any hot module is imported: the compiled copies or the pure ones (controller/compiled.py).
compiled.install()
