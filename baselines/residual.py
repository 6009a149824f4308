"""The learned residual on top of the distributed controller, behind the Policy protocol.

Each robot adds ``residual_scale * a`` (N per rotor, ``a`` in [-1, 1]^4) to the thrusts of
:class:`DistributedWrenchController`, with ``a`` the deterministic output of one PPO policy
shared by all robots (an SB3 zip) evaluated on that robot's features only.

## Features
Each robot's features come from its own observation stream only (``baselines.features``: the
own errors and their integrals, 54 entries, and the gated and equilibrium variants; or the
``"wrench"`` map, 114 entries: the equilibrium features and its base's own command, estimate,
integral terms and thrusts).

## Base controller
``base=None`` (the shipped ``cotransport_env/data/models/residual_hard.zip``): the distributed
controller of eqs. (7)-(25).  ``base=IntegralGains(...)``: the integral controller of
``baselines.integral`` with those gains, so that the residual starts from its steady state (about
3-4 mm on paper_robust) and has only to learn what integral action misses (transients, gusts,
band-edge torques).  ``base=ObserverBase(...)``: the wrench observer of ``baselines.observer``
on that integral controller (the ``observer`` row; a zero residual flies it exactly).  A model
trained on a base records it in its zip (the model attribute
``residual_base``, see :func:`base_record`), and :meth:`ResidualPolicy.load` rebuilds it; zips
without it (trained before) are on the plain controller.

Switches recorded in the zip (``SWITCHES``): ``team_scaled`` multiplies each robot's residual
by 8/N (N from its own observation); ``margin_clipped`` cuts each rotor's residual to the margin
its base thrust leaves both ways, ``+-min(f_base, f_max - f_base)``
(``cotransport_env.control.actions.margin_clip``).  Without it, a rotor near f_max (6 robots
hover at 91 % of it) passes the negative half of a zero-mean residual and clips the positive
half, a bias that the base's integrators then have to fight.  ``saturation_gated`` zeroes a
robot's residual on the steps where its own allocation falls back (problem (14) infeasible),
in a team whose nominal hover needs more than ``SATURATION_GATE[0]`` of f_max (full at
``SATURATION_GATE[1]``; :func:`saturation_gate`): there a linear residual trained on teams with
more margin fed the slow limit cycle of an almost saturated team, and the base alone did better.
``saturation_scheduled`` builds the integral base with its attitude gains scheduled on the same
gate (``SATURATION_ATTITUDE_GAIN`` times at full gate; ``baselines.integral``).

``history`` (``history_stride``): the actor reads the last ``history`` feature vectors of the
robot, ``history_stride`` steps apart, newest first (``baselines.history``; recorded in the
model, 1 without one).

``residual_scale``: N per rotor at |a| = 1.  A model trained at another scale than the default
``DEFAULT_RESIDUAL_SCALE`` (``train/ppo_residual.py --residual-scale``, or ``--override
env.residual_scale=X``) records it (:func:`scale_from_record`), and :meth:`ResidualPolicy.load`
and every loader of :func:`load_actor_and_options` fly it whatever the scenario's
``env.residual_scale``; a file without it (every file trained at the default, and all from
before) flies the scenario's, as before.

Per-robot internal state (the integrators and the history): ``act`` takes the dict ``{agent:
obs}`` of all agents (state per agent name) or observations (..., OBS_DIM) with one robot per
row (state per row: the same robots in the same order on every call of an episode); call
:meth:`ResidualPolicy.reset` at episode starts.  Calling it one robot at a time raises
``ValueError`` (``cotransport_env.control.policy.RobotRows``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from baselines.features import (
    FEATURE_DIM,  # noqa: F401  (imported from here by the tests)
    FEATURE_KINDS,
    make_features,
)
from baselines.history import FeatureHistory, history_from_record, history_record
from baselines.integral import (
    OPTIONAL_GAINS,
    SATURATION_ATTITUDE_GAIN,
    IntegralGains,
    IntegralWrenchController,
    saturation_gate,
)
from baselines.model_file import (
    ModelBytes,
    ModelFileError,
    NumpyActor,
)
from baselines.observer import ObserverBase
from baselines.zip_actor import read_actor_and_record
from cotransport_env.config import Config
from cotransport_env.config.schema import EnvConfig
from cotransport_env.control.actions import margin_clip
from cotransport_env.control.distributed import DistributedWrenchController
from cotransport_env.control.observation import OBS_SLICES
from cotransport_env.control.policy import AgentObs, thrust_to_action

TEAM_SIZE_REFERENCE = 8  # robots: a team-scaled residual is as strong as trained at this N
DEFAULT_RESIDUAL_SCALE = EnvConfig.residual_scale
"""N per rotor: the scale a model flies without a recorded one (the scenarios' default)."""


class ResidualPolicy:
    """Controller plus a learned residual, one robot per observation row (Policy protocol).

    Args:
        actor: maps features (n, D) float32 to actions (n, 4) (the deterministic PPO output,
            clipped here to [-1, 1]); ``D = self.features.dim`` (FEATURE_DIM, 54, except for
            ``"wrench"``).
        cfg: the scenario (controller, ``env.residual_scale``, ``sim.control_dt``).
        residual_scale: N per rotor at |a| = 1 (default ``cfg.env.residual_scale``).
        features: ``"own"`` (:class:`OwnErrorFeatures`), ``"gated"``
            (:class:`GatedErrorFeatures`), ``"equilibrium"`` (:class:`EquilibriumFeatures`)
            or ``"wrench"`` (:class:`WrenchFeatures`, with an integral or observer base).
        base: None (the distributed controller), the gains of the integral controller the
            residual is added to, or an ``ObserverBase`` (the wrench observer on the integral
            controller, ``baselines.observer``; see the module docstring).
        team_scaled: multiply each robot's residual by ``TEAM_SIZE_REFERENCE / N`` (N from
            the robot's own observation), so that the team's summed residual wrench does not
            grow with the team size.
        margin_clipped: clip each rotor's residual to the margin its base thrust leaves both
            ways (``cotransport_env.control.actions.margin_clip``), so that near a thrust
            limit the residual is cut symmetrically rather than on one side only.
        saturation_gated: scale each robot's residual by ``1 - g`` on the steps where its own
            allocation falls back, ``g`` the :func:`saturation_gate` of its observation
            (1 in a team near saturation, 0 with a margin); elsewhere unchanged.
        saturation_scheduled: the integral base's attitude gains scheduled on that gate
            (``IntegralWrenchController.saturation_gain`` = ``SATURATION_ATTITUDE_GAIN``);
            needs an integral ``base``.
        history: the actor reads this many feature vectors of the robot's own
            (``baselines.history.FeatureHistory``, newest first): ``actor`` maps
            (n, history * D) to (n, 4); 1, the features alone.
        history_stride: control steps between them.
    """

    def __init__(self, actor: object, cfg: Config, residual_scale: float | None = None,
                 base: IntegralGains | ObserverBase | None = None, features: str = "own",
                 team_scaled: bool = False, margin_clipped: bool = False,
                 saturation_gated: bool = False, saturation_scheduled: bool = False,
                 history: int = 1, history_stride: int = 1):
        if saturation_scheduled and base is None:
            raise ValueError("saturation_scheduled True needs an integral base; allowed: "
                             "base=IntegralGains(...) or ObserverBase(...), or "
                             "saturation_scheduled False")
        self.actor = actor
        self.controller = DistributedWrenchController.from_config(cfg)
        gain = SATURATION_ATTITUDE_GAIN if saturation_scheduled else 1.0
        self.base = self.controller if base is None else base.controller(cfg, gain) \
            if isinstance(base, ObserverBase) else \
            IntegralWrenchController.from_config(cfg, base, gain)
        self.features = make_features(features, self.controller, cfg.sim.control_dt, self.base)
        self.scale = cfg.env.residual_scale if residual_scale is None else residual_scale
        self.team_scaled = bool(team_scaled)
        self.margin_clipped = bool(margin_clipped)
        self.saturation_gated = bool(saturation_gated)
        self.history = FeatureHistory(history, history_stride)

    @classmethod
    def load(cls, path: str | Path, cfg: Config, residual_scale: float | None = None,
             ) -> ResidualPolicy:
        """The policy of a policy file with the options it records: an ``.npz`` (NumPy only),
        or an SB3 PPO ``.zip`` (read without torch; nothing in it is unpickled).

        The scale: the file's recorded one, else ``residual_scale``, else the scenario's.  A
        ``residual_scale`` that disagrees with the recorded one is refused (``ValueError``
        naming both): flying a model at another scale than it was trained at is a different
        policy; build it with ``ResidualPolicy(actor, cfg, s, **options)`` on purpose."""
        actor, options = load_actor_and_options(path)
        recorded = options.pop("residual_scale", None)
        if recorded is not None and residual_scale is not None and residual_scale != recorded:
            raise ValueError(f"residual_scale {residual_scale!r} disagrees with the "
                             f"residual_scale {recorded!r} that model {str(path)!r} records "
                             f"(the scale it was trained at); allowed: None or {recorded!r}")
        return cls(actor, cfg, recorded if recorded is not None else residual_scale, **options)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Zero the integrators (and the history) of all rows or of the rows of ``mask``
        (episode starts)."""
        self.features.reset(mask)
        self.history.reset(mask)
        if self.base is not self.controller:
            self.base.reset(mask)

    def base_and_features(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One step of the base and then of the features (in that order: the equilibrium
        features read the errors the base computed on this step): the base's thrusts
        (..., 4) N, its fallback flags (...) and the features (..., D)."""
        f_base, fallback = self.base.thrusts_and_fallback(obs)
        return f_base, fallback, self.features(obs)

    def actions(self, x: np.ndarray) -> np.ndarray:
        """The actor's raw actions (..., 4) on its inputs ``x`` (..., D), or
        (..., history * D) with a history."""
        a = np.asarray(self.actor(np.reshape(x, (-1, np.shape(x)[-1]))), float)
        return a.reshape(np.shape(x)[:-1] + (4,))

    def residual(self, obs: np.ndarray, actions: np.ndarray | None = None) -> np.ndarray:
        """Residual thrusts (..., 4) in N: ``residual_scale`` (times 8 / N with
        ``team_scaled``) times the clipped ``actions`` (default: the actor's on the features
        of ``obs``, which advances the integrators and the history)."""
        a = self.actions(self.history(self.features(obs))) if actions is None else \
            np.asarray(actions, float)
        scale = self.scale
        if self.team_scaled:
            n = np.asarray(obs, float)[..., OBS_SLICES["num_quadrotors"]]
            scale = self.scale * TEAM_SIZE_REFERENCE / np.maximum(n, 1.0)
        return scale * np.clip(a, -1.0, 1.0)

    def gate_factor(self, obs: np.ndarray, fallback: np.ndarray) -> np.ndarray:
        """The factor (...) on each robot's residual: ``1 - g * fallback`` under
        ``saturation_gated`` (``g`` the :func:`saturation_gate` of its observation, ``fallback``
        (...) the base's allocation-fallback flags), else 1."""
        if not self.saturation_gated:
            return np.ones(np.shape(fallback))
        gate = saturation_gate(obs, self.controller.f_max, self.controller.gravity)
        return 1.0 - gate * np.asarray(fallback, float)

    def combine(self, obs: np.ndarray, f_base: np.ndarray, fallback: np.ndarray,
                actions: np.ndarray) -> np.ndarray:
        """Rotor thrusts (..., 4) in N: the base's ``f_base`` (..., 4) N plus the residual
        of ``actions`` (..., 4) under the switches (``fallback`` (...): the base's
        allocation-fallback flags, read by ``saturation_gated``), clipped to [0, f_max].
        The one place the switches act: evaluation (:meth:`thrusts_and_fallback`) and the
        PPO training env (``train.runs.scenario_mix.base_residual_vec_env``) both call it."""
        r, f_max = self.residual(obs, actions), self.controller.f_max
        if self.saturation_gated:
            r = r * self.gate_factor(obs, fallback)[..., None]
        if self.margin_clipped:
            r = margin_clip(r, f_base, f_max)
        return np.clip(f_base + r, 0.0, f_max)

    def thrusts_and_fallback(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotor thrusts (..., 4) in N and the controller's allocation-fallback flags (...)."""
        f_base, fallback, x = self.base_and_features(obs)
        return self.combine(obs, f_base, fallback, self.actions(self.history(x))), fallback

    def act(self, obs: np.ndarray | AgentObs) -> np.ndarray | dict[str, np.ndarray]:
        """Thrust-mode actions (..., 4) in [-1, 1] for observations (..., OBS_DIM), or
        ``{agent: action}`` for the dict of all agents (advances the integrators)."""
        return self.features.rows.act_per_agent(
            lambda rows: thrust_to_action(self.thrusts_and_fallback(rows)[0],
                                          self.controller.f_max), obs)


def load_actor(path: str | Path) -> NumpyActor:
    """The deterministic actor ``features (n, D) -> actions (n, 4)`` of a policy file."""
    return load_actor_and_options(path)[0]


def load_actor_and_options(path: str | Path | ModelBytes) -> tuple[NumpyActor, dict]:
    """The actor of a policy file (``.npz``, or an SB3 PPO ``.zip`` read without unpickling;
    ``baselines.model_file``) and the :class:`ResidualPolicy` options it was trained with
    (:func:`policy_options` of its ``residual_base`` record)."""
    model = path if isinstance(path, ModelBytes) else ModelBytes.read(path)
    actor, record = read_actor_and_record(model)
    try:
        options = policy_options(record)
    except ValueError as err:
        raise ModelFileError(f"model {str(model.path)!r}: {err}") from None
    return actor, options


SWITCHES = ("team_scaled", "margin_clipped", "saturation_gated", "saturation_scheduled")
"""The boolean options a record may hold."""


def base_record(base: IntegralGains | ObserverBase | None, features: str = "own",
                team_scaled: bool = False, margin_clipped: bool = False,
                saturation_gated: bool = False, saturation_scheduled: bool = False,
                history: int = 1, history_stride: int = 1,
                residual_scale: float | None = None) -> dict:
    """What a model stores as ``residual_base`` (JSON): the base controller's name and gains,
    the feature kind, the :data:`SWITCHES`, the history and the residual scale it was trained
    at (each left out at its default, as in zips from before it existed; None: the default
    scale)."""
    out = {"name": "controller"} if base is None else \
        {"name": "observer"} | base.record() if isinstance(base, ObserverBase) else \
        {"name": "integral", "gains": {k: float(v) for k, v in vars(base).items()
                                       if v is not None}}
    out = out if features == "own" else out | {"features": features}
    on = {"team_scaled": team_scaled, "margin_clipped": margin_clipped,
          "saturation_gated": saturation_gated, "saturation_scheduled": saturation_scheduled}
    scale = {} if residual_scale is None or residual_scale == DEFAULT_RESIDUAL_SCALE else \
        {"residual_scale": float(residual_scale)}
    return out | {k: True for k, v in on.items() if v} | history_record(history, history_stride) \
        | scale


def policy_options(record: dict | None) -> dict:
    """The :class:`ResidualPolicy` keyword options (``base``, ``features``, the
    :data:`SWITCHES` and, if it has them, the history and ``residual_scale``) of a
    ``residual_base`` record (None: a zip from before the record, on the controller)."""
    out = {"base": base_from_record(record), "features": features_from_record(record)}
    frames, stride = history_from_record(record)
    if frames > 1:
        out |= {"history": frames, "history_stride": stride}
    scale = scale_from_record(record)
    if scale is not None:
        out["residual_scale"] = scale
    for name in SWITCHES:
        value = record.get(name, False) if isinstance(record, dict) else False
        if not isinstance(value, bool):
            raise ValueError(f"residual_base {name} {value!r}; allowed: true or false")
        out[name] = value
    return out


def scale_from_record(record: dict | None) -> float | None:
    """The ``residual_scale`` (N per rotor) a ``residual_base`` record holds (None when absent:
    the model flies the scenario's); a ``ValueError`` naming it unless a finite number >= 0."""
    if not isinstance(record, dict) or "residual_scale" not in record:
        return None
    v = record["residual_scale"]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < np.inf:
        raise ValueError(f"residual_base residual_scale {v!r}; allowed: a finite number >= 0 "
                         f"(N per rotor at |a| = 1)")
    return float(v)


def features_from_record(record: dict | None) -> str:
    """The feature kind of a ``residual_base`` record (``"own"`` when absent)."""
    kind = (record or {}).get("features", "own") if isinstance(record, dict) else "own"
    if kind not in FEATURE_KINDS:
        raise ValueError(f"residual_base features {kind!r}; allowed: {FEATURE_KINDS}")
    return kind


def base_from_record(record: dict | None) -> IntegralGains | ObserverBase | None:
    """Inverse of :func:`base_record` for the base; ``None`` (no record) is the controller."""
    if isinstance(record, dict):
        record = {k: v for k, v in record.items()
                  if k not in ("features", "history", "residual_scale") + SWITCHES}
    if record is None or record == {"name": "controller"}:
        return None
    names, optional = set(vars(IntegralGains())), OPTIONAL_GAINS
    observed = isinstance(record, dict) and record.get("name") == "observer"
    if (not isinstance(record, dict) or record.get("name") not in ("integral", "observer")
            or set(record) != {"name", "gains"} | ({"observer"} if observed else set())
            or not isinstance(record.get("gains"), dict)
            or not names - optional <= set(record["gains"]) <= names):
        raise ValueError(f"residual_base {record!r}; allowed: {{'name': 'controller'}}, "
                         f"{{'name': 'integral', 'gains': {{{', '.join(sorted(names))}}}}} "
                         f"({', '.join(sorted(optional))} optional) or {{'name': 'observer', "
                         f"'gains': ..., 'observer': {{ObserverGains' fields}}}}")
    try:
        if observed:
            return ObserverBase.from_record(record["gains"], record["observer"])
        return IntegralGains(**record["gains"])
    except ValueError as err:
        raise ValueError(f"residual_base gains.{err}") from None


def policy_actor(policy: object) -> object:
    """The deterministic actor (mean action, before clipping) of an SB3 ``ActorCriticPolicy``."""
    import torch

    def actor(x: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            t = torch.as_tensor(x, dtype=torch.float32, device=policy.device)
            latent = policy.mlp_extractor.forward_actor(policy.extract_features(t))
            return policy.action_net(latent).cpu().numpy()

    return actor
