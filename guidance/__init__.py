"""Guidance: the path, virtual vessels with CBF safety filters, LOS guidance and the tracking
controller."""
