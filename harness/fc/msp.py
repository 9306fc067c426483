"""The FC's MSP command handlers (interface/msp.c in 3.5): payload layouts and units as a 3.5.7 board sends them.

Each reply goes out in the framing of its request. Unknown commands, and commands 3.5 rejects (too many RC
channels, a bad mode-range slot or box), get the error frame with an empty payload.
"""

from __future__ import annotations

import struct
from typing import TYPE_CHECKING

from harness.fc import boxes as bx
from harness.fc.config import ModeRange
from learner.onboard.msp import MspFrame, MspParser, encode
from learner.onboard.msp import commands as cmd

if TYPE_CHECKING:
    from harness.fc.betaflight import FlightController

API_VERSION = (0, 1, 40)  # MSP_PROTOCOL_VERSION, API major, API minor
FC_VARIANT = b"BTFL"
FC_VERSION = (3, 5, 7)
BOARD_IDENTIFIER = b"CLR7"
TARGET_NAME = b"CLRACINGF7"
BUILD_DATE, BUILD_TIME, GIT_REVISION = b"Mar 17 2019", b"09:00:00", b"0b9f6a0"  # placeholders of the right size
MCU_UID = (0x00470030, 0x3137510A, 0x34383331)  # U_ID_0..2: any fixed chip id
SYSTEM_LOAD_PERCENT = 0  # an emulation has no CPU load to report
GYRO_CYCLE_TIME_US = 125  # TASK_GYROPID runs at the 8 kHz gyro rate on this board


