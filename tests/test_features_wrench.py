"""The ``"wrench"`` features (``baselines.features.WrenchFeatures``): the added entries by hand
on a constructed observation and on a flown base, no peer data, the width through a history
and the training env, and a policy file that records them flying as it was trained."""

import numpy as np
import pytest

from baselines.features import (
    ARM_SCALE,
    FEATURE_DIM,
    FEATURE_KINDS,
    WRENCH_FEATURE_DIM,
    WRENCH_PARTS,
    feature_dim,
    make_features,
    wrench_parts,
)
from baselines.model_file import ModelFileError, policy_file_bytes
from baselines.residual import ResidualPolicy, base_record, load_actor_and_options
from cotransport_env.config import load_config
from cotransport_env.control.distributed import DistributedWrenchController
from cotransport_env.control.observation import OBS_DIM, OBS_SLICES
from tests.shipped import controller_stream, peer_scrambled, random_actor, tiny_ppo


def _observer_base():
    from train.ppo.run import base_gains

    return base_gains("observer")


def test_the_widths():
    assert WRENCH_FEATURE_DIM == FEATURE_DIM + 3 * WRENCH_PARTS == 54 + 60
    assert [feature_dim(k) for k in FEATURE_KINDS] == [54, 54, 54, 114]
    with pytest.raises(ValueError, match=r"features 'bogus'; allowed: \('own'"):
        feature_dim("bogus")


