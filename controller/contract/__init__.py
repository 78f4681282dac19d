"""The contract between Genu's processes: what the backend may know of the controller.

Standard library only (no numpy, scipy, zmq or pydantic), so the backend, the console's build and
any tool can import it without the controller's dependencies:

- errors: the exception tree
- enums: modes, controllers, drives, patients, gait phases and timing, simulated faults, tests
- messages: the link's commands, the reply, the telemetry sample with its channels and units
- orthosis: the orthosis description (encoders, gear, motor, springs, range, design torque)
- limits: the limit of every setting, derived from the description
- motion: the knee motions a characterization test imposes, and their wire form

The backend imports nothing else of controller/ but the link client and the settings (an
import-linter contract in pyproject.toml, checked by tests/test_import_contracts.py).
"""
