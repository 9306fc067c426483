"""Data folders are found from a checkout and from an install; `flyhil hover` reports a deterministic flight."""

from __future__ import annotations

import re
import sys

import pytest

from harness.cli import main
from learner import paths


def test_data_dirs_are_found_from_the_checkout():
    assert (paths.data_dir("airframes") / "flyhil_quad.toml").is_file()
    assert paths.data_dir("scenarios").is_dir()


def test_installed_copy_is_found_under_the_prefix(tmp_path, monkeypatch):
    (tmp_path / "share" / "flyhil" / "airframes").mkdir(parents=True)
    monkeypatch.setattr(paths, "_CHECKOUT", tmp_path / "not-a-checkout")
    monkeypatch.setattr(sys, "prefix", str(tmp_path))
    assert paths.data_dir("airframes") == tmp_path / "share" / "flyhil" / "airframes"


def test_flyhil_data_overrides_and_a_missing_folder_names_where_it_looked(tmp_path, monkeypatch):
    (tmp_path / "scenarios").mkdir()
    monkeypatch.setenv("FLYHIL_DATA", str(tmp_path))
    assert paths.data_dir("scenarios") == tmp_path / "scenarios"
    with pytest.raises(FileNotFoundError, match="no nonsense/ folder"):
        paths.data_dir("nonsense")


def hover_output(capsys, *args: str) -> dict[str, str]:
    assert main(["hover", *args]) == 0
    lines = capsys.readouterr().out.splitlines()
    return {line[:18].strip(): line[18:] for line in lines}


def test_hover_prints_its_result_and_is_deterministic_per_seed(capsys):
    a = hover_output(capsys, "--seconds", "2", "--seed", "7")
    b = hover_output(capsys, "--seconds", "2", "--seed", "7")
    c = hover_output(capsys, "--seconds", "2", "--seed", "8")
    for key in ("hover command", "final position", "final attitude", "battery"):
        assert a[key] == b[key]
    assert a["start position"] != c["start position"]
    z0 = float(re.search(r"z ([+-][\d.]+)", a["start position"]).group(1))
    z1 = float(re.search(r"z ([+-][\d.]+)", a["final position"]).group(1))
    assert abs(z1 - z0) < 0.1  # open loop, but trimmed: it stays near where it started for 2 s
    assert float(re.search(r"factor ([\d.]+)", a["simulated"]).group(1)) > 1.0


def test_hover_rejects_bad_arguments(capsys):
    assert main(["hover", "--seconds", "-1"]) == 2
    assert "--seconds" in capsys.readouterr().err
    assert main(["hover", "--soc", "2"]) == 2
    assert "soc" in capsys.readouterr().err
    assert main(["hover", "--start", "5", "0", "1"]) == 2
    assert "outside the cage" in capsys.readouterr().err
