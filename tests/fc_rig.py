"""A test rig: the drone (sim + ICM-20602 + FC) and an MSP client on the in-process 115200-baud pipe."""

from __future__ import annotations

import struct

from harness.fc.board import Board
from harness.fc.config import FcConfig
from harness.fc.transport import LinkPipe
from harness.imu.icm20602 import Icm20602Config
from harness.sim import Sim, SimConfig, Start
from learner.onboard.msp import MspFrame, MspParser, MspVersion, encode
from learner.onboard.msp.commands import MSP_SET_RAW_RC

FRAME_EVERY = 40  # one SET_RAW_RC every 20 ms: Betaflight 3.5 takes one MSP command per 10 ms serial task


class Rig:
    def __init__(self, start: Start | None = None, fc_config: FcConfig | None = None, seed: int = 0) -> None:
        self.sim = Sim(SimConfig(dt_s=0.0005))
        self.sim.reset(start or Start())
        self.board = Board(self.sim, fc_config, Icm20602Config(seed=seed))
        self.fc = self.board.fc
        self.pipe = LinkPipe(lambda: self.board.time_s)
        self.fc.port = self.pipe.fc_port
        self.parser = MspParser(directions=">!", max_payload=0xFFFF, jumbo=True)
        self.replies: list[MspFrame] = []
        self.channels = [1500, 1500, 1000, 1500, 1000, 1500, 1500, 1500]  # AETR, AUX1 (ARM), AUX2 (ANGLE)...
        self.sending = True
        self._k = 0

    def set(self, roll: int = 1500, pitch: int = 1500, throttle: int = 1000, yaw: int = 1500, arm: bool = True) -> None:
        self.channels[:5] = [roll, pitch, throttle, yaw, 1900 if arm else 1000]

    def fly(self, seconds: float, each_step=None) -> None:
        for _ in range(round(seconds / 0.0005)):
            if self.sending and self._k % FRAME_EVERY == 0:
                self.pipe.write(
                    encode(MspFrame(MSP_SET_RAW_RC, struct.pack(f"<{len(self.channels)}H", *self.channels)))
                )
            self._k += 1
            self.board.step()
            data = self.pipe.read()
            if data:
                self.replies += [f for f in self.parser.feed(data) if (f.cmd, f.direction) != (MSP_SET_RAW_RC, ">")]
            if each_step is not None:
                each_step()

    def request(self, cmd: int, payload: bytes = b"", version: MspVersion = MspVersion.V1) -> MspFrame:
        self.replies.clear()
        self.pipe.write(encode(MspFrame(cmd, payload, "<", version)))
        for _ in range(200):  # up to 100 ms
            self.fly(0.0005)
            for f in self.replies:
                if f.cmd == cmd:
                    return f
        raise AssertionError(f"no reply to MSP command {cmd}")

    def boot_and_arm(self) -> None:
        self.set(throttle=1000, arm=False)
        self.fly(5.5)  # calibration and the 5 s boot grace time
        self.set(throttle=1000, arm=True)
        self.fly(0.2)
        assert self.fc.armed, self.fc.arming_disable_flags
