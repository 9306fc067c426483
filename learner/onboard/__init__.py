"""The drone program and everything it runs on the Raspberry Pi (`python -m learner.onboard`)."""
