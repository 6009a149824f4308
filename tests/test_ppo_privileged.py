"""The asymmetric actor-critic of train/ppo_residual.py --privileged-critic
(train/ppo/privileged.py): what the critic reads, by hand, and an actor that never reads it."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines.model_file import FEATURE_DIM, actor_of_policy
from baselines.residual import policy_actor
from cotransport_env.envs.sb3 import make_sb3_vec_env
from train.ppo import model as ppo_model
from train.ppo import options as ppo_options
from train.ppo import privileged as ppo_privileged
from train.ppo import run as ppo_run

P = ppo_privileged.PRIVILEGED_DIM


def test_privileged_state_by_hand():
    """Two copies at their reset: the position error is the drawn initial error (0.1 m long),
    the velocity error zero, time zero, N and the mass ratio as configured; the hover torque
    of a centro-symmetric ring about a CoM offset c is m g (c_y, -c_x) (eq. (2) with the
    offset, ``assembly_mixing``): here |c| = 3 cm in every episode ("circle")."""
    venv = make_sb3_vec_env(2, "paper_robust", seed=3, action_mode="thrust",
                            **{"disturbances.com_offset": 0.03,
                               "disturbances.com_offset_mode": "circle",
                               "disturbances.mass_error": 0.0,
                               "attachments.perturbation_radius": 0.0})
    venv.reset()
    p = ppo_privileged.team_privileged(venv)
    cfg = venv.config
    assert p.shape == (2, P)
    np.testing.assert_allclose(np.linalg.norm(p[:, 0:3], axis=1), cfg.initial.position_error,
                               rtol=1e-9)
    np.testing.assert_allclose(p[:, 3:6], 0.0, atol=1e-12)
    mg = cfg.payload.mass * cfg.payload.gravity
    np.testing.assert_allclose(np.linalg.norm(p[:, 15:17], axis=1), mg * 0.03, rtol=1e-9)
    np.testing.assert_allclose(p[:, 17], 0.0, atol=1e-9)  # thrust along z: no yaw torque
    np.testing.assert_allclose(p[:, 18:], [[0.0, 8, 0.0]] * 2, atol=1e-12)
    rows = ppo_privileged.privileged_state(venv)
    assert rows.shape == (16, P) and rows.dtype == np.float32
    np.testing.assert_allclose(rows[8], p[1] / ppo_privileged._SCALE, rtol=1e-6)


def test_the_actor_never_reads_the_privileged_inputs(tmp_path):
    """After PPO updates with a large step, the actor's weights on the privileged inputs are
    still exactly zero: its action on (x, p) is its action on (x, 0), and the exported actor
    (54 features in) gives the same actions."""
    args = ppo_options.parse_args(["--mixture", "none", "--num-envs", "2", "--n-steps", "16",
                                   "--batch-size", "64", "--n-epochs", "2", "--critic-warmup",
                                   "0", "--learning-rate", "0.01", "--privileged-critic"])
    base = ppo_run.base_gains(args.base)
    env = ppo_model.run_env(args, ppo_run.resolve_config(args), 0, base, None)
    assert env.observation_space.shape == (FEATURE_DIM + P,)
    model = ppo_model.build_model(args, env, tmp_path, base)
    before = actor_of_policy(model.policy).weights[0].copy()
    model.learn(64)
    W = actor_of_policy(model.policy).weights[0]
    assert np.all(W[:, FEATURE_DIM:] == 0) and not np.array_equal(W, before)
    rng = np.random.default_rng(0)
    x = rng.standard_normal((50, FEATURE_DIM)).astype(np.float32)
    p = 10 * rng.standard_normal((50, P)).astype(np.float32)
    act = policy_actor(model.policy)
    full = act(np.concatenate([x, p], 1))
    np.testing.assert_array_equal(full, act(np.concatenate([x, 0 * p], 1)))
    deployed = ppo_privileged.deployed_actor(actor_of_policy(model.policy))
    np.testing.assert_allclose(deployed(x), full, rtol=1e-5, atol=1e-6)


def test_a_privileged_run_resumes_with_its_actor_still_blind(tmp_path):
    """A resume rebuilds the model, loads the zip's weights and counter, and masks the
    privileged inputs again: after more updates they still have weight zero."""
    import json

    from baselines.residual import load_actor
    from train import ppo_residual

    run = tmp_path / "run"
    small = ["--mixture", "none", "--num-envs", "1", "--n-steps", "16", "--batch-size", "64",
             "--n-epochs", "1", "--eval-episodes", "1", "--confirm-episodes", "2",
             "--eval-steps", "10", "--critic-warmup", "0", "--learning-rate", "0.01",
             "--privileged-critic", "--teacher", "none", "--saturation-gated",
             "--residual-scale", "0.1", "--no-progress-bar"]
    ppo_residual.main(["--total-timesteps", "128", "--run-dir", str(run)] + small)
    ppo_residual.main(["--resume", str(run), "--total-timesteps", "384", "--no-progress-bar"])
    state = json.loads((run / "state.json").read_text())
    assert state["num_timesteps"] >= 384 and state["resumes"] == 1
    from stable_baselines3 import PPO

    params = PPO.load(run / "last.zip", device="cpu").policy.state_dict()
    first = params["mlp_extractor.policy_net.0.weight"].numpy()
    assert first.shape[1] == FEATURE_DIM + P and np.all(first[:, FEATURE_DIM:] == 0)
    assert load_actor(run / "best.npz").weights[0].shape[1] == FEATURE_DIM