class MspHandler:
    def __init__(self, fc: FlightController) -> None:
        self.fc = fc
        self.parser = MspParser()
        self._out = {
            cmd.MSP_API_VERSION: lambda: bytes(API_VERSION),
            cmd.MSP_FC_VARIANT: lambda: FC_VARIANT,
            cmd.MSP_FC_VERSION: lambda: bytes(FC_VERSION),
            cmd.MSP_BOARD_INFO: self._board_info,
            cmd.MSP_BUILD_INFO: lambda: BUILD_DATE + BUILD_TIME + GIT_REVISION,
            cmd.MSP_UID: lambda: struct.pack("<3I", *MCU_UID),
            cmd.MSP_NAME: lambda: self.fc.config.name.encode(),
            cmd.MSP_STATUS: lambda: self._status(extended=False),
            cmd.MSP_STATUS_EX: lambda: self._status(extended=True),
            cmd.MSP_RAW_IMU: self._raw_imu,
            cmd.MSP_ATTITUDE: lambda: struct.pack("<3h", *self.fc.attitude[:2], self.fc.attitude[2] // 10),
            cmd.MSP_ALTITUDE: lambda: struct.pack("<ih", 0, 0),  # no baro: no altitude estimate in 3.5
            cmd.MSP_ANALOG: self._analog,
            cmd.MSP_BATTERY_STATE: self._battery_state,
            cmd.MSP_BATTERY_CONFIG: self._battery_config,
            cmd.MSP_RC: lambda: struct.pack(f"<{self.fc.channel_count}H", *self.fc.rc_data[: self.fc.channel_count]),
            cmd.MSP_RC_TUNING: self._rc_tuning,
            cmd.MSP_PID: self._pid,
            cmd.MSP_MOTOR: self._motor,
            cmd.MSP_BOXNAMES: lambda: b"".join(name.encode() + b";" for name, _ in bx.ACTIVE_BOXES),
            cmd.MSP_BOXIDS: lambda: bytes(pid for _, pid in bx.ACTIVE_BOXES),
            cmd.MSP_MODE_RANGES: self._mode_ranges,
            cmd.MSP_ACC_TRIM: lambda: struct.pack("<2h", *self.fc.config.acc_trim),
        }
        self._in = {
            cmd.MSP_SET_RAW_RC: self._set_raw_rc,
            cmd.MSP_SET_MODE_RANGE: self._set_mode_range,
            cmd.MSP_SET_ARMING_DISABLED: self._set_arming_disabled,
        }

    def process(self, request: MspFrame) -> bytes:
        """mspFcProcessCommand: the reply's bytes, framed like the request."""
        out = self._out.get(request.cmd)
        ok, payload = True, b""
        if out is not None:
            payload = out()
        elif request.cmd in self._in:
            ok = self._in[request.cmd](request.payload)
        else:
            ok = False
        return encode(MspFrame(request.cmd, payload if ok else b"", ">" if ok else "!", request.version))

    # -- replies -------------------------------------------------------------------------------------
    def _board_info(self) -> bytes:
        # USE_BOARD_INFO and USE_SIGNATURE are on for F7 builds: empty board name and manufacturer, zero signature.
        return (BOARD_IDENTIFIER + struct.pack("<HBB", 0, 2, 1) + bytes((len(TARGET_NAME),)) + TARGET_NAME
                + b"\x00\x00" + bytes(32))  # fmt: skip

    def _box_flags(self) -> int:
        fc = self.fc
        flags = 0
        for bit, (_, pid) in enumerate(bx.ACTIVE_BOXES):
            if pid == bx.BOX_ARM:
                on = fc.armed
            elif pid == bx.BOX_ANGLE:
                on = fc.angle_mode
            elif pid == bx.BOX_HORIZON:
                on = fc.horizon_mode
            elif pid == bx.BOX_FAILSAFE:
                on = fc.failsafe_mode
            else:
                on = pid in fc.rc_mode_active
            flags |= on << bit
        return flags

    def _status(self, extended: bool) -> bytes:
        fc = self.fc
        sensors = 1 << 0 | 1 << 5  # ACC, GYRO
        head = struct.pack("<HHHIBH", GYRO_CYCLE_TIME_US, 0, sensors, self._box_flags(), 0, SYSTEM_LOAD_PERCENT)
        mid = bytes((3, 0)) if extended else struct.pack("<H", 0)  # profile count + rate profile, or gyro cycle 0
        extra_flag_bytes = max(0, (len(bx.ACTIVE_BOXES) - 32 + 7) // 8)
        tail = bytes((extra_flag_bytes,)) + bytes(extra_flag_bytes) + bytes((bx.ARMING_DISABLE_FLAGS_COUNT,))
        return head + mid + tail + struct.pack("<I", fc.arming_disable_flags)

    def _raw_imu(self) -> bytes:
        fc = self.fc
        acc = [int(a / 4) for a in fc.acc_adc]  # acc_1G 2048 -> 512 per g, C integer division
        gyro = [round(g / (1.0 / 16.4)) for g in fc.gyro_adcf]
        return struct.pack("<9h", *(min(max(v, -32768), 32767) for v in (*acc, *gyro)), 0, 0, 0)

    def _analog(self) -> bytes:
        b = self.fc.battery
        return struct.pack("<BHHh", min(max(round(b.voltage_v * 10), 0), 255), min(int(b.drawn_mah), 0xFFFF), 0,
                           min(max(round(b.current_a * 100), -0x8000), 0x7FFF))  # fmt: skip

    def _battery_state(self) -> bytes:
        fc, c = self.fc, self.fc.config
        b = fc.battery
        decivolts = min(max(round(b.voltage_v * 10), 0), 255)
        cells = fc.battery_cell_count
        state = 0  # OK
        if decivolts < c.vbat_min_cell_voltage * cells:
            state = 2  # CRITICAL
        elif decivolts < c.vbat_warning_cell_voltage * cells:
            state = 1  # WARNING
        return struct.pack("<BHBHhB", cells, c.battery_capacity, decivolts, min(int(b.drawn_mah), 0xFFFF),
                           min(max(round(b.current_a * 100), -0x8000), 0x7FFF), state)  # fmt: skip

    def _battery_config(self) -> bytes:
        c = self.fc.config
        return struct.pack("<BBBHBB", c.vbat_min_cell_voltage, c.vbat_max_cell_voltage, c.vbat_warning_cell_voltage,
                           c.battery_capacity, 1, 1)  # fmt: skip  # voltage and current meters on the ADC

    def _rc_tuning(self) -> bytes:
        c = self.fc.config
        r, e, s = c.rc_rates, c.rc_expo, c.rates
        return struct.pack("<8BH4B", r[0], e[0], s[0], s[1], s[2], c.tpa_rate, c.thr_mid, c.thr_expo,
                           c.tpa_breakpoint, e[2], r[2], r[1], e[1])  # fmt: skip

    def _pid(self) -> bytes:
        c = self.fc.config
        return bytes((*c.pid_roll[:3], *c.pid_pitch[:3], *c.pid_yaw[:3], *c.pid_level, *c.pid_mag))

    def _motor(self) -> bytes:
        fc = self.fc
        return struct.pack("<8H", *(fc.motor_to_external(m) for m in fc.motor), 0, 0, 0, 0)

    def _mode_ranges(self) -> bytes:
        out = bytearray()
        for m in self.fc.mode_ranges:
            # An unused slot reads as box 0 (ARM) on AUX1 with an empty range, as its zeroed config does.
            out += bytes((m.permanent_id, m.aux_channel, m.start_step, m.end_step)) if m else bytes(4)
        return bytes(out)

    # -- commands ------------------------------------------------------------------------------------
    def _set_raw_rc(self, payload: bytes) -> bool:
        n = len(payload) // 2
        if n > 18:
            return False
        self.fc.rx_msp_frame_receive(list(struct.unpack_from(f"<{n}H", payload)))
        return True

    def _set_mode_range(self, payload: bytes) -> bool:
        p = payload + bytes(max(0, 5 - len(payload)))  # 3.5 reads past a short payload; zeros here
        index, permanent_id, aux, start, end = p[:5]
        if index >= len(self.fc.mode_ranges) or permanent_id not in bx.KNOWN_PERMANENT_IDS:
            return False
        self.fc.mode_ranges[index] = ModeRange(permanent_id, aux, start, end)
        return True

    def _set_arming_disabled(self, payload: bytes) -> bool:
        fc = self.fc
        if payload[:1] and payload[0]:
            fc.arming_disable_flags |= bx.ARMING_DISABLED_MSP
            fc.disarm()
        else:
            fc.arming_disable_flags &= ~bx.ARMING_DISABLED_MSP
        return True
