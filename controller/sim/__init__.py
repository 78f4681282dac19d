"""Lockstep simulation: the control chain against the physics with no bus and no sleeping."""
