"""Training: losses, imagination, data windows, the training loop and its figures; never on the drone."""
