"""Trajectory-error and physical-feasibility metrics."""
