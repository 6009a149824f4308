"""Checks of what users pass to the environments, shared by the PettingZoo, Gymnasium and
SB3 views: configs and overrides, seeds, reset options, actions.  Each returns the value in
the form the task uses or raises a ValueError naming the argument and what is accepted.
"""

from __future__ import annotations

import functools
import reprlib
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from cotransport_env.config import Config, load_config
from cotransport_env.physics.geometry import centro_symmetry
from cotransport_env.sim.broadcast import Trajectory
from cotransport_env.sim.episodes import check_states
from cotransport_env.sim.layouts import draw_attachments, drawn_layout, nominal_attachments
from cotransport_env.trajectory.feasibility import Robot, hover_imbalance

RESET_OPTIONS = ("state",)


def build_config(config: str | Path | Config | None = "paper_8quad",
                 **overrides: Any) -> tuple[Config, Trajectory | None]:
    """The validated config and the optional trajectory object of ``reference=``;
    ``max_cycles`` (PettingZoo's name) is accepted as an alias of ``max_steps``."""
    if config is not None and not isinstance(config, str | Path | Config):
        raise ValueError(f"config = {config!r} ({type(config).__name__}); allowed: a scenario "
                         "name in cotransport_env/data/configs/ (such as 'paper_8quad'), a YAML "
                         "path, a Config or None (keyword overrides go by name: "
                         "parallel_env(num_quadrotors=5))")
    if "max_cycles" in overrides:
        cycles = overrides.pop("max_cycles")
        for key in ("max_steps", "sim.max_steps"):
            if key in overrides and overrides[key] != cycles:
                raise ValueError(f"max_cycles = {cycles!r} and {key} = {overrides[key]!r} "
                                 "disagree; give one of them (max_cycles is an alias of "
                                 "sim.max_steps)")
        overrides["max_steps"] = cycles
    trajectory = None
    ref = overrides.get("reference")
    if ref is not None and hasattr(ref, "derivatives"):
        trajectory = overrides.pop("reference")
    return load_config(config, **overrides), trajectory


def check_seed(seed: object, name: str = "seed") -> int | None:
    """``seed`` as a Python int (or None), or a ValueError: None or an integer >= 0."""
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"{name} = {seed!r} ({type(seed).__name__}); allowed: None or an "
                         "integer >= 0")
    return int(seed)


def check_reset_options(options: object, count: int = 1, name: str = "options",
                        stacklevel: int = 3, warned: set[str] | None = None) -> np.ndarray | None:
    """The (count, 18) start states of reset ``options`` (None if not given), or a ValueError
    naming the option.  Unknown keys are ignored with a warning (``RESET_OPTIONS``): once per
    key for a caller that passes its ``warned`` set (the keys it was warned about, updated
    here; an env warns once, not at every reset), else at every call."""
    if options is None:
        return None
    if not isinstance(options, Mapping):
        raise ValueError(f"{name} = {options!r} ({type(options).__name__}); allowed: None or a "
                         f"dict with the keys {list(RESET_OPTIONS)}, such as {{'state': x}}")
    unknown = {str(k) for k in options} - set(RESET_OPTIONS) - (warned or set())
    if unknown:  # a warning, not an error: PettingZoo's parallel_api_test passes one
        again = "" if warned is None else " (said once per env)"
        warnings.warn(f"ignoring unknown reset option(s) {sorted(unknown)} in {name}; "
                      f"known: {list(RESET_OPTIONS)}{again}", UserWarning, stacklevel=stacklevel)
        if warned is not None:
            warned |= unknown
    state = options.get("state")
    if state is None:
        return None
    try:
        return check_states(state, count)
    except ValueError as err:
        raise ValueError(f"{name}['state']: {err}; expected the 18-vector of state() "
                         "[position m, velocity m/s, R row-major, omega rad/s]") from err


LAYOUT_DRAWS = 64
"""Layouts drawn (generator seed 0) to state the torque imbalance of a per-episode layout."""


class LayoutWarning(UserWarning):
    """:func:`check_layout`'s warning: the paper's controller cannot fly the layout as
    designed (its own category, so that a caller can name the scenario it is about)."""


