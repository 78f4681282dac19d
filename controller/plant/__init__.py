"""Physics of the rotary SEA, the EPOS inner loop and the patient's leg (simulated device)."""
