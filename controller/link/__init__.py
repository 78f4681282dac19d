"""Link between the controller and the backend: command RPC, emergency stop, telemetry stream."""