def test_the_added_entries_by_hand():
    """A robot yawed by +90 degrees (``R^T (a, b, c) = (b, -a, c)``), m = 2 kg, N = 4."""
    obs = np.zeros(OBS_DIM)
    obs[OBS_SLICES["rotation"]] = [0, -1, 0, 1, 0, 0, 0, 0, 1]
    obs[OBS_SLICES["mass"]], obs[OBS_SLICES["num_quadrotors"]] = 2.0, 4
    g = 9.8
    wrench = [2 * g + 0.3, 0.1, -0.2, 0.05]
    estimate = [1.0, 2.0, 3.0, 0.1, 0.2, 0.3]
    integral = [0.5, 0.0, -0.5, 0.05, 0.1, 0.0]
    thrusts = 2 * g / 16 + np.array([0.01, 0.02, -0.03, 0.0])
    expected = [0.3, 0.2, -0.4, 0.1,  # f_z - m g (/1 N), tau (/0.5 N m)
                2.0, -1.0, 3.0, 0.2, 0.4, 0.6,  # R^T d_F (/1 N), d_tau (/0.5 N m)
                0.0, -0.5, -0.5, 0.1, 0.2, 0.0,  # R^T k_ip I_p, k_iR I_R
                0.1, 0.2, -0.3, 0.0]  # f_b - m g / (4 N), / 0.1 N
    got = wrench_parts(obs, wrench, estimate, integral, thrusts, g)
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_the_map_on_a_flown_observer_base():
    """On a flown stream: the first 54 entries are the equilibrium features bit for bit, the
    next 20 the base's own command (as the allocation teacher captures it), estimate, integral
    terms and thrusts of this step, then those times ``p_x`` and ``p_y`` of the attachment."""
    cfg = load_config("paper_robust", **{"attachments.angle_jitter": 0.3})
    base = _observer_base()
    pol = ResidualPolicy(None, cfg, base=base, features="wrench")
    twin = ResidualPolicy(None, cfg, base=base, features="equilibrium")
    seen, inner = {}, pol.base.wrench

    def wrench(obs, bias=None):  # an independent record of what the base commands
        seen["wrench"] = np.nan_to_num(out := inner(obs, bias))
        return out

    pol.base.wrench = wrench
    for obs in controller_stream(cfg, 30, 2):
        f_base, _, x = pol.base_and_features(obs)
        _, _, x_eq = twin.base_and_features(obs)
        assert x.shape == (16, 114) and x.dtype == np.float32
        np.testing.assert_array_equal(x[:, :54], x_eq)
        b = pol.base
        I_p, I_R = b.integrals
        integral = np.c_[b.position_gains(obs) * I_p, b.integral.kiR * I_R]
        np.testing.assert_array_equal(b.last_thrusts, f_base)
        parts = wrench_parts(obs, seen["wrench"], b.estimates, integral, f_base,
                             pol.controller.gravity)
        np.testing.assert_allclose(x[:, 54:74], parts, rtol=1e-6, atol=1e-6)
        d, cos_a, sin_a = obs[:, OBS_SLICES["attachment"]].T
        np.testing.assert_allclose(x[:, 74:94], parts * (d * cos_a / ARM_SCALE)[:, None],
                                   rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(x[:, 94:], parts * (d * sin_a / ARM_SCALE)[:, None],
                                   rtol=1e-6, atol=1e-6)
    assert np.all(np.abs(parts[:, 4:10]).max(0) > 1e-3)  # the observer has estimated


def test_the_plain_controller_has_no_command_to_read():
    cfg = load_config("hard")
    ctrl = DistributedWrenchController.from_config(cfg)
    with pytest.raises(ValueError, match="features 'wrench'.*integral or observer base"):
        make_features("wrench", ctrl, cfg.sim.control_dt, ctrl)
    with pytest.raises(ValueError, match="integral or observer base"):
        ResidualPolicy(None, cfg, features="wrench")


def test_another_robots_observation_leaves_this_robots_features_and_action_unchanged():
    """Peer independence with a history: robot 0's features and actions over 20 steps are
    bit for bit the same when every other row is scrambled at every step; theirs are not."""
    cfg = load_config("hard")
    options = dict(base=_observer_base(), features="wrench", history=2, history_stride=3,
                   team_scaled=True, margin_clipped=True)
    actor = random_actor(2 * WRENCH_FEATURE_DIM, seed=2)
    pol, twin = ResidualPolicy(actor, cfg, **options), ResidualPolicy(actor, cfg, **options)
    for obs, scrambled in peer_scrambled(controller_stream(cfg, 20)):
        *_, x = pol.base_and_features(obs)
        *_, y = twin.base_and_features(scrambled)
        np.testing.assert_array_equal(x[0], y[0])
        assert not np.array_equal(x[1:, 54:], y[1:, 54:])
        a, b = pol.actions(pol.history(x)), twin.actions(twin.history(y))
        np.testing.assert_array_equal(a[0], b[0])


def test_the_training_env_feeds_the_wide_stack_the_policy_flies():
    """``--features wrench --history 2``: each robot observes 2 x 114 entries, bit for bit the
    stack ``ResidualPolicy`` computes from the same raw observations."""
    from train.ppo import model as ppo_model
    from train.ppo import options as ppo_options
    from train.ppo import run as ppo_run

    args = ppo_options.parse_args(["--mixture", "none", "--num-envs", "2", "--features",
                                   "wrench", "--history", "2", "--history-stride", "2"])
    base, cfg = ppo_run.base_gains(args.base), ppo_run.resolve_config(args)
    env = ppo_model.run_env(args, cfg, 0, base, None)
    assert env.observation_space.shape == (2 * WRENCH_FEATURE_DIM,)
    inner = env
    while not hasattr(inner, "_obs"):
        inner = inner.venv
    twin = ResidualPolicy(None, cfg, base=base, features="wrench",
                          **ppo_options.switches(args), **ppo_options.history_options(args))
    obs = env.reset()
    for _ in range(6):
        np.testing.assert_array_equal(obs, twin.history(twin.base_and_features(inner._obs)[2]))
        obs, *_ = env.step(np.zeros((env.num_envs, 4), np.float32))
    assert np.any(obs[:, WRENCH_FEATURE_DIM + 54:])


def test_a_policy_file_records_the_kind_and_flies_it(tmp_path):
    """A 114-input actor with a ``"wrench"`` record round-trips through an ``.npz``: the loaded
    options name the kind, ``ResidualPolicy.load`` and ``train/evaluate.py --extra-model`` fly
    what the policy built from the options flies; a 54-input actor with that record is
    refused, naming the width."""
    from train.evaluation.options import parse_args
    from train.evaluation.run import policy_factories

    base = _observer_base()
    record = base_record(base, "wrench", team_scaled=True, margin_clipped=True,
                         residual_scale=0.3)
    assert record["features"] == "wrench"
    with pytest.raises(ModelFileError, match="layers chain from 114 inputs"):
        policy_file_bytes(random_actor(FEATURE_DIM), record)
    path = tmp_path / "w.npz"
    actor = random_actor(WRENCH_FEATURE_DIM, seed=4)
    path.write_bytes(policy_file_bytes(actor, record))
    loaded_actor, options = load_actor_and_options(path)
    assert options == {"base": base, "features": "wrench", "residual_scale": 0.3,
                       "team_scaled": True, "margin_clipped": True, "saturation_gated": False,
                       "saturation_scheduled": False}
    cfg = load_config("paper_robust", **{"attachments.radius_spread": [0.3, 0.8]})
    built = ResidualPolicy(actor, cfg, **options)
    zero = ResidualPolicy(lambda x: np.zeros((len(x), 4)), cfg, **options)
    loaded = ResidualPolicy.load(path, cfg)
    args = parse_args(["--scenario", "paper_robust", "--policy", "controller",
                       "--extra-model", f"w={path}"])
    flown = policy_factories(args)["w"](cfg)
    moved = False
    for obs in controller_stream(cfg, 12, 2, seed=3):
        expected = built.act(obs)
        np.testing.assert_array_equal(loaded.act(obs), expected)
        np.testing.assert_array_equal(flown.act(obs), expected)
        moved |= not np.allclose(expected, zero.act(obs))
    assert moved


def test_the_options_refuse_what_the_wide_features_cannot_build():
    from train.common import UsageError
    from train.ppo.options import FEATURES, check_args, parse_args

    assert FEATURES == FEATURE_KINDS
    check_args(parse_args(["--features", "wrench"]))
    for extra, match in ((["--base", "controller", "--teacher", "none"], "--base controller"),
                         (["--init", "some.npz"], "--init"),
                         (["--privileged-critic", "--teacher", "none"], "--privileged-critic")):
        with pytest.raises(UsageError, match=match):
            check_args(parse_args(["--features", "wrench"] + extra))


def test_an_sb3_zip_trained_on_the_wrench_features_reads_without_torch_and_flies_its_actor(
        tmp_path):
    """A PPO model built with ``--features wrench`` saves a zip whose record names the kind;
    the zip read without torch, its ``.npz`` export and the torch actor give the same thrusts
    (float32 sums aside) on a flown observer stream of a spread ring."""
    from baselines.residual import policy_actor
    from train.ppo.run import base_gains

    args, _, model, zip_path, npz_path = tiny_ppo(tmp_path, "--features", "wrench",
                                                  "--teacher", "none")
    base = base_gains(args.base)
    options = load_actor_and_options(zip_path)[1]
    assert options["base"] == base
    assert options["features"] == "wrench" == load_actor_and_options(npz_path)[1]["features"]
    flown = load_config("paper_robust", action_mode="residual",
                        **{"attachments.radius_spread": [0.3, 0.8]})
    torch_policy = ResidualPolicy(policy_actor(model.policy), flown, **options)
    from_zip, from_npz = (ResidualPolicy.load(p, flown) for p in (zip_path, npz_path))
    for obs in controller_stream(flown, 10, 1, seed=2):
        expected, zipped = torch_policy.act(obs), from_zip.act(obs)  # each steps its state once
        np.testing.assert_allclose(zipped, expected, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(from_npz.act(obs), zipped)
    assert from_zip.features.dim == WRENCH_FEATURE_DIM
