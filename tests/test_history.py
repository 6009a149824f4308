"""``--history K --history-stride S`` (``baselines.history``, ``train.ppo.history``): the stack of
a robot's own last feature vectors, newest first.  By hand, against SB3's ``VecFrameStack``,
one frame as today's actor exactly, per-row resets, no peer data, and the trained model's files
(zip, ``.npz``, resume) flying the stack the training env fed it."""

import numpy as np
import pytest

from baselines.history import MAX_FRAMES, MAX_STRIDE, FeatureHistory, history_from_record
from baselines.model_file import (
    FEATURE_DIM,
    ModelBytes,
    ModelFileError,
    NumpyActor,
    policy_file_bytes,
    read_policy_file,
)
from baselines.residual import ResidualPolicy, base_record, load_actor_and_options, policy_actor
from baselines.sb3_zip import load_ppo
from baselines.zip_actor import export_npz
from cotransport_env.config import load_config
from tests.shipped import controller_stream, peer_scrambled
from tests.shipped import random_actor as _actor

D = 5  # feature width of the hand-made streams


def _stream(cfg, steps, seed=0):
    return controller_stream(cfg, steps, 2, seed)


def test_the_stack_by_hand_with_zeros_before_the_start_and_per_row_resets():
    """K = 3, S = 2: at step t the stack is [x_t, x_{t-2}, x_{t-4}], zero before the episode;
    a reset of one row zeroes that row's past alone."""
    h = FeatureHistory(3, 2)
    x = lambda t: np.array([[t, 10 + t], [100 + t, 110 + t]], float)  # noqa: E731  (2 rows, 2)
    for t in range(7):
        got = h(x(t))
        assert got.shape == (2, 6) and got.dtype == np.float32
        want = np.concatenate([x(t - j) if t - j >= 0 else np.zeros((2, 2))
                               for j in (0, 2, 4)], 1)
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(h.peek(x(7)), np.concatenate([x(7), x(5), x(3)], 1))
    h.reset(np.array([False, True]))  # row 1 starts an episode, row 0 goes on
    got = h(x(7))
    np.testing.assert_array_equal(got[0], np.r_[x(7)[0], x(5)[0], x(3)[0]])
    np.testing.assert_array_equal(got[1], np.r_[x(7)[1], np.zeros(4)])
    got = h(x(8))
    np.testing.assert_array_equal(got[1], np.r_[x(8)[1], np.zeros(4)])
    np.testing.assert_array_equal(h(x(9))[1], np.r_[x(9)[1], x(7)[1], np.zeros(2)])
    h.reset()
    np.testing.assert_array_equal(h(x(0)[:1]), np.r_[x(0)[0], np.zeros(4)][None])
    one = FeatureHistory(1, 5)
    xs = x(3)
    assert one(xs) is xs and one.peek(xs) is xs


@pytest.mark.parametrize("frames, stride", [(0, 1), (2, 0), (True, 1), (2.0, 1)])
def test_bad_history_arguments_are_refused(frames, stride):
    with pytest.raises(ValueError, match="history (frames|stride)"):
        FeatureHistory(frames, stride)


