"""Betaflight 3.5.7 SITL as a second flight-controller backend: see docs/sitl.md."""
