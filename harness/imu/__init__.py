"""Emulated inertial sensors."""
