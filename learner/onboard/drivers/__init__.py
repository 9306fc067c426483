"""Onboard device drivers: the MSP client, the VL53L1X ring and the mocap receiver, over real device APIs."""
