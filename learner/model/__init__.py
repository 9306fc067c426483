"""The networks and their checkpoint format: what both the drone and the training need."""
