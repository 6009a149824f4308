"""The shipped policies, built fresh per call; the SB3 model is loaded once per test session."""

from __future__ import annotations

import functools
from pathlib import Path

from baselines import DistributedWrenchController, IntegralWrenchController
from cotransport_env.config import Config

MODEL = Path(__file__).resolve().parent.parent / "models" / "residual_hard.zip"
NAMES = ("distributed", "integral", "residual")


@functools.cache
def residual_actor() -> object:
    """The deterministic actor of ``models/residual_hard.zip`` (imports torch and SB3 once)."""
    from baselines.residual import load_actor

    return load_actor(MODEL)


def make_policy(name: str, cfg: Config) -> object:
    """A fresh instance of the shipped policy ``name`` (one of :data:`NAMES`) for ``cfg``."""
    if name == "distributed":
        return DistributedWrenchController.from_config(cfg)
    if name == "integral":
        return IntegralWrenchController.from_config(cfg)
    if name == "residual":
        from baselines.residual import ResidualPolicy

        return ResidualPolicy(residual_actor(), cfg)
    raise ValueError(f"unknown policy {name!r}; shipped are {NAMES}")
