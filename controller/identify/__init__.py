"""Characterization: backlash, spring, frequency response, motor impedance, design report."""
