"""The emulated Betaflight 3.5 flight controller (see betaflight.py) and its MSP port."""
