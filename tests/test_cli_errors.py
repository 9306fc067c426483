"""Every bad argument of mocap, fly, evaluate, collect, train and robustness ends in one line on stderr, exit
status 2, and no traceback, before any long work (a flight, a collection, training, a stream) starts."""

from __future__ import annotations

import pytest

from harness import cli


class LongWorkStarted(BaseException):  # not an Exception: nothing on the way may catch it
    pass


@pytest.fixture
def no_long_work(monkeypatch):
    """The entry points of the long work, each made to stop the test if reached."""

    def started(*args, **kwargs):
        raise LongWorkStarted

    import harness.collection
    import harness.evaluate
    import harness.flight
    import harness.mocap
    import learner.training.train

    monkeypatch.setattr(harness.evaluate, "run_all", started)
    monkeypatch.setattr(harness.flight, "fly", started)
    monkeypatch.setattr(harness.collection, "collect", started)
    monkeypatch.setattr(learner.training.train, "train", started)
    monkeypatch.setattr(harness.mocap, "MocapStream", started)


BAD = [
    "mocap --udp nosuchhost.invalid:14550",
    "mocap --udp 127.0.0.1:70000",
    "mocap --udp 127.0.0.1:0",
    "mocap --udp localhost",
    "mocap --udp 127.0.0.1:14550 --system-id 0",
    "mocap --udp 127.0.0.1:14550 --component-id 256",
    "mocap --udp 127.0.0.1:14550 --latency-ms inf",
    "mocap --udp 127.0.0.1:14550 --rate-hz 0",
    "fly --controller nosuch.pt",
    "fly --controller nosuch.module:Nothing",
    "fly --controller models/mocap-yaw-off.pt --config mocapvel",
    "fly --controller models/mocapvel-yaw-off.pt --yaw on",
    "fly --goal 9 9 9",
    "fly --seconds 0",
    "fly --devices /nonexistent.toml",
    "fly --devices /",
    "evaluate --out {tmp}/r --controller nosuch.pt",
    "evaluate --out {tmp}/r --scenarios nosuch.toml",
    "evaluate --out {tmp}/r --workers 0",
    "evaluate --out {tmp}/r --pairs 0",
    "evaluate --out {tmp}/r --time-limit -1",
    "evaluate --out {tmp}/r --setting nosuch",
    "evaluate --out {tmp}/r --randomise /",
    "evaluate --out /dev/null/r",
    "evaluate --out {tmp}/r --controller models/mocap-yaw-off.pt --config mocapvel --setting yaw_off",
    "evaluate --out {tmp}/r --controller models/mocapvel-yaw-off.pt --config mocapvel --setting yaw_on",
    "robustness --out {tmp}/r --controller models/lidarvel-yaw-off.pt --config lidar",
    "robustness --out {tmp}/r --controller models/mocapvel-yaw-off.pt --config mocapvel --setting yaw_on",
    "robustness --out {tmp}/r --faults /nonexistent.toml",
    "robustness --out {tmp}/r --workers 0",
    "robustness --out /dev/null/r",
    "collect --out {tmp}/d --controller nosuch.pt",
    "collect --out {tmp}/d --controller models/mocapvel-yaw-off.pt --yaw on",
    "collect --out /dev/null/d",
    "train --data /nonexistent --out {tmp}/t",
    "train --data {tmp} --out {tmp}/t --iterations 0",
    "train --data {tmp} --out {tmp}/t --preset nosuch",
]


@pytest.mark.parametrize("line", BAD)
def test_a_bad_argument_is_one_line_and_no_long_work(line, tmp_path, capsys, no_long_work):
    argv = line.format(tmp=tmp_path).split()
    code = cli.main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith(f"flyhil {argv[0]}: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err


def test_a_checkpoint_flown_with_the_wrong_config_names_both(tmp_path, capsys, no_long_work):
    cli.main(["evaluate", "--out", str(tmp_path), "--controller", "models/mocap-yaw-off.pt", "--config", "mocapvel"])
    err = capsys.readouterr().err
    assert "models/mocap-yaw-off.pt" in err and "--config mocap " in err and "'mocapvel'" in err
    assert "121" in err and "145" in err  # the widths that failed every step before


def test_a_yaw_off_checkpoint_on_a_yaw_active_setting_names_both(tmp_path, capsys, no_long_work):
    cli.main(["evaluate", "--out", str(tmp_path), "--controller", "models/mocapvel-yaw-off.pt", "--config",
              "mocapvel", "--setting", "yaw_off,yaw_on"])  # fmt: skip
    err = capsys.readouterr().err
    assert "models/mocapvel-yaw-off.pt" in err and "yaw off" in err and "'yaw_on'" in err


@pytest.mark.parametrize(
    "line",
    [
        "evaluate --out {tmp}/r --controller models/lidarvel-yaw-off.pt --config lidarvel --setting yaw_off",
        "evaluate --out {tmp}/r --controller models/mocapvel-yaw-on.pt --config mocapvel",  # yaw-on flies yaw off too
        "robustness --out {tmp}/r --controller models/mocap-yaw-off.pt --config mocap",
        "collect --out {tmp}/d --controller models/mocapvel-yaw-on.pt --yaw on",
    ],
)
def test_a_checkpoint_that_fits_goes_on_to_fly(line, tmp_path, no_long_work):
    with pytest.raises(LongWorkStarted):
        cli.main(line.format(tmp=tmp_path).split())
