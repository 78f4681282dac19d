"""The exception tree, whose home is the contract (controller/contract/errors.py)."""

from controller.contract.errors import (
    CalibrationError,
    CommandRejected,
    ConfigurationError,
    ControlDesignError,
    DeviceError,
    DriveConfigurationMismatch,
    DriveTimeout,
    GenuError,
)

__all__ = [
    "CalibrationError",
    "CommandRejected",
    "ConfigurationError",
    "ControlDesignError",
    "DeviceError",
    "DriveConfigurationMismatch",
    "DriveTimeout",
    "GenuError",
]
