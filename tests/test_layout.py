"""The seam in learner/: the drone program imports neither the training code nor the harness."""

import subprocess
import sys
from pathlib import Path

import learner

ONBOARD = sorted(
    "learner.onboard." + ".".join(p.relative_to(Path(learner.__file__).parent / "onboard").with_suffix("").parts)
    for p in (Path(learner.__file__).parent / "onboard").rglob("*.py")
    if p.name != "__init__.py"
)


def test_the_onboard_program_imports_nothing_from_training_or_the_harness():
    code = (
        "import importlib, sys\n"
        f"for name in {ONBOARD!r}: importlib.import_module(name)\n"
        "print(' '.join(m for m in sys.modules if m.startswith(('learner.training', 'harness'))))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "learner.onboard.__main__" in ONBOARD and "learner.onboard.controller" in ONBOARD
    assert out.stdout.strip() == ""


def test_the_model_imports_nothing_from_training():
    code = (
        "import sys, learner.model.vld, learner.model.agent, learner.model.checkpoint, learner.model.inputs\n"
        "print(' '.join(m for m in sys.modules if m.startswith('learner.training')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