def check_layout(cfg: Config) -> None:
    """Warn where the paper's controller cannot fly the layout as designed (Assumption 1: every
    robot has a centro-symmetric partner), naming the static torque imbalance that its
    allocation leaves at a level hover (``feasibility.hover_imbalance``, N m).

    - A fixed (nominal) layout that is not centro-symmetric: the unpaired robots and the
      imbalance.
    - A layout drawn per episode (``sim.layouts.drawn_layout``: ``layout: random``,
      ``radius_spread``, ``angle_jitter``): drawn layouts are in general not centro-symmetric;
      the median and largest imbalance over :data:`LAYOUT_DRAWS` draws.  One message per
      scenario, so Python's warning filter shows it once.
    ``perturbation_radius`` alone (the paper's own robustness study) does not warn."""
    if drawn_layout(cfg):
        tau = np.linalg.norm(_drawn_imbalance(cfg), axis=-1)
        a = cfg.attachments
        how = ", ".join(f"{k} = {v}" for k, v in (("layout", a.layout), ("radius_spread",
                        list(a.radius_spread)), ("angle_jitter", a.angle_jitter)) if v)
        warnings.warn(
            f"attachment layout drawn per episode ({how}): drawn layouts are in general not "
            "centro-symmetric, so Assumption 1 fails and the paper's controller loses "
            "Proposition 1's exactness; the static torque imbalance its allocation leaves at "
            f"hover, over {LAYOUT_DRAWS} draws: median {np.median(tau):.3f} N m, largest "
            f"{tau.max():.3f} N m", LayoutWarning, stacklevel=3)
        return
    d, alpha = nominal_attachments(cfg)
    sym = centro_symmetry(d, alpha, tol=1e-6)
    if not sym.symmetric:
        tau = hover_imbalance(cfg.payload.mass * cfg.payload.gravity, _fleet(cfg, d, alpha))
        warnings.warn(
            f"attachment layout is not centro-symmetric (robots {list(sym.unpaired)} have no "
            "opposite partner): Assumption 1 does not hold and the paper's controller loses "
            "Proposition 1's exactness; its allocation leaves a static torque imbalance of "
            f"{np.linalg.norm(tau):.3f} N m at hover (tau_x, tau_y = {tau[0]:.3f}, "
            f"{tau[1]:.3f} N m, body frame)", LayoutWarning, stacklevel=3)


def _fleet(cfg: Config, d: np.ndarray, alpha: np.ndarray) -> Robot:
    q = cfg.quadrotor
    return Robot(d, alpha, q.moment_arm, q.yaw_coefficient, q.f_max, q.rotor_layout)


@functools.lru_cache(maxsize=16)
def _drawn_imbalance(cfg: Config) -> np.ndarray:
    """(LAYOUT_DRAWS, 3) hover imbalance, N m, of layouts drawn from generator seed 0."""
    rng = np.random.default_rng(0)
    d, alpha = (np.stack(x) for x in zip(*(draw_attachments(cfg, rng)
                                            for _ in range(LAYOUT_DRAWS)), strict=True))
    return hover_imbalance(cfg.payload.mass * cfg.payload.gravity, _fleet(cfg, d, alpha))


ACTION_EXPECTED = "a real array of shape (4,) with entries in [-1, 1]"


def action_row(agent: str, action: Any) -> np.ndarray:
    """``agent``'s action as float64 (4,) (entries may be non-finite), or a ValueError naming
    the agent and what is accepted: any real array-like of shape (4,), NumPy or torch."""
    return real_array(f"action of {agent}", action, (4,))


def real_array(label: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a float64 array of ``shape`` (entries may be non-finite), or a ValueError
    that starts with ``label`` and says what is accepted: a real array-like, NumPy or torch
    (not a tensor that requires grad, not bfloat16), no Python int beyond float64."""
    expect = f"a real array of shape {shape} with entries in [-1, 1]"
    if hasattr(value, "detach") and getattr(value, "requires_grad", False):
        raise ValueError(f"{label} is a tensor that requires grad; expected {expect} (pass "
                         "tensor.detach())")
    try:
        a = np.asarray(value)
        if a.dtype == object:  # Python ints beyond float64 end up here
            a = np.asarray(value, dtype=float)
    except OverflowError as err:
        raise ValueError(f"{label} = {reprlib.repr(value)} has an entry beyond the float64 "
                         f"range (|x| < 1.8e308); expected {expect}") from err
    except (TypeError, ValueError, RuntimeError) as err:
        dtype = getattr(value, "dtype", type(value).__name__)
        raise ValueError(f"{label} ({type(value).__name__}, dtype {dtype}) cannot be read as a "
                         f"NumPy array ({err}); expected {expect} (a torch bfloat16 tensor: "
                         "pass tensor.float())") from err
    if a.dtype.kind not in "fiu" or a.shape != shape:
        raise ValueError(f"{label} has dtype {a.dtype} and shape {a.shape}; expected {expect}")
    return a.astype(float)


def nonfinite_message(agent: str, action: np.ndarray) -> str:
    """The error of a non-finite action in ``env.nonfinite_action = "raise"`` mode."""
    return (f"action of {agent} = {action.tolist()} is not finite; expected {ACTION_EXPECTED} "
            "(or set env.nonfinite_action='replace')")
