"""The deadline-scheduled real-time loop."""
