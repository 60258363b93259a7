"""Quintic-polynomial joint reference planner and reference publisher node."""
