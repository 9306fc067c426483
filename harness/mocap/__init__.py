"""Motion capture of the drone and the goal marker, relayed as MAVLink over UDP."""

from harness.mocap.stream import MocapConfig, MocapFrame, MocapStream, UdpSender, cage_to_ned

__all__ = ["MocapConfig", "MocapFrame", "MocapStream", "UdpSender", "cage_to_ned"]
