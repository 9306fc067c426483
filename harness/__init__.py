"""The world side of flyhil: physics, cage, emulated devices, scenarios and reports."""
