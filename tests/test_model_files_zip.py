"""SB3 zips read without torch (issue 29 item 5): the actor read from a zip's arrays is the one
``PPO.load`` builds, bit for bit, acts as SB3's ``predict`` does, imports neither torch nor
SB3, and takes the actor's side of the state dict only."""

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines.model_file import ModelBytes, ModelFileError
from tests.model_files import MODELS

SHIPPED_ZIPS = sorted(p.relative_to(MODELS) for p in MODELS.rglob("*.zip"))


@pytest.mark.parametrize("name", SHIPPED_ZIPS, ids=str)
def test_a_zip_read_without_torch_is_what_sb3_loads(name):
    """Every shipped zip: the actor read from its arrays alone (``read_zip_actor``) is the
    one ``PPO.load`` builds, bit for bit, with the same record (issue 29 item 5)."""
    from baselines.model_file import actor_of_policy
    from baselines.sb3_zip import load_ppo
    from baselines.zip_actor import read_zip_actor

    model = ModelBytes.read(MODELS / name)
    fast, record = read_zip_actor(model)
    ppo = load_ppo(model, device="cpu")
    sb3 = actor_of_policy(ppo.policy)
    assert fast.activation == sb3.activation and len(fast.weights) == len(sb3.weights)
    for a, b in zip(fast.weights + fast.biases, sb3.weights + sb3.biases, strict=True):
        assert a.dtype == b.dtype == np.float32
        np.testing.assert_array_equal(a, b)
    assert record == getattr(ppo, "residual_base", None)


def test_a_tanh_mlp_zip_read_without_torch_acts_as_sb3_does(tmp_path):
    """A two-hidden-layer tanh actor saved by SB3 (zero-width layers nowhere, a bias on every
    layer): the arrays' forward pass against SB3's own deterministic ``predict``."""
    import gymnasium as gym
    from stable_baselines3 import PPO

    from baselines.zip_actor import read_zip_actor

    class Features(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, (54,), np.float32)
        action_space = gym.spaces.Box(-1e6, 1e6, (4,), np.float32)  # predict clips to it

        def reset(self, *, seed=None, options=None):
            return np.zeros(54, np.float32), {}

        def step(self, action):
            return np.zeros(54, np.float32), 0.0, True, False, {}

    ppo = PPO("MlpPolicy", Features(), n_steps=64, device="cpu", seed=1,
              policy_kwargs={"net_arch": {"pi": [16, 8], "vf": [8]}})
    ppo.save(tmp_path / "tanh.zip")
    actor, record = read_zip_actor(ModelBytes.read(tmp_path / "tanh.zip"))
    assert [w.shape for w in actor.weights] == [(16, 54), (8, 16), (4, 8)]
    assert actor.activation == "tanh" and record is None
    x = np.random.default_rng(0).standard_normal((32, 54)).astype(np.float32)
    want = np.stack([ppo.predict(row, deterministic=True)[0] for row in x])
    np.testing.assert_allclose(actor(x), want, rtol=1e-5, atol=1e-6)


def test_reading_a_zip_imports_neither_torch_nor_sb3():
    """Evaluating a zip cost 15-50 s more than its .npz: importing torch and SB3 for
    ``PPO.load`` (issue 29 item 5).  Read in a fresh interpreter, the actor needs neither."""
    import subprocess
    import sys

    code = ("import sys\nfrom baselines.residual import load_actor_and_options\n"
            f"load_actor_and_options({str(MODELS / 'residual_ppo.zip')!r})\n"
            "print(sorted(m for m in ('torch', 'stable_baselines3') if m in sys.modules))")
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=root, env={**__import__("os").environ,
                                                    "PYTHONPATH": str(root)})
    assert out.stdout.strip() == "[]"


def test_the_actor_of_a_state_dict_reads_the_actor_side_only():
    """By hand: the policy net's layers in order, then the action net; the critic's and
    ``log_std`` are not read, and a parameter that could feed the actor but is not one of
    those (a shared net) is refused, not dropped."""
    from baselines.zip_actor import actor_of_state_dict

    rng = np.random.default_rng(5)
    w0, w2 = rng.standard_normal((6, 54)), rng.standard_normal((3, 6))
    wa, ba = rng.standard_normal((4, 3)), rng.standard_normal(4)
    state = {"mlp_extractor.policy_net.2.weight": w2, "mlp_extractor.policy_net.0.weight": w0,
             "action_net.weight": wa, "action_net.bias": ba, "log_std": np.zeros(4),
             "mlp_extractor.value_net.0.weight": rng.standard_normal((5, 54)),
             "value_net.weight": rng.standard_normal((1, 5)), "critic_extra.weight": np.ones(1)}
    actor = actor_of_state_dict(state, "relu", "m")
    x = rng.standard_normal((7, 54)).astype(np.float32)
    want = np.maximum(np.maximum(x @ w0.T, 0) @ w2.T, 0) @ wa.T + ba
    np.testing.assert_allclose(actor(x), want, rtol=1e-4, atol=1e-5)
    with pytest.raises(ModelFileError, match=r"m: actor parameters \['mlp_extractor.shared_net"):
        actor_of_state_dict(state | {"mlp_extractor.shared_net.0.weight": w0}, "relu", "m")
