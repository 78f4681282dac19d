"""Genu backend: the clinic record (FastAPI), recorder, exports, live channel and 3D view."""
