"""Exception tree of Genu (both processes). Every error Genu raises on purpose derives from GenuError."""

from __future__ import annotations


class GenuError(Exception):
    """Base of every error raised on purpose by Genu."""


class ConfigurationError(GenuError, ValueError):
    """A setting is unsafe or inconsistent; the process refuses to start."""


class CommandRejected(GenuError, ValueError):
    """A command from the link was refused; `reason` says why, in words a clinician can read."""

    def __init__(self, reason: str, *, field: str | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.field = field


class DeviceError(GenuError):
    """The drive or the bus misbehaved."""


class DriveConfigurationMismatch(DeviceError):
    """A parameter written to the drive at boot did not read back as written."""


class DriveTimeout(DeviceError, TimeoutError):
    """The drive did not answer within its deadline (SDO, heartbeat, PDO)."""


class ControlDesignError(GenuError):
    """A controller fails the design check (unstable or margins too small) and may not be enabled."""


class CalibrationError(GenuError):
    """A calibration procedure could not produce a trustworthy estimate."""
