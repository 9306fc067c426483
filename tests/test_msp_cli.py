"""The CLI on '#', as 3.5.7's cli.c reads and answers it: entry after 100 ms of quiet (never when armed),
echo, get/set, dump/diff whose lines restore the config, save (to the eeprom) and exit (reboot)."""

from __future__ import annotations

from fc_rig import Rig
from hypothesis import given, settings
from hypothesis import strategies as st

from harness.fc import settings as fs
from harness.fc.boxes import ARMING_DISABLED_CLI
from harness.fc.cli import Cli
from harness.fc.config import ModeRange
from learner.onboard.msp import commands as c


def cli_session(rig: Rig, text: bytes, seconds: float = 0.05) -> bytes:
    rig.pipe.write(text)
    out = bytearray()
    for _ in range(round(seconds / 0.0005)):
        rig.board.step()
        out += rig.pipe.read()
    return bytes(out)


def enter(rig: Rig) -> bytes:
    rig.sending = False
    return cli_session(rig, b"#", 0.3)


def test_hash_enters_the_cli_and_commands_answer() -> None:
    rig = Rig()
    banner = enter(rig)
    assert banner == b"\r\nEntering CLI Mode, type 'exit' to return, or 'help'\r\n\r\n# "
    fc = rig.board.fc
    assert fc.cli is not None and fc.arming_disable_flags & ARMING_DISABLED_CLI
    out = cli_session(rig, b"version\r\n")
    assert out.startswith(b"version\r\n# Betaflight / CLRACINGF7 (CLR7) 3.5.7 ") and b"MSP API: 1.40" in out
    out = cli_session(rig, b"status\r\n")
    assert b"Arming disable flags:" in out and b" CLI" in out
    assert cli_session(rig, b"get p_roll\r\n").endswith(b"p_roll = 46\r\n\r\n# ")
    assert b"p_roll set to 60" in cli_session(rig, b"set p_roll = 60\r\n")
    assert b"###ERROR### Invalid value\r\nAllowed range: 0 - 200" in cli_session(rig, b"set p_roll = 900\r\n")
    assert b"###ERROR### Invalid name" in cli_session(rig, b"set no_such = 1\r\n")
    assert b"Unknown command, try 'help'" in cli_session(rig, b"frobnicate\r\n")
    diff = cli_session(rig, b"diff\r\n", 0.2)
    assert b"set p_roll = 60\r\n" in diff and b"set motor_pwm_protocol = DSHOT600\r\n" in diff
    assert b"feature -RX_SERIAL\r\n" in diff and b"feature RX_MSP\r\n" in diff and b"aux 0 0 0 1700 2100 0 0" in diff
    assert b"set p_pitch" not in diff  # unchanged from 3.5.7's default
    # exit reboots: the unsaved change is gone, MSP answers again.
    assert cli_session(rig, b"exit\r\n", 0.1).endswith(b"# leaving CLI mode, unsaved changes lost\r\n\r\nRebooting")
    assert rig.board.reboots == 1 and rig.board.fc.cli is None
    assert rig.request(c.MSP_PID).payload[0] == 46


def test_armed_board_ignores_hash() -> None:
    rig = Rig()
    rig.boot_and_arm()
    cli_session(rig, b"#", 0.3)
    assert rig.board.fc.cli is None and rig.board.fc.armed


def test_hash_inside_a_frame_is_not_the_cli() -> None:
    rig = Rig()
    rig.sending = False
    assert rig.request(c.MSP_SET_NAME, b"#R#").direction == ">"
    rig.fly(0.3)
    assert rig.board.fc.cli is None and rig.board.reboots == 0


def test_save_writes_the_eeprom_and_reboots() -> None:
    rig = Rig()
    enter(rig)
    cli_session(rig, b"set roll_rc_rate = 120\r\nsave\r\n", 0.1)
    assert rig.board.reboots == 1
    assert rig.request(c.MSP_RC_TUNING).payload[0] == 120
    assert rig.board.fc.config.rc_rates[0] == 120  # the new boot flies with it


def test_defaults_nosave() -> None:
    rig = Rig()
    cli = Cli(rig.board.fc)
    rig.board.fc.cli = cli
    cli.run("defaults nosave")
    assert rig.board.fc.settings.values == fs.Settings().values
    assert cli.run("diff master").count("\r\nset ") == 0


def restore(dump: str) -> Rig:
    rig = Rig()
    fc = rig.board.fc
    fc.cli = cli = Cli(fc)
    cli.run("defaults nosave")
    for line in dump.split("\r\n"):
        line = line.split("#", 1)[0].strip()
        if line and line not in ("save",):
            reply = cli.run(line)
            assert "ERROR" not in reply and "Unknown" not in reply, (line, reply)
    return rig


def same(a, b) -> bool:
    return (a.settings.values, a.settings.features, a.settings.rcmap, a.settings.name, list(a.mode_ranges)) == (
        b.settings.values, b.settings.features, b.settings.rcmap, b.settings.name, list(b.mode_ranges))  # fmt: skip


@st.composite
def changes(draw):
    picked = draw(st.lists(st.sampled_from(fs.SETTINGS), max_size=12, unique_by=lambda s: s.name))
    out = {}
    for s in picked:
        if s.length:
            out[s.name] = tuple(draw(st.lists(st.integers(-300, 300), min_size=s.length, max_size=s.length)))
        elif s.table is not None:
            out[s.name] = draw(st.integers(0, len(s.table) - 1))
        else:
            out[s.name] = draw(st.integers(s.lo, s.hi))
    named = sum(1 << i for i, n in enumerate(fs.FEATURE_NAMES) if n)  # an unused bit has no CLI line in 3.5.7
    return out, draw(st.integers(0, 2**30 - 1)) & named, draw(st.sampled_from(["AETR1234", "TAER1234", "RETA1234"]))


@settings(max_examples=15, deadline=None)
@given(change=changes(), aux=st.lists(st.tuples(st.integers(0, 19), st.sampled_from(sorted(
    __import__("harness.fc.boxes", fromlist=["x"]).KNOWN_PERMANENT_IDS)), st.integers(0, 13), st.integers(0, 23),
    st.integers(24, 48)), max_size=4), name=st.sampled_from(["", "quad", "Paper Drone"]))  # fmt: skip
def test_dump_and_diff_restore_the_config(change, aux, name) -> None:
    values, features, rcmap = change
    rig = Rig()
    fc = rig.board.fc
    fc.settings.values.update(values)
    fc.settings.features = features
    fc.settings.rcmap = rcmap
    fc.settings.name = name
    for i, pid, ch, start, end in aux:
        fc.mode_ranges[i] = ModeRange(pid, ch, start, end)
    fc.cli = cli = Cli(fc)
    for command in ("dump", "diff", "diff all", "dump all"):
        assert same(restore(cli.run(command)).board.fc, fc), command
