"""The onboard controller: the interface's timing, agreement with the training filter for both action delays,
the checkpoint round trip, what the checkpoint holds, wild inputs, the goal trim's integral law, and the
position the relative goal is taken from."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from learner.model.agent import AgentConfig, Policy
from learner.model.checkpoint import save_controller
from learner.model.inputs import ACT_DIM, GOAL_DIM, DataConfig
from learner.model.vld import TRUTH_FEATURES, Filter, VLDConfig, mlp, relative_goal_dim
from learner.onboard.controller import LearntController, load_controller
from learner.onboard.preprocess import Preprocessor, mocap_position
from learner.onboard.slot import Controller, TrimConfig
from learner.onboard.streams import STREAMS, StreamBuffer, assemble
from learner.timing import STEP_S
from learner.training.synthetic import flight
from learner.training.windows import select_obs

VLD_CFG = VLDConfig(z_dim=5, s_dim=3, bases=3, hidden=(16,), init_window=3, h_dim=4)


def controller(delay: int = 0, sample: bool = False, encoder: str = "mlp", imu_yaw: bool = True) -> LearntController:
    torch.manual_seed(0)
    ep = flight("c", steps=10)
    data = DataConfig(action_delay=delay, imu_yaw=imu_yaw)
    obs_dim = 17 if imu_yaw else 16  # the synthetic flight's one IMU sample: roll, pitch, yaw
    filt = Filter(VLDConfig(**{**VLD_CFG.__dict__, "init_encoder": encoder}), obs_dim=obs_dim, act_dim=ACT_DIM)
    policy = Policy(VLD_CFG.z_dim + VLD_CFG.s_dim, GOAL_DIM, AgentConfig(hidden=(16,)))
    return LearntController(filt, policy, data, ep.obs_slices, sample=sample, seed=3)


def fly(ctrl: Controller, steps: int = 12) -> list[np.ndarray]:
    """Replay a recorded flight through the interface, exactly as the onboard loop calls it."""
    ep = flight("replay", steps=steps + 1, seed=2)
    ctrl.reset(ep.goal[0])
    prev = np.zeros((8, 4), np.float32)
    out = []
    for t in range(steps):
        committed = np.stack([prev, ep.actions[t]])  # (actions[t-1], actions[t])
        out.append(ctrl.act(ep.obs[t], committed, ep.goal[t]))
        prev = ep.actions[t]
    return out


def test_the_learnt_controller_satisfies_the_interface():
    ctrl: Controller = controller()
    actions = fly(ctrl)
    assert all(a.shape == (8, 4) and a.dtype == np.float32 for a in actions)
    assert all((a == 0).all() for a in actions[:2])  # the initial window of 3 steps is being gathered
    assert all(np.abs(a).max() <= 1 and np.abs(a).max() > 0 for a in actions[2:])


@pytest.mark.parametrize("delay", [0, 1])
@pytest.mark.parametrize(("encoder", "imu_yaw"), [("mlp", True), ("rnn", True), ("rnn", False)])
def test_the_onboard_filter_matches_the_training_filter(delay, encoder, imu_yaw):
    """Step by step, the controller's state equals the training filter run over the same recorded window with
    the model-aligned controls: the onboard loop and the training data agree on which action drives which step,
    and on the columns the model sees (without the IMU yaw, as the mocap preset)."""
    ctrl = controller(delay, encoder=encoder, imu_yaw=imu_yaw)
    ep = flight("replay", steps=13, seed=2)
    fly(ctrl, steps=12)
    x = select_obs(ep, ctrl.data.streams, imu_yaw)[:12]
    assert x.shape[1] == (17 if imu_yaw else 16)
    acts = np.concatenate([np.zeros((1, ACT_DIM), np.float32), ep.actions.reshape(-1, ACT_DIM)])  # acts[k] = a[k-1]
    u = acts[1 - delay : 1 - delay + 12]
    with torch.no_grad():
        out = ctrl.filter.run(torch.from_numpy(x[None]), torch.from_numpy(u[None]), mean_only=True)
    torch.testing.assert_close(ctrl.z, out["z"][:, -1], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(ctrl.s, out["s"][:, -1], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("sample", [False, True])
def test_checkpoint_round_trip_gives_identical_actions(tmp_path, sample):
    ctrl = controller(delay=1, sample=sample)
    save_controller(tmp_path / "controller.pt", ctrl.filter, ctrl.policy, ctrl.data, ctrl.obs_slices, step=7)
    back = load_controller(tmp_path / "controller.pt", sample=sample, seed=3)
    for a, b in zip(fly(ctrl), fly(back), strict=True):
        np.testing.assert_array_equal(a, b)
    assert back.data.action_delay == 1


def test_the_checkpoint_holds_only_the_onboard_parts(tmp_path):
    ctrl = controller()
    save_controller(tmp_path / "c.pt", ctrl.filter, ctrl.policy, ctrl.data, ctrl.obs_slices, step=0)
    ckpt = torch.load(tmp_path / "c.pt", weights_only=True)
    modules = {k.split(".")[0] for k in ckpt["filter"]}
    assert modules == {"meas", "s_trans", "alpha", "A", "B", "C", "init_head", "init_t"}
    assert not any(word in k for k in (*ckpt, *ckpt["filter"]) for word in ("decoder", "reward", "value", "target"))


def test_wild_inputs_give_finite_actions_in_range_and_bad_shapes_are_refused():
    ctrl = controller()
    ctrl.reset(np.zeros(7, np.float32))
    rng = np.random.default_rng(0)
    for _ in range(6):
        obs = rng.choice([-3e38, 3e38, 1e20, 0.0], size=17).astype(np.float32)
        committed = rng.choice([-1e30, 1e30, np.nan], size=(2, 8, 4)).astype(np.float32)
        goal = rng.choice([-1e30, 1e30, 0.0], size=7).astype(np.float32)
        a = ctrl.act(obs, committed, goal)
        assert np.isfinite(a).all() and np.abs(a).max() <= 1
    with pytest.raises(ValueError, match="obs_step has shape"):
        ctrl.act(np.zeros(5, np.float32), np.zeros((2, 8, 4), np.float32), np.zeros(7, np.float32))
    with pytest.raises(ValueError, match="committed"):
        ctrl.act(np.zeros(17, np.float32), np.zeros((8, 4), np.float32), np.zeros(7, np.float32))


GOAL = np.array([0.5, -0.4, 1.2, 1.0, 0.0, 0.0, 0.0])


TRACKER_NOISE_M = 0.0003  # per axis and sample: the emulated tracker's position noise, a real one's order


def hover_obs(position, yaw: float = 2.0, pre: Preprocessor | None = None, rng: np.random.Generator | None = None
              ) -> np.ndarray:  # fmt: skip
    """What the mocapvel preprocessor makes of a drone hovering still at `position`, facing `yaw`: without `rng`
    a tracker that repeats one pose to the bit (frozen), with it a live one's noise on every sample."""
    bufs = {name: StreamBuffer(spec) for name, spec in STREAMS.items()}
    for k in range(8):
        t = 0.009 * (k + 1)
        noise = rng.normal(0.0, TRACKER_NOISE_M, 3) if rng is not None else np.zeros(3)
        bufs["mocap_pose"].push(t, [*(np.asarray(position) + noise), np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
        bufs["mocap_velocity"].push(t, [0.0, 0.0, 0.0])
        bufs["imu_attitude"].push(t, [0.0, 0.0, np.degrees(yaw) % 360])
        bufs["imu_acc"].push(t, [0.0, 0.0, 1.0])
    bufs["battery"].push(0.05, [16.0])
    bufs["goal"].push(0.07, list(GOAL))
    return (pre or Preprocessor("mocapvel"))(assemble(bufs, "mocapvel", 0.072))


def hovering(position, steps: int, seed: int = 0) -> list[np.ndarray]:
    """`steps` observations of a drone hovering at `position`, seen by a live tracker."""
    rng = np.random.default_rng(seed)
    return [hover_obs(position, pre=LAYOUT, rng=rng) for _ in range(steps)]


LAYOUT = Preprocessor("mocapvel")  # the observation's width and slices, once it has made one
OBS_WIDTH, SLICES = hover_obs(GOAL[:3], pre=LAYOUT).size, LAYOUT.slices


def trimmed(trim: TrimConfig) -> LearntController:
    torch.manual_seed(0)
    filt = Filter(VLD_CFG, obs_dim=OBS_WIDTH, act_dim=ACT_DIM)
    policy = Policy(VLD_CFG.z_dim + VLD_CFG.s_dim, GOAL_DIM, AgentConfig(hidden=(16,)))
    return LearntController(filt, policy, DataConfig(), SLICES, seed=3, trim=trim)


def fly_beside(trim: TrimConfig, observations: list[np.ndarray], goals: list[np.ndarray]) -> list[np.ndarray]:
    """The trimmed controller's actions, each minus the action of the same policy alone (trim off), flown in
    lockstep on the same observations, given the goal moved by the trim the integral law predicts."""
    ctrl, alone = trimmed(trim), trimmed(TrimConfig(source="off"))
    ctrl.reset(goals[0])
    alone.reset(goals[0])
    committed = np.zeros((2, 8, 4), np.float32)
    expected, last_goal, last, last_pose, diffs = np.zeros(3), goals[0], None, None, []
    for k, (obs, goal) in enumerate(zip(observations, goals, strict=True)):
        if not np.array_equal(goal, last_goal):
            expected, last_goal = np.zeros(3), goal
        pose = obs[slice(*SLICES["mocap_pose"])]
        position = mocap_position(pose)
        offset = position - goal[:3]
        live = last_pose is not None and not np.array_equal(pose, last_pose)
        still = last is not None and np.linalg.norm(position - last) <= ctrl.still_mps * STEP_S
        if live and still and np.linalg.norm(offset) <= trim.radius_m:  # hovering near the goal, seen live
            expected = np.clip(expected + trim.gain_per_s * STEP_S * offset, -trim.limit_m, trim.limit_m)
        if k >= VLD_CFG.init_window - 1:  # the trim starts with the filter's state
            last, last_pose = position, pose
        a = ctrl.act(obs, committed, goal)
        b = alone.act(obs, committed, np.concatenate([goal[:3] - expected, goal[3:]]))
        diffs.append(np.abs(a - b).max())
    return diffs


def test_the_goal_trim_moves_the_goal_against_the_measured_offset_up_to_its_limit():
    """Hovering 10 cm off in x (and less in y, z) near the goal: from the second step with a state, each step
    moves the goal the policy sees by gain * 72 ms * offset the other way, until x reaches the 20 cm limit
    (after 28 steps). The tracker's noise moves the y and z sums by about 0.1 mm."""
    offset = np.array([0.1, -0.05, 0.02])
    trim = TrimConfig(source="mocap")
    observations = hovering(GOAL[:3] + offset, 40)
    assert max(fly_beside(trim, observations, [GOAL] * 40)) < 1e-5
    ctrl = trimmed(trim)
    ctrl.reset(GOAL)
    for obs in observations:
        ctrl.act(obs, np.zeros((2, 8, 4), np.float32), GOAL)
    assert ctrl.trim == pytest.approx([0.2, -0.05 * 37 * STEP_S, 0.02 * 37 * STEP_S], abs=5e-4)


def test_the_goal_trim_waits_for_the_goal_and_stillness_holds_through_a_dropout_and_restarts_with_a_new_goal():
    near, far = GOAL[:3] + np.array([0.1, 0.1, 0.0]), GOAL[:3] + np.array([0.4, 0.0, 0.0])
    dropout = hover_obs(near)
    dropout[slice(*SLICES["mocap_pose"])] = np.nan
    new_goal = GOAL + np.array([0.2, 0.0, 0.0, 0, 0, 0, 0])
    observations = [*hovering(far, 6), *hovering(near, 10, seed=1), *[dropout] * 3, *hovering(near, 3, seed=2),
                    *hovering(new_goal[:3] + 0.05, 4, seed=3)]  # fmt: skip
    goals = [GOAL] * 22 + [new_goal] * 4
    diffs = fly_beside(TrimConfig(source="mocap"), observations, goals)
    assert max(diffs) < 1e-5
    # The policy alone on the untrimmed goal: the same until the drone has hovered near for a step, then not.
    untrimmed = trimmed(TrimConfig(source="off"))
    ctrl = trimmed(TrimConfig(source="mocap"))
    for c in (ctrl, untrimmed):
        c.reset(GOAL)
    gaps = [np.abs(ctrl.act(o, np.zeros((2, 8, 4)), g) - untrimmed.act(o, np.zeros((2, 8, 4)), g)).max()
            for o, g in zip(observations, goals, strict=True)]  # fmt: skip
    assert max(gaps[:7]) == 0 and min(gaps[7:22]) > 1e-5


def test_the_goal_trim_holds_while_the_tracker_repeats_its_poses_to_the_bit():
    """A frozen tracker (the harness's mocap_freeze fault: one pose with fresh timestamps) reads as a drone
    hovering perfectly still. Integrating its stale offset flew the committed MocapVel controller into the
    walls: the trim holds until the poses move again."""
    trim = TrimConfig(source="mocap")
    live = hovering(GOAL[:3] + np.array([0.1, -0.1, 0.0]), 12)
    observations = [*live, *[live[-1]] * 10, *hovering(GOAL[:3] + np.array([0.1, -0.1, 0.0]), 5, seed=1)]
    assert max(fly_beside(trim, observations, [GOAL] * len(observations))) < 1e-5
    ctrl = trimmed(trim)
    ctrl.reset(GOAL)
    trims = []
    for obs in observations:
        ctrl.act(obs, np.zeros((2, 8, 4), np.float32), GOAL)
        trims.append(ctrl.trim.copy())
    assert np.abs(trims[11][:2]).min() > 0.02  # in x and y it integrated while the tracker was live
    assert all(np.array_equal(t, trims[11]) for t in trims[12:22])  # and held while it was frozen
    assert np.abs(trims[22] - trims[21])[:2].min() > 1e-3  # and goes on once the poses move again


def test_a_trim_that_cannot_work_is_refused():
    with pytest.raises(ValueError, match="trim source"):
        TrimConfig(source="gps")
    with pytest.raises(ValueError, match=">= 0"):
        TrimConfig(gain_per_s=-1.0)
    with pytest.raises(ValueError, match="sees no mocap"):
        LearntController(*parts_of(trimmed(TrimConfig(source="off"))), DataConfig(streams=("lidar",)), SLICES,
                         trim=TrimConfig(source="mocap"))  # fmt: skip
    with pytest.raises(ValueError, match="no readout"):
        LearntController(*parts_of(trimmed(TrimConfig(source="off"))), DataConfig(), SLICES,
                         trim=TrimConfig(source="readout"))  # fmt: skip


def parts_of(ctrl: LearntController) -> tuple:
    return ctrl.filter, ctrl.policy


def with_readout(relative_position: str, streams: tuple[str, ...] = DataConfig().streams) -> LearntController:
    """A controller whose model has a readout and the relative goal, as the committed ones do."""
    torch.manual_seed(0)
    cfg = VLDConfig(**{**VLD_CFG.__dict__, "reward_head": "readout", "relative_goal": True})
    filt = Filter(cfg, obs_dim=OBS_WIDTH, act_dim=ACT_DIM)
    policy = Policy(cfg.z_dim + cfg.s_dim, GOAL_DIM + relative_goal_dim(cfg), AgentConfig(hidden=(16,)))
    readout = mlp(cfg.z_dim, TRUTH_FEATURES, cfg.hidden)
    trim = TrimConfig(source="off", relative_position=relative_position)
    return LearntController(filt, policy, DataConfig(streams=streams), SLICES, readout=readout, trim=trim)


def relative_inputs(ctrl: LearntController, observations: list[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per step with a state: the relative goal the policy was given, and the readout's features."""
    seen = []
    forward = ctrl.policy.forward

    def spy(state, committed, goal, **kw):
        seen.append((goal[0, GOAL_DIM:].numpy().copy(), ctrl.readout(ctrl.z)[0].numpy().copy()))
        return forward(state, committed, goal, **kw)

    ctrl.policy.forward = spy
    ctrl.reset(GOAL)
    for obs in observations:
        ctrl.act(obs, np.zeros((2, 8, 4), np.float32), GOAL)
    return seen


def heading_frame(feat: np.ndarray, position: np.ndarray) -> np.ndarray:
    """The goal minus `position`, turned by minus the read-out heading: what the policy sees first."""
    c, s = feat[6:8] / np.hypot(*feat[6:8])
    d = GOAL[:3] - position
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]])


def test_the_relative_goal_takes_the_measured_position_and_the_readout_through_a_dropout():
    """The drone hovers 10 cm off the goal; an untrained readout reads a position far from it. With "mocap"
    (what "auto" is for a configuration with mocap) the policy's relative goal is the goal minus the measured
    position, in the read-out heading, while the mocap delivers, and minus the read-out one through a
    dropout; with "readout", always the read-out one. The velocity is the readout's either way."""
    position = GOAL[:3] + np.array([0.1, -0.05, 0.0])
    dropout = hover_obs(position)
    dropout[slice(*SLICES["mocap_pose"])] = np.nan
    observations = [*hovering(position, 6), dropout, *hovering(position, 2, seed=1)]
    assert with_readout("auto").relative_position == "mocap"
    for mode in ("mocap", "readout"):
        seen = relative_inputs(with_readout(mode), observations)
        assert len(seen) == len(observations) - VLD_CFG.init_window + 1
        for k, (rel, feat) in enumerate(seen):
            measured = mode == "mocap" and k != len(seen) - 3  # the dropout's step
            expected = heading_frame(feat, position if measured else feat[:3])
            assert np.abs(rel[:3] - expected).max() < 2e-3  # the tracker's noise, a fraction of a mm, aside
            assert np.linalg.norm(feat[:3] - position) > 0.1  # so the two kinds of step differ
            assert np.allclose(np.hypot(*rel[3:5]), np.hypot(*feat[3:5]), atol=1e-5) and rel[5] == feat[5]


def test_a_relative_position_that_cannot_work_is_refused():
    assert with_readout("auto", streams=("imu_attitude", "imu_acc")).relative_position == "readout"
    with pytest.raises(ValueError, match="relative_position"):
        TrimConfig(relative_position="gps")
    with pytest.raises(ValueError, match="relative_position 'mocap': its configuration sees no mocap"):
        with_readout("mocap", streams=("imu_attitude", "imu_acc"))
    with pytest.raises(ValueError, match="relative_position 'mocap': it has no relative goal"):
        LearntController(*parts_of(trimmed(TrimConfig(source="off"))), DataConfig(), SLICES,
                         trim=TrimConfig(source="off", relative_position="mocap"))  # fmt: skip
    # Without a relative goal nothing measured reaches the policy: "readout" (the policy alone) is what it flies.
    alone = LearntController(*parts_of(trimmed(TrimConfig(source="off"))), DataConfig(), SLICES,
                             trim=TrimConfig(source="off", relative_position="readout"))  # fmt: skip
    assert alone.relative_position == "readout" and alone.readout is None
