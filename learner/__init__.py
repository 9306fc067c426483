"""The onboard side of flyhil: runs unchanged on the drone's Raspberry Pi and never imports harness."""
