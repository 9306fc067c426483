"""The command line answers at once: building every subcommand's parser loads none of the heavy work."""

import subprocess
import sys

import pytest

from harness.cli import COMMANDS, main

HEAVY = ("torch", "jsbsim", "matplotlib", "rerun", "harness.sim", "harness.flight", "learner.training.train")


def test_building_the_parsers_imports_no_heavy_module():
    code = (
        "import sys\nfrom harness.cli import parser\nparser()\n"
        f"print(' '.join(m for m in sys.modules if m.split('.')[0] in {HEAVY!r} or m in {HEAVY!r}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


@pytest.mark.parametrize("command", COMMANDS)
def test_every_subcommand_has_help(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--help"])
    assert exit_.value.code == 0
    assert f"usage: flyhil {command}" in capsys.readouterr().out