def _scripted_vec_env(lengths):
    """A DummyVecEnv of envs whose observation is (env, episode, step) padded to D and whose
    episodes last ``lengths[i]`` steps: the same stream on every build."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    class Scripted(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, (D,), np.float32)
        action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

        def __init__(self, i):
            self.i, self.episode, self.t = i, -1, 0

        def _obs(self):
            return np.array([self.i, self.episode, self.t, 1, -1], np.float32) + 1

        def reset(self, seed=None, options=None):
            self.episode, self.t = self.episode + 1, 0
            return self._obs(), {}

        def step(self, action):
            self.t += 1
            return self._obs(), 0.0, self.t >= lengths[self.i], False, {}

    return DummyVecEnv([lambda i=i: Scripted(i) for i in range(len(lengths))])


def test_stride_one_is_sb3s_frame_stack_newest_first_terminal_observations_included():
    """SB3's VecFrameStack on the same scripted stream (episodes of 3, 5 and 7 steps, so the
    sub-envs end apart): our stack is its frames in the reverse order, at every step and in
    every terminal observation."""
    from stable_baselines3.common.vec_env import VecFrameStack

    from train.ppo.history import history_vec_env

    K = 4
    ours, theirs = history_vec_env(_scripted_vec_env([3, 5, 7]), K), \
        VecFrameStack(_scripted_vec_env([3, 5, 7]), K)
    assert ours.observation_space.shape == theirs.observation_space.shape == (K * D,)
    flip = lambda v: np.concatenate(np.split(v, K, -1)[::-1], -1)  # noqa: E731
    np.testing.assert_array_equal(ours.reset(), flip(theirs.reset()))
    ended = 0
    for _ in range(20):
        a = np.zeros((3, 1), np.float32)
        o1, _, d1, i1 = ours.step(a)
        o2, _, d2, i2 = theirs.step(a)
        np.testing.assert_array_equal(d1, d2)
        np.testing.assert_array_equal(o1, flip(o2))
        for k in np.flatnonzero(d1):
            np.testing.assert_array_equal(i1[k]["terminal_observation"],
                                          flip(i2[k]["terminal_observation"]))
            ended += 1
    assert ended >= 6
    assert history_vec_env(theirs, 1) is theirs  # one frame: the features' own env


def test_one_frame_is_todays_actor_exactly_and_zero_past_weights_too():
    """``history=1`` is today's policy bit for bit (the record has no history key), and a
    K-frame actor whose weights on the past frames are zero flies the 1-frame actor (to
    float32 rounding)."""
    cfg = load_config("hard")
    assert base_record(None, "own", history=1, history_stride=7) == base_record(None, "own")
    one = _actor(FEATURE_DIM)
    W0 = one.weights[0]
    padded = NumpyActor((np.concatenate([W0, np.zeros((len(W0), 2 * FEATURE_DIM),
                                                      np.float32)], 1),) + one.weights[1:],
                        one.biases, "tanh")
    today = ResidualPolicy(one, cfg, features="equilibrium", team_scaled=True)
    same = ResidualPolicy(one, cfg, features="equilibrium", team_scaled=True, history=1,
                          history_stride=3)
    stacked = ResidualPolicy(padded, cfg, features="equilibrium", team_scaled=True, history=3,
                             history_stride=2)
    zero = ResidualPolicy(lambda x: np.zeros((len(x), 4)), cfg, features="equilibrium")
    moved = False
    for obs in _stream(cfg, 12):
        a = today.act(obs)
        moved |= bool(np.any(a != zero.act(obs)))
        np.testing.assert_array_equal(same.act(obs), a)
        # float32 products of 54 and 162 columns round apart (BLAS blocks them differently)
        np.testing.assert_allclose(stacked.act(obs), a, rtol=0, atol=1e-6)
    assert moved


def test_the_history_resets_per_row_and_with_the_episode():
    """After ``reset(mask)`` the masked robots act as a fresh policy on the new stream (their
    history and integrators start again), the others go on with their past; the past is read
    (a history-less twin acts differently)."""
    cfg = load_config("hard")
    n = cfg.attachments.num_quadrotors
    actor = _actor(3 * FEATURE_DIM, seed=1)
    options = dict(features="own", history=3, history_stride=2)
    stream, new = _stream(cfg, 18, seed=0), _stream(cfg, 9, seed=10)
    mask = np.arange(2 * n) < n  # the first copy's robots start an episode, the second's go on
    pol, fresh, goes_on = (ResidualPolicy(actor, cfg, **options) for _ in range(3))
    for obs in stream[:9]:
        pol.act(obs)
        goes_on.act(obs)
    pol.reset(mask)
    for t in range(9, 18):
        obs = np.concatenate([new[t - 9][:n], stream[t][n:]])
        a = pol.act(obs)
        np.testing.assert_array_equal(a[mask], fresh.act(obs)[mask])
        np.testing.assert_array_equal(a[~mask], goes_on.act(stream[t])[~mask])
    nothing = ResidualPolicy(actor, cfg, **options)
    assert not np.array_equal(nothing.act(obs)[~mask], a[~mask])  # the past counts


def test_another_robots_observation_leaves_this_robots_action_unchanged():
    """Peer independence with a history: robot 0's actions over 15 steps are bit for bit the
    same when every other row is scrambled at every step (the same batch size)."""
    cfg = load_config("hard")
    actor = _actor(4 * FEATURE_DIM, seed=2)
    options = dict(features="equilibrium", history=4, history_stride=3, team_scaled=True,
                   margin_clipped=True)
    from train.tune_integral import TUNED_PATH, load_gains

    options["base"] = load_gains(TUNED_PATH)
    pol, twin = ResidualPolicy(actor, cfg, **options), ResidualPolicy(actor, cfg, **options)
    for obs, scrambled in peer_scrambled(_stream(cfg, 15)):
        np.testing.assert_array_equal(twin.act(scrambled)[0], pol.act(obs)[0])


@pytest.mark.parametrize("history, match", [
    ({"frames": 0, "stride": 1}, r"history.frames 0; allowed: an integer in \[1, 64\]"),
    ({"frames": 2, "stride": 101}, r"history.stride 101; allowed: an integer in \[1, 100\]"),
    ({"frames": 2}, "history"),
    (3, "history")])
def test_a_bad_history_record_is_refused_naming_the_field(history, match):
    with pytest.raises(ValueError, match=match):
        history_from_record({"name": "controller", "history": history})


def test_a_policy_file_must_match_its_history(tmp_path):
    """An ``.npz`` whose first layer does not take 54 K inputs for its record's K is refused;
    the right width loads with the history in its options."""
    record = base_record(None, "own", history=2, history_stride=5)
    with pytest.raises(ModelFileError, match="layers chain from 108 inputs"):
        policy_file_bytes(_actor(FEATURE_DIM), record)
    path = tmp_path / "h.npz"
    path.write_bytes(policy_file_bytes(_actor(2 * FEATURE_DIM), record))
    actor, options = load_actor_and_options(path)
    assert options == {"base": None, "features": "own", "history": 2, "history_stride": 5,
                       "team_scaled": False, "margin_clipped": False, "saturation_gated": False,
                       "saturation_scheduled": False}
    bad = policy_file_bytes(_actor(FEATURE_DIM), base_record(None, "own"))
    import io
    import zipfile

    z = zipfile.ZipFile(io.BytesIO(bad))
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as w:
        for name in z.namelist():
            data = z.read(name)
            if name == "options.npy":
                buf = io.BytesIO()
                np.save(buf, np.array('{"name": "controller", "history": {"frames": 2, '
                                      '"stride": 1}}'))
                data = buf.getvalue()
            w.writestr(name, data)
    with pytest.raises(ModelFileError, match="from 108 inputs"):
        read_policy_file(ModelBytes(tmp_path / "bad.npz", out.getvalue()))


def _history_run_parts(tmp_path):
    from train.ppo import model as ppo_model
    from train.ppo import options as ppo_options
    from train.ppo import run as ppo_run

    args = ppo_options.parse_args(["--mixture", "none", "--num-envs", "2", "--n-steps", "16",
                                   "--batch-size", "64", "--n-epochs", "2", "--critic-warmup",
                                   "0", "--learning-rate", "0.01", "--history", "3",
                                   "--history-stride", "2"])
    base = ppo_run.base_gains(args.base)
    cfg = ppo_run.resolve_config(args)
    env = ppo_model.run_env(args, cfg, 0, base, None)
    return args, cfg, base, env, ppo_model.build_model(args, env, tmp_path, base)


def test_the_training_env_feeds_the_stack_the_policy_flies(tmp_path):
    """Each robot's observation in the training env is bit for bit what ``ResidualPolicy``
    (with the run's options) computes from the same raw observations: the same features and
    the same stack, newest first."""
    args, cfg, base, env, _ = _history_run_parts(tmp_path)
    assert env.observation_space.shape == (3 * FEATURE_DIM,)
    inner = env
    while not hasattr(inner, "_obs"):  # the base-residual env: its raw thrust-mode rows
        inner = inner.venv
    from train.ppo.options import history_options, switches

    twin = ResidualPolicy(None, cfg, base=base, features=args.features,
                          **switches(args), **history_options(args))
    obs = env.reset()
    for step in range(8):
        np.testing.assert_array_equal(obs, twin.history(twin.base_and_features(inner._obs)[2]))
        if step < 4:  # before S (K - 1) steps the oldest frame is the zero before the start
            assert not np.any(obs[:, 2 * FEATURE_DIM:])
        obs, *_ = env.step(np.zeros((env.num_envs, 4), np.float32))
    assert np.any(obs[:, 2 * FEATURE_DIM:])


def test_a_history_model_round_trips_through_its_zip_npz_and_resume_load(tmp_path):
    """After PPO updates, the model's actor, its zip read without torch, its ``.npz`` and its
    ``load_ppo`` (resume) give the same actions on 162 inputs; ``ResidualPolicy.load`` of the
    zip and of the ``.npz`` rebuild the history and fly alike."""
    from train.ppo.options import history_options, switches

    args, cfg, base, env, model = _history_run_parts(tmp_path)
    model.learn(64)
    zip_path, npz_path = tmp_path / "m.zip", tmp_path / "m.npz"
    model.save(zip_path)
    export_npz(zip_path, npz_path)
    x = np.random.default_rng(0).standard_normal((40, 3 * FEATURE_DIM)).astype(np.float32)
    want = policy_actor(model.policy)(x)
    assert np.abs(want).max() > 1e-3  # the output layer moved from zero
    from_zip, options = load_actor_and_options(zip_path)
    from_npz, npz_options = load_actor_and_options(npz_path)
    assert options == npz_options == {"base": base, "features": args.features} \
        | switches(args) | history_options(args)
    np.testing.assert_allclose(from_zip(x), want, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(from_npz(x), from_zip(x))
    resumed = load_ppo(ModelBytes.read(zip_path), device="cpu")
    assert resumed.observation_space.shape == (3 * FEATURE_DIM,)
    np.testing.assert_array_equal(policy_actor(resumed.policy)(x), want)
    a, b = ResidualPolicy.load(zip_path, cfg), ResidualPolicy.load(npz_path, cfg)
    assert (a.history.frames, a.history.stride) == (b.history.frames, b.history.stride) == (3, 2)
    for obs in _stream(cfg, 6):
        np.testing.assert_array_equal(a.act(obs), b.act(obs))


def test_the_options_bounds_agree_and_bad_options_are_refused():
    from train.common import UsageError
    from train.ppo import options as ppo_options

    assert (ppo_options.MAX_FRAMES, ppo_options.MAX_STRIDE) == (MAX_FRAMES, MAX_STRIDE)
    for argv, match in ((["--history", "0"], "--history"),
                        (["--history", "65"], r"--history.*\[1, 64\]"),
                        (["--history-stride", "101"], r"--history-stride.*\[1, 100\]"),
                        (["--history", "2", "--privileged-critic"], "--privileged-critic")):
        with pytest.raises(UsageError, match=match):
            ppo_options.check_args(ppo_options.parse_args(argv))


def test_evaluate_flies_a_history_model_as_residual_policy_load_does(tmp_path):
    """``train/evaluate.py --extra-model`` builds the policy of a history ``.npz`` with its
    stack (per robot, from the episode's start): the same actions as ``ResidualPolicy.load``
    step after step, with the past in its stack."""
    from train.evaluation.options import parse_args
    from train.evaluation.run import policy_factories

    path = tmp_path / "h.npz"
    path.write_bytes(policy_file_bytes(_actor(3 * FEATURE_DIM, seed=3),
                                       base_record(None, "own", history=3, history_stride=4)))
    args = parse_args(["--scenario", "hard", "--policy", "controller",
                       "--extra-model", f"h={path}"])
    cfg = load_config("hard")
    flown, loaded = policy_factories(args)["h"](cfg), ResidualPolicy.load(path, cfg)
    for obs in _stream(cfg, 10):
        np.testing.assert_array_equal(flown.act(obs), loaded.act(obs))
    assert (flown.history.frames, flown.history.stride) == (3, 4)
    assert np.any(flown.history.peek(np.zeros((len(obs), FEATURE_DIM)))[:, FEATURE_DIM:])


def test_a_history_run_trains_resumes_and_writes_history_files(tmp_path):
    """``train/ppo_residual.py --history 2 --history-stride 3`` end to end: the run, a resume
    (its zip loads with its 108 inputs, its options checked against the run's), and the run's
    files all record the history."""
    import json

    from train import ppo_residual
    from train.common import UsageError

    run = tmp_path / "run"
    small = ["--mixture", "none", "--num-envs", "1", "--n-steps", "16", "--batch-size", "64",
             "--n-epochs", "1", "--eval-episodes", "1", "--confirm-episodes", "2",
             "--eval-steps", "10", "--critic-warmup", "0", "--learning-rate", "0.01",
             "--history", "2", "--history-stride", "3", "--no-progress-bar",
             "--teacher", "none", "--saturation-gated", "--residual-scale", "0.1"]
    ppo_residual.main(["--total-timesteps", "128", "--run-dir", str(run)] + small)
    with pytest.raises(UsageError, match="--history 3 does not match"):
        ppo_residual.main(["--resume", str(run), "--history", "3"])
    ppo_residual.main(["--resume", str(run), "--total-timesteps", "384", "--no-progress-bar"])
    state = json.loads((run / "state.json").read_text())
    assert state["num_timesteps"] >= 384 and state["resumes"] == 1
    assert json.loads((run / "base.json").read_text())["history"] == {"frames": 2, "stride": 3}
    for name in ("best", "last", "start"):
        actor, options = load_actor_and_options(run / f"{name}.zip")
        assert actor.weights[0].shape[1] == 2 * FEATURE_DIM
        assert (options["history"], options["history_stride"]) == (2, 3)
    assert load_actor_and_options(run / "best.npz")[0].weights[0].shape[1] == 2 * FEATURE_DIM
