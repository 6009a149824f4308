"""The shipped policies, built fresh per call; each policy file is loaded once per test session."""

from __future__ import annotations

import functools

import numpy as np

from baselines import DistributedWrenchController, IntegralWrenchController
from cotransport_env.config import Config
from cotransport_env.control.observation import OBS_DIM
from cotransport_env.package_data import MODEL_DIR
from cotransport_env.sim.simulator import TransportSim

MODEL = MODEL_DIR / "residual_hard.npz"
MIX_MODEL = MODEL_DIR / "residual.npz"
MAPPO_MODEL = MODEL_DIR / "marl" / "mappo_thrust.pt"
NAMES = ("distributed", "integral", "observer", "residual", "residual_mix", "mappo")
"""``mappo``: thrust from scratch (``train/mappo.py``); the IPPO row is not here, as it does not
fly paper_robust to the time limit (``cotransport_env/data/models/marl/README.md``)."""


@functools.cache
def residual_actor() -> object:
    """The deterministic actor of ``cotransport_env/data/models/residual_hard.npz`` (NumPy only)."""
    from baselines.residual import load_actor

    return load_actor(MODEL)


@functools.cache
def mix_actor_and_options() -> tuple[object, dict]:
    """The actor of ``cotransport_env/data/models/residual.npz`` and the ``ResidualPolicy`` options
    it records (its base's integral gains, feature kind, team scaling)."""
    from baselines.residual import load_actor_and_options

    return load_actor_and_options(MIX_MODEL)


def make_policy(name: str, cfg: Config) -> object:
    """A fresh instance of the shipped policy ``name`` (one of :data:`NAMES`) for ``cfg``."""
    if name == "distributed":
        return DistributedWrenchController.from_config(cfg)
    if name == "integral":
        return IntegralWrenchController.from_config(cfg)
    if name == "observer":
        from baselines.observer import ObserverWrenchController

        return ObserverWrenchController.from_config(cfg)
    if name == "residual":
        from baselines.residual import ResidualPolicy

        return ResidualPolicy(residual_actor(), cfg)
    if name == "residual_mix":
        from baselines.residual import ResidualPolicy

        actor, options = mix_actor_and_options()
        return ResidualPolicy(actor, cfg, **options)
    if name == "mappo":
        from train.marl.policy import MarlPolicy

        return MarlPolicy.load(MAPPO_MODEL, cfg)
    raise ValueError(f"unknown policy {name!r}; shipped are {NAMES}")


def controller_stream(cfg: Config, steps: int = 4, copies: int = 1, seed: int = 0) -> list:
    """Observations (copies N, OBS_DIM) of ``steps`` steps of ``copies`` copies of ``cfg``
    (seeded ``seed + k``) under the distributed controller."""
    sim = TransportSim(cfg, copies)
    rngs = [np.random.default_rng(seed + k) for k in range(copies)]
    sim.reset(rngs)
    ctrl = DistributedWrenchController.from_config(cfg)
    obs = []
    for _ in range(steps):
        o = sim.observe(rngs)
        obs.append(o.reshape(-1, OBS_DIM))
        sim.step(ctrl.thrusts(o), rngs)
    return obs


def peer_scrambled(stream: list, seed: int = 0) -> list:
    """``(obs, scrambled)`` per step of a stream of (n, OBS_DIM) observations: ``scrambled``
    keeps row 0 and adds noise of 0.05 to every entry of the other rows at every step (their
    attachments by one offset per row held over the stream, so their layout stays one layout):
    what a peer-independence test feeds a twin policy."""
    from cotransport_env.control.observation import OBS_SLICES

    rng = np.random.default_rng(seed)
    att = OBS_SLICES["attachment"]
    other = rng.normal(scale=0.05, size=(len(stream[0]) - 1, 3))
    out = []
    for obs in stream:
        scrambled = obs + np.r_[np.zeros((1, OBS_DIM)),
                                rng.normal(scale=0.05, size=(len(obs) - 1, OBS_DIM))]
        scrambled[1:, att] = obs[1:, att] + other
        out.append((obs, scrambled))
    return out


def random_actor(inputs: int, seed: int = 0, hidden: int = 16) -> object:
    """A bias-free tanh actor ``inputs -> hidden -> 4`` (``NumpyActor``) with random weights."""
    from baselines.model_file import NumpyActor

    rng = np.random.default_rng(seed)
    w0 = rng.normal(0, 1 / np.sqrt(inputs), (hidden, inputs)).astype(np.float32)
    w1 = rng.normal(0, 1.0, (4, hidden)).astype(np.float32)
    return NumpyActor((w0, w1), (np.zeros(hidden, np.float32), np.zeros(4, np.float32)), "tanh")


def tiny_ppo(tmp_path, *argv: str) -> tuple:
    """A PPO residual of ``train/ppo_residual.py``'s machinery on one copy, its options the
    tiny ones below plus ``argv``, learned for 64 robot-steps and saved: ``(args, cfg, model,
    zip_path, npz_path)`` (the ``.npz`` exported from the zip)."""
    from baselines.zip_actor import export_npz
    from train.ppo import model as ppo_model
    from train.ppo import options as ppo_options
    from train.ppo import run as ppo_run

    args = ppo_options.parse_args(["--mixture", "none", "--num-envs", "1", "--n-steps", "16",
                                   "--batch-size", "64", "--n-epochs", "1", "--critic-warmup",
                                   "0", "--learning-rate", "0.01", *argv])
    ppo_options.check_args(args)
    cfg = ppo_run.resolve_config(args)
    base = ppo_run.base_gains(args.base)
    env = ppo_model.run_env(args, cfg, 0, base, None)
    model = ppo_model.build_model(args, env, tmp_path, base, cfg.env.residual_scale)
    model.learn(64)
    zip_path, npz_path = tmp_path / "m.zip", tmp_path / "m.npz"
    model.save(zip_path)
    export_npz(zip_path, npz_path)
    return args, cfg, model, zip_path, npz_path
