"""Fits of a pair's motion: the articulation fit, the classical screw fit that starts it,
test-time refinement of the decoder."""
