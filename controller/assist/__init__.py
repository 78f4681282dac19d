"""Assist-as-needed: the stiffness of each gait phase adapts over gait cycles to what the patient
needs (assist_as_needed.py)."""
