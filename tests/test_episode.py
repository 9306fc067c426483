"""The recorded-flight format: round trip, validation naming the episode, and atomic writes under kill -9."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from learner.model.reward import reward
from learner.onboard.episode import Episode, EpisodeError, load_episode, load_folder, read_index, save_episode
from learner.timing import STEP_S
from learner.training.windows import select_obs


def make_episode(name: str = "ep0000", steps: int = 50, seed: int = 0) -> Episode:
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-1, 1, (steps, 3)).astype(np.float32)
    vel = rng.normal(0, 0.3, (steps, 3)).astype(np.float32)
    yaw = rng.uniform(-3, 3, steps).astype(np.float32)
    actions = rng.uniform(-1, 1, (steps, 8, 4)).astype(np.float32)
    goal = np.tile(np.array([0.5, -0.5, 1.0, 1, 0, 0, 0], np.float32), (steps, 1))
    return Episode(
        name=name, config="mocapvel", seed=seed, t_s=np.arange(steps) * STEP_S,
        obs=rng.uniform(-1, 1, (steps, 10)).astype(np.float32), obs_slices={"mocap_pose": (0, 7), "battery": (7, 10)},
        actions=actions, goal=goal, position=pos, velocity=vel, yaw=yaw,
        reward=reward(pos, goal[:, :3], yaw, 0.0, vel, actions, yaw_enabled=False),
        raw={"battery": np.stack([np.arange(10) * 0.4, np.full(10, 16.2)], axis=1)}, meta={"code_version": "test"},
    )  # fmt: skip


def test_round_trip_keeps_every_array_and_the_index(tmp_path):
    ep = make_episode()
    save_episode(ep, tmp_path)
    back = load_episode(tmp_path / "ep0000.npz")
    for key in ("t_s", "obs", "actions", "goal", "position", "velocity", "yaw", "reward"):
        np.testing.assert_array_equal(getattr(back, key), getattr(ep, key))
    np.testing.assert_array_equal(back.raw["battery"], ep.raw["battery"])
    assert back.obs_slices == ep.obs_slices and back.meta == ep.meta and back.config == "mocapvel"
    assert read_index(tmp_path)["ep0000"]["steps"] == 50
    np.testing.assert_array_equal(select_obs(back, ("battery",)), ep.obs[:, 7:10])


def test_reward_matches_the_papers_formula_by_hand():
    r = reward(np.array([1.0, 2.0, 1.0]), np.array([0.0, 0.0, 1.0]), np.array(3.0), np.array(-3.0),
               np.array([0.0, 1.0, 0.0]), np.full((8, 4), 0.5), yaw_enabled=True)  # fmt: skip
    yaw_err = 6.0 - 2 * np.pi  # wrapped
    assert r == pytest.approx(-5.0 - 0.1 * yaw_err**2 - 0.1 * 1.0 - 0.001 * 1.0, rel=1e-6)


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda e: e.obs.__setitem__((3, 2), np.nan), "obs is not finite at step 3"),
        (lambda e: e.t_s.__setitem__(slice(20, None), e.t_s[20:] + 0.5), "time gap between steps 19 and 20"),
        (lambda e: setattr(e, "actions", e.actions[:, :4]), "actions has shape"),
        (lambda e: e.actions.__setitem__((0, 0, 0), 1.5), "actions outside the normalised range"),
    ],
)
def test_bad_episodes_are_rejected_with_their_name(tmp_path, mutate, message):
    ep = make_episode("bad_one")
    mutate(ep)
    with pytest.raises(EpisodeError, match=rf"^bad_one: {message}"):
        ep.validate()


def test_a_missing_stream_for_the_config_is_named(tmp_path):
    save_episode(make_episode("ep_a"), tmp_path)
    with pytest.raises(EpisodeError, match=r"ep_a: stream\(s\) \['mocap_velocity'\] missing"):
        load_folder(tmp_path, required_streams=("mocap_pose", "mocap_velocity"))


def test_kill_9_while_writing_leaves_earlier_episodes_and_index_intact(tmp_path):
    for i in range(3):
        save_episode(make_episode(f"ep{i:04d}", seed=i), tmp_path)
    before = json.loads((tmp_path / "index.json").read_text())
    # A writer that saves big episodes forever; kill it at a random moment, several times.
    script = textwrap.dedent(f"""
        import sys; sys.path.insert(0, {str(os.getcwd())!r})
        from tests.test_episode import make_episode
        from learner.onboard.episode import save_episode
        i = 100
        print("ready", flush=True)
        while True:
            save_episode(make_episode(f"ep{{i:04d}}", steps=4000, seed=i), {str(tmp_path)!r}); i += 1
    """)
    for delay in (0.05, 0.13, 0.31):
        proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE)
        assert proc.stdout.readline().strip() == b"ready"
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    index = read_index(tmp_path)
    assert before.items() <= index.items()
    episodes = load_folder(tmp_path)  # every indexed file loads and validates
    assert {e.name for e in episodes} == set(index)
    # A killed write leaves at most a hidden temporary file, never a visible partial episode. (An episode
    # renamed into place just before the kill may miss the index; it is whole, and a resumed run redoes it.)
    visible = sorted(p for p in tmp_path.iterdir() if not p.name.startswith(".") and p.suffix == ".npz")
    assert {e["file"] for e in index.values()} <= {p.name for p in visible}
    for path in visible:
        load_episode(path).validate()
