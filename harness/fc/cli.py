"""Betaflight 3.5.7's CLI (interface/cli.c) on the MSP port: entered with '#', left with `exit` (which reboots).

Kept: line editing as cliProcess does it (echo, backspace, '#' comments, CR or LF ends a line), `help`,
`status`, `version`, `get`, `set`, `dump` and `diff` (with `master`, `profile`, `rates`, `all` and
`defaults`), `save`, `defaults [nosave]`, `exit`, `feature`, `aux`, `map`, `name`, `board_name`,
`manufacturer_id`, `profile` and `rateprofile` (one of each is stored). `dump` and `diff` print the
sections this emulation stores (version, board name, name, feature, map, aux, master, profile and rates
values); each of their lines is a command this CLI takes back.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from harness.fc import boxes as bx
from harness.fc import settings as st
from harness.fc.config import MAX_MODE_ACTIVATION_CONDITION_COUNT, ModeRange

if TYPE_CHECKING:
    from harness.fc.betaflight import FlightController

CLI_BUFFER_SIZE = 256
COMMANDS = ("aux", "board_name", "defaults", "diff", "dump", "exit", "feature", "get", "help", "manufacturer_id",
            "map", "name", "profile", "rateprofile", "save", "set", "status", "version")  # fmt: skip
ARMING_FLAG_NAMES = ("NOGYRO", "FAILSAFE", "RXLOSS", "BADRX", "BOXFAILSAFE", "RUNAWAY", "THROTTLE", "ANGLE",
                     "BOOTGRACE", "NOPREARM", "LOAD", "CALIB", "CLI", "CMS", "OSD", "BST", "MSP", "PARALYZE", "GPS",
                     "ARMSWITCH")  # fmt: skip


class Cli:
    def __init__(self, fc: FlightController) -> None:
        self.fc = fc
        self._line = bytearray()

    def enter(self) -> bytes:
        """cliEnter: the banner and the prompt."""
        return b"\r\nEntering CLI Mode, type 'exit' to return, or 'help'\r\n\r\n# "

    def feed(self, data: bytes) -> bytes:
        """cliProcess over `data`: the echo and every reply, as bytes for the port."""
        out = bytearray()
        for c in data:
            if self.fc.cli is not self:
                break  # exit or save rebooted the FC: the rest of the bytes are lost
            if c in (0x0A, 0x0D) and self._line:
                out += b"\r\n"
                line = self._line.decode("latin-1").split("#", 1)[0].rstrip(" ")
                self._line.clear()
                if line:
                    out += self.run(line).encode()
                if self.fc.cli is not self:
                    break
                out += b"\r\n# "
            elif c == 0x04 and not self._line:  # Ctrl-D
                out += self.run("exit").encode()
                break
            elif c == 0x7F:
                if self._line:
                    self._line.pop()
                    out += b"\x08 \x08"
            elif 32 <= c <= 126 and len(self._line) < CLI_BUFFER_SIZE:
                if not self._line and c == 0x20:
                    continue  # leading spaces are ignored
                self._line.append(c)
                out.append(c)
        return bytes(out)

    def run(self, line: str) -> str:
        """One command line; the text 3.5.7 prints for it ("\\r\\n" line ends)."""
        word, _, args = line.partition(" ")
        for name in COMMANDS:  # checkCommand: case-insensitive, the whole word
            if word.lower() == name:
                return getattr(self, "_cmd_" + name)(args.strip())
        return "Unknown command, try 'help'"

    # -- commands ------------------------------------------------------------------------------------
    def _cmd_help(self, args: str) -> str:
        return "".join(f"{name}\r\n" for name in COMMANDS)

    def _cmd_version(self, args: str) -> str:
        from harness.fc.msp import BOARD_IDENTIFIER, BUILD_DATE, BUILD_TIME, GIT_REVISION, TARGET_NAME

        return (f"# Betaflight / {TARGET_NAME.decode()} ({BOARD_IDENTIFIER.decode()}) 3.5.7 {BUILD_DATE.decode()} / "
                f"{BUILD_TIME.decode()} ({GIT_REVISION.decode()}) MSP API: 1.40\r\n")  # fmt: skip

    def _cmd_status(self, args: str) -> str:
        fc = self.fc
        decivolts = min(max(round(fc.battery.voltage_v * 10), 0), 255)
        flags = " ".join(n for i, n in enumerate(ARMING_FLAG_NAMES) if fc.arming_disable_flags & (1 << i))
        rx_rate = 1_000_000 // fc.rx_refresh_rate_us if fc.rx_refresh_rate_us else 0
        return (f"System Uptime: {fc.time_us // 1_000_000} seconds\r\n"
                f"Voltage: {decivolts} * 0.1V ({fc.battery_cell_count}S battery - OK)\r\n"
                "CPU Clock=216MHz, GYRO=ICM20602, ACC=ICM20602\r\n"
                f"I2C Errors: 0, config size: {len(fc.settings.to_json())}, max available config: 16384\r\n"
                f"CPU:0%, cycle time: 125, GYRO rate: 8000, RX rate: {rx_rate}, System rate: 10\r\n"
                f"Arming disable flags:{' ' + flags if flags else ''}\r\n")  # fmt: skip

    def _cmd_get(self, args: str) -> str:
        out, found = "", False
        for setting in st.SETTINGS:
            if not args or args.lower() in setting.name:
                out += self._value_line(setting, self.fc.settings.values[setting.name], "")
                found = True
        return out if found else "###ERROR### Invalid name\r\n"

    def _cmd_set(self, args: str) -> str:
        if not args or args == "*":
            return "Current settings: \r\n" + "".join(
                self._value_line(s, self.fc.settings.values[s.name], "") for s in st.SETTINGS
            )
        if "=" not in args:
            return self._cmd_get(args)
        name, _, text = args.partition("=")
        setting = st.BY_NAME.get(name.strip().lower())
        if setting is None:
            return "###ERROR### Invalid name\r\n"
        value = setting.parse(text)
        if value is None:
            if setting.table is not None:
                return f"###ERROR### Invalid value\r\nAllowed values: {', '.join(setting.table)}\r\n"
            return f"###ERROR### Invalid value\r\nAllowed range: {setting.lo} - {setting.hi}\r\n"
        self.fc.settings.values[setting.name] = value
        return f"{setting.name} set to {setting.format(value)}"

    def _cmd_feature(self, args: str) -> str:
        s = self.fc.settings
        if not args or args.lower() == "list":
            on = [n for i, n in enumerate(st.FEATURE_NAMES) if n and s.features & (1 << i)]
            return "Enabled: " + " ".join(on) + "\r\n"
        remove = args.startswith("-")
        name = args[1:] if remove else args
        exact = [i for i, n in enumerate(st.FEATURE_NAMES) if n and n.lower() == name.lower()]
        for i, n in enumerate(st.FEATURE_NAMES):
            if n and (i in exact or (not exact and n.lower().startswith(name.lower()))):
                if remove:
                    s.features &= ~(1 << i)
                    return f"Disabled {n}\r\n"
                s.features |= 1 << i
                return f"Enabled {n}\r\n"
        return "###ERROR### Invalid name\r\n"

    def _cmd_aux(self, args: str) -> str:
        ranges = self.fc.mode_ranges
        if not args:
            return "".join(_aux_line(i, m) + "\r\n" for i, m in enumerate(ranges))
        parts = args.split()
        nums = [int(p) if p.lstrip("-").isdigit() else -1 for p in parts]
        i = nums[0]
        if not 0 <= i < MAX_MODE_ACTIVATION_CONDITION_COUNT or len(nums) < 5:
            return "###ERROR### Parse error\r\n"
        pid, aux, start, end = nums[1:5]
        if pid not in bx.KNOWN_PERMANENT_IDS or not 0 <= aux < 14:
            return "###ERROR### Parse error\r\n"
        steps = [(min(max(v, 900), 2100) - 900) // 25 for v in (start, end)]
        ranges[i] = ModeRange(pid, aux, *steps) if steps[0] < steps[1] or pid else None
        return _aux_line(i, ranges[i]) + "\r\n"

    def _cmd_map(self, args: str) -> str:
        s = self.fc.settings
        if args:
            m = args.upper()[:8]
            if len(m) < 4 or sorted(m[:4]) != sorted("AERT") or not "1234".startswith(m[4:]):
                return "###ERROR### Parse error\r\n"
            s.rcmap = m[:4] + "1234"
        return f"map {s.rcmap}\r\n"

    def _cmd_name(self, args: str) -> str:
        s = self.fc.settings
        if args:
            s.name = "" if args == "-" else args[:16]
        return f"name {s.name or '-'}\r\n"

    def _cmd_profile(self, args: str) -> str:
        return "profile 0\r\n"  # one PID profile is stored; a dump selects profile 0

    def _cmd_rateprofile(self, args: str) -> str:
        return "rateprofile 0\r\n"

    def _cmd_board_name(self, args: str) -> str:
        from harness.fc.msp import BOARD_NAME

        return _board_info_line("board_name", BOARD_NAME.decode(), args)

    def _cmd_manufacturer_id(self, args: str) -> str:
        from harness.fc.msp import MANUFACTURER_ID

        return _board_info_line("manufacturer_id", MANUFACTURER_ID.decode(), args)

    def _cmd_save(self, args: str) -> str:
        self.fc.save_settings()
        out = "\r\n# saving\r\n\r\nRebooting"
        self.fc.request_reboot()
        return out

    def _cmd_defaults(self, args: str) -> str:
        if args and not args.lower().startswith("nosave"):
            return ""
        self.fc.settings = st.Settings()
        self.fc.mode_ranges = self.fc.settings.mode_ranges
        out = "\r\n# resetting to defaults\r\n"
        if not args:
            out += self._cmd_save("")
        return out

    def _cmd_exit(self, args: str) -> str:
        out = "\r\n# leaving CLI mode, unsaved changes lost\r\n\r\nRebooting"
        self.fc.request_reboot()
        return out

    def _cmd_dump(self, args: str) -> str:
        return self._print_config(args, diff=False)

    def _cmd_diff(self, args: str) -> str:
        return self._print_config(args, diff=True)

    # -- dump / diff ---------------------------------------------------------------------------------
    def _print_config(self, args: str, diff: bool) -> str:
        words = args.lower().split()
        what = words[0] if words and words[0] in ("master", "profile", "rates", "all") else ""
        show_defaults = "defaults" in words
        s, d = self.fc.settings, st.Settings()
        out: list[str] = []

        def line(text: str, default_text: str, equal: bool) -> None:
            if show_defaults and not equal:
                out.append("#" + default_text)
            if not (diff and equal):
                out.append(text)

        if what in ("", "master", "all"):
            out.append("\r\n# version")
            out.append(self._cmd_version("").rstrip("\r\n"))
            out.append("")
            out.append(self._cmd_board_name("").rstrip("\r\n"))
            out.append(self._cmd_manufacturer_id("").rstrip("\r\n"))
            if what == "all" and diff:
                out.append("\r\n# reset configuration to default settings\r\ndefaults nosave")
            out.append("\r\n# name")
            line(f"name {s.name or '-'}", f"name {d.name or '-'}", s.name == d.name)
            out.append("\r\n# feature")
            for i, n in enumerate(st.FEATURE_NAMES):  # disabled ones first, as printFeature does
                if n and not s.features & (1 << i):
                    line(f"feature -{n}", f"feature -{n}", not d.features & (1 << i))
            for i, n in enumerate(st.FEATURE_NAMES):
                if n and s.features & (1 << i):
                    line(f"feature {n}", f"feature {n}", bool(d.features & (1 << i)))
            out.append("\r\n# map")
            line(f"map {s.rcmap}", f"map {d.rcmap}", s.rcmap == d.rcmap)
            out.append("\r\n# aux")
            for i, m in enumerate(self.fc.mode_ranges):
                line(_aux_line(i, m), _aux_line(i, d.mode_ranges[i]), m == d.mode_ranges[i])
            out.append("\r\n# master")
            self._values(out, st.MASTER, line, s, d)
        if what in ("", "master", "all", "profile"):
            out.append("\r\n# profile\r\nprofile 0\r\n")
            self._values(out, st.PROFILE, line, s, d)
        if what in ("", "master", "all", "rates"):
            out.append("\r\n# rateprofile\r\nrateprofile 0\r\n")
            self._values(out, st.RATES, line, s, d)
        if what == "all":
            out.append("\r\n# save configuration\r\nsave")
        return "\r\n".join(out) + "\r\n"

    def _values(self, out, section, line, s: st.Settings, d: st.Settings) -> None:
        for setting in st.SETTINGS:
            if setting.section == section:
                v, dv = s.values[setting.name], d.values[setting.name]
                line(f"set {setting.name} = {setting.format(v)}", f"set {setting.name} = {setting.format(dv)}", v == dv)

    def _value_line(self, setting: st.Setting, value, prefix: str) -> str:
        return f"{prefix}{setting.name} = {setting.format(value)}\r\n"


def _board_info_line(what: str, current: str, args: str) -> str:
    """cliBoardName / cliManufacturerId: board information is set, so only its own value is taken."""
    if args and args != current:
        return f"###ERROR### {what} cannot be changed. Current value: '{current}'\r\n"
    return f"{what} {current}\r\n"


def _aux_line(i: int, m: ModeRange | None) -> str:
    """printAux: index, permanent id, AUX index, range start and end in us, logic, linked box."""
    if m is None:
        return f"aux {i} 0 0 900 900 0 0"
    return f"aux {i} {m.permanent_id} {m.aux_channel} {900 + 25 * m.start_step} {900 + 25 * m.end_step} 0 0"
