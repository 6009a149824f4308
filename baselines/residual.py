"""The learned residual on top of the distributed controller, behind the Policy protocol.

Each robot adds ``residual_scale * a`` (N per rotor, ``a`` in [-1, 1]^4) to the thrusts of
:class:`DistributedWrenchController`, with ``a`` the deterministic output of one PPO policy
shared by all robots (an SB3 zip) evaluated on that robot's features only.

## Features (per robot, from its own observation stream; :class:`OwnErrorFeatures`)
The memoryless observation shows only the current error, while the offsets to remove are
steady; so each robot integrates its own errors (no peer data), as an integral controller
would.  From the robot's observation and the controller's own SE(3) computation (eqs. 7-10):

| name | frame | scale (divided by) | meaning                                        |
|------|-------|--------------------|------------------------------------------------|
| e_p  | body  | 0.05 m             | ``R^T e_p``                                    |
| e_v  | body  | 0.1 m/s            | ``R^T e_v``                                    |
| I_p  | body  | 0.1 m s            | ``R^T int e_p dt`` (clamped to +-0.5 m s)      |
| e_R  | body  | 0.01               | eq. (9)                                        |
| e_w  | body  | 0.1 rad/s          | eq. (10)                                       |
| I_R  | body  | 0.02 s             | ``int e_R dt`` (clamped to +-0.2 s)            |

The 18 error features ``x`` are stacked with their products by the robot's own attachment
``(p_x, p_y) / 0.5 m`` (body frame, eq. 2): ``[x, x p_x, x p_y]``, 54 entries.  Every entry
vanishes with the errors; the actor (linear, or an MLP with tanh layers) has no biases, so the
residual is exactly zero when a robot's errors are (see ``train/ppo_residual.py``).

## Base controller
``base=None`` (the shipped ``models/residual_hard.zip``): the distributed controller of eqs.
(7)-(25).  ``base=IntegralGains(...)``: the integral controller of ``baselines.integral`` with
those gains, so that the residual starts from its steady state (about 3-4 mm on paper_robust)
and has only to learn what integral action misses (transients, gusts, band-edge torques).  A
model trained on a base records it in its zip (the model attribute ``residual_base``, see
:func:`base_record`), and :meth:`ResidualPolicy.load` rebuilds it; zips without it (trained
before) are on the plain controller.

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

Per-robot internal state (the integrators): ``act`` takes the dict ``{agent: obs}`` of all
agents (state per agent name) or observations (..., OBS_DIM) with one robot per row (state per
row: the same robots in the same order on every call of an episode); call
:meth:`ResidualPolicy.reset` at episode starts.  Calling it one robot at a time raises
``ValueError`` (``cotransport_env.control.policy.RobotRows``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from baselines.integral import (
    OPTIONAL_GAINS,
    SATURATION_ATTITUDE_GAIN,
    IntegralGains,
    IntegralWrenchController,
    saturation_gate,
)
from baselines.model_file import ModelBytes, ModelFileError, NumpyActor, read_actor_and_record
from cotransport_env.config import Config
from cotransport_env.control.actions import margin_clip
from cotransport_env.control.distributed import DistributedWrenchController
from cotransport_env.control.observation import OBS_SLICES, split_observation
from cotransport_env.control.policy import AgentObs, RobotRows, thrust_to_action
from cotransport_env.control.se3 import se3_wrench

SCALES = (0.05, 0.1, 0.1, 0.01, 0.1, 0.02)  # e_p, e_v, I_p, e_R, e_w, I_R (table above)
IP_LIMIT, IR_LIMIT = 0.5, 0.2  # m s, s: anti-windup clamps of the integrals
ARM_SCALE = 0.5  # m
FEATURE_DIM = 54
TEAM_SIZE_REFERENCE = 8  # robots: a team-scaled residual is as strong as trained at this N


@dataclass
class OwnErrorFeatures:
    """Per-row error features with integrators (see the module table).

    Attributes:
        controller: supplies gains and gravity for e_R, e_w of eqs. (9)-(10).
        dt: s, control period (time between calls).
    """

    controller: DistributedWrenchController
    dt: float
    _ip: np.ndarray | None = field(default=None, repr=False)  # (..., 3) m s, inertial
    _iR: np.ndarray | None = field(default=None, repr=False)  # (..., 3) s, body
    rows: RobotRows = field(default_factory=RobotRows, init=False, repr=False)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Zero all integrators (``mask`` None, forgets the batch shape) or the masked rows."""
        self.rows.reset(mask)
        if mask is None or self._ip is None:
            self._ip = self._iR = None
            return
        self._ip[mask] = 0.0
        self._iR[mask] = 0.0

    @property
    def state(self) -> tuple:
        """Copies of the per-row state (to peek at features without advancing them)."""
        return tuple(None if a is None else a.copy() for a in (self._ip, self._iR))

    @state.setter
    def state(self, value: tuple) -> None:
        self._ip, self._iR = value

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Features (..., FEATURE_DIM) float32 of observations (..., OBS_DIM); advances the
        integrators by one control period."""
        o = split_observation(np.asarray(obs, float))
        self.rows.check(np.asarray(obs))
        shape = o["mass"].shape
        if self._ip is None:
            self._ip, self._iR = np.zeros(shape + (3,)), np.zeros(shape + (3,))
        c = self.controller
        cmd = se3_wrench(o["pos_error"], o["vel_error"], o["rotation"], o["omega"], o["ref_acc"],
                         o["ref_jerk"], o["ref_snap"], o["heading"], o["mass"], o["inertia"],
                         c.gains, c.gravity)
        e_R, e_w = np.nan_to_num(cmd.e_R), np.nan_to_num(cmd.e_w)
        self._ip = np.clip(self._ip + o["pos_error"] * self.dt, -IP_LIMIT, IP_LIMIT)
        self._iR = np.clip(self._iR + e_R * self.dt, -IR_LIMIT, IR_LIMIT)
        Rt = np.swapaxes(o["rotation"], -1, -2)
        body = lambda v: np.einsum("...ij,...j->...i", Rt, v)  # noqa: E731
        parts = (body(o["pos_error"]), body(o["vel_error"]), body(self._ip), e_R, e_w, self._iR)
        x = np.concatenate([p / s for p, s in zip(parts, SCALES, strict=True)], -1)
        d, cos_a, sin_a = np.moveaxis(o["attachment"], -1, 0)
        px, py = (d * cos_a / ARM_SCALE)[..., None], (d * sin_a / ARM_SCALE)[..., None]
        return np.nan_to_num(np.concatenate([x, x * px, x * py], -1)).astype(np.float32)


GATE_TIME, GATE_SCALE = 0.5, 0.02  # s, m: the gate's low-pass time constant and scale


@dataclass
class GatedErrorFeatures(OwnErrorFeatures):
    """:class:`OwnErrorFeatures` times a gate ``g = r^2 / (1 + r^2)``, ``r = |p| / GATE_SCALE``,
    with ``p`` the robot's own position error low-passed over ``GATE_TIME`` (first order,
    inertial frame, reset with the integrators).

    The gate keeps a linear residual from amplifying sensor noise where the base already holds
    the payload: at the integral controller's steady state (|e_p| a few mm, 2 cm position noise
    per robot of which about a tenth passes the filter) ``g`` is about 0.05, at the 0.1 m
    initial error or in strong wind it is above 0.9.  Still the robot's own stream only.
    """

    _pf: np.ndarray | None = field(default=None, repr=False)  # (..., 3) m, filtered e_p

    def reset(self, mask: np.ndarray | None = None) -> None:
        """As :meth:`OwnErrorFeatures.reset`, also for the filtered error."""
        if mask is None or self._pf is None:
            self._pf = None
        else:
            self._pf[mask] = 0.0
        super().reset(mask)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Gated features (..., FEATURE_DIM) float32; advances integrators and filter."""
        x = super().__call__(obs)
        e_p = np.asarray(obs, float)[..., OBS_SLICES["pos_error"]]
        if self._pf is None:
            self._pf = np.zeros(e_p.shape)
        self._pf = self._pf + (self.dt / GATE_TIME) * (np.nan_to_num(e_p) - self._pf)
        r2 = np.sum(self._pf ** 2, -1, keepdims=True) / GATE_SCALE ** 2
        return (x * (r2 / (1.0 + r2))).astype(np.float32)

    @property
    def state(self) -> tuple:
        """Copies of the per-row state (to peek at features without advancing them)."""
        return super().state + (None if self._pf is None else self._pf.copy(),)

    @state.setter
    def state(self, value: tuple) -> None:
        OwnErrorFeatures.state.fset(self, value[:2])
        self._pf = value[2]


LEAK_TIME = 2.0  # s: time constant of the leaky integrals of EquilibriumFeatures


@dataclass
class EquilibriumFeatures(OwnErrorFeatures):
    """Error features that vanish at the equilibrium the base's integral action reaches.

    Under a constant disturbance (wind, an unknown centre of mass) the integral base settles
    where its own errors are zero, with nonzero integrators and an attitude tilted by its
    integral force.  :class:`OwnErrorFeatures` do not vanish there: their ``I_p`` and ``I_R``
    hold the integrators' settled values and their ``e_R`` is measured against the plain
    controller's attitude, so a linear residual adds a constant that the base must fight.
    Here, in the slots of the module table:

    | slot | feature                                                                  |
    |------|--------------------------------------------------------------------------|
    | e_p, e_v | as :class:`OwnErrorFeatures` (zero at the equilibrium)               |
    | I_p  | leaky integral ``L' = e_p - L / LEAK_TIME`` of ``R^T``-rotated e_p (its  |
    |      | rate is the error, so it decays to zero wherever e_p does)               |
    | e_R, e_w | eqs. (9)-(10) against the base's own desired attitude (the integral  |
    |      | controller's ``attitude_errors``, tilted by its integral force)          |
    | I_R  | leaky integral of that e_R                                               |

    Same scales, same products by the attachment: FEATURE_DIM entries, each zero where the
    base's errors are.  ``base``: the controller whose errors are used; it must have been
    stepped on the same observations first (``ResidualPolicy`` does so).  Without an
    integral base (the plain controller) e_R and e_w are those of eqs. (9)-(10).
    """

    base: object | None = None

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Features (..., FEATURE_DIM) float32; advances the leaky integrals."""
        errors = getattr(self.base, "attitude_errors", None)
        o = split_observation(np.asarray(obs, float))
        self.rows.check(np.asarray(obs))
        shape = o["mass"].shape
        if self._ip is None:
            self._ip, self._iR = np.zeros(shape + (3,)), np.zeros(shape + (3,))
        if errors is None:
            c = self.controller
            cmd = se3_wrench(o["pos_error"], o["vel_error"], o["rotation"], o["omega"],
                             o["ref_acc"], o["ref_jerk"], o["ref_snap"], o["heading"],
                             o["mass"], o["inertia"], c.gains, c.gravity)
            errors = (cmd.e_R, cmd.e_w)
        e_R, e_w = (np.nan_to_num(np.broadcast_to(e, shape + (3,))) for e in errors)
        Rt = np.swapaxes(o["rotation"], -1, -2)
        body = lambda v: np.einsum("...ij,...j->...i", Rt, v)  # noqa: E731
        e_p = body(o["pos_error"])
        leak = self.dt / LEAK_TIME
        self._ip = self._ip * (1.0 - leak) + e_p * self.dt
        self._iR = self._iR * (1.0 - leak) + e_R * self.dt
        parts = (e_p, body(o["vel_error"]), self._ip, e_R, e_w, self._iR)
        x = np.concatenate([p / s for p, s in zip(parts, SCALES, strict=True)], -1)
        d, cos_a, sin_a = np.moveaxis(o["attachment"], -1, 0)
        px, py = (d * cos_a / ARM_SCALE)[..., None], (d * sin_a / ARM_SCALE)[..., None]
        return np.nan_to_num(np.concatenate([x, x * px, x * py], -1)).astype(np.float32)


FEATURE_KINDS = ("own", "gated", "equilibrium")



def make_features(kind: str, controller: DistributedWrenchController, dt: float,
                  base: object | None = None) -> OwnErrorFeatures:
    """The feature map ``kind`` (one of :data:`FEATURE_KINDS`); ``base``: the controller the
    residual is added to (used by ``"equilibrium"``)."""
    if kind not in FEATURE_KINDS:
        raise ValueError(f"features {kind!r}; allowed: {FEATURE_KINDS}")
    if kind == "equilibrium":
        return EquilibriumFeatures(controller, dt, base=base)
    return (OwnErrorFeatures if kind == "own" else GatedErrorFeatures)(controller, dt)


class ResidualPolicy:
    """Controller plus a learned residual, one robot per observation row (Policy protocol).

    Args:
        actor: maps features (n, FEATURE_DIM) float32 to actions (n, 4) (the deterministic
            PPO output, clipped here to [-1, 1]).
        cfg: the scenario (controller, ``env.residual_scale``, ``sim.control_dt``).
        residual_scale: N per rotor at |a| = 1 (default ``cfg.env.residual_scale``).
        features: ``"own"`` (:class:`OwnErrorFeatures`), ``"gated"``
            (:class:`GatedErrorFeatures`) or ``"equilibrium"`` (:class:`EquilibriumFeatures`).
        base: None (the distributed controller) or the gains of the integral controller the
            residual is added to (see the module docstring).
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
    """

    def __init__(self, actor: object, cfg: Config, residual_scale: float | None = None,
                 base: IntegralGains | None = None, features: str = "own",
                 team_scaled: bool = False, margin_clipped: bool = False,
                 saturation_gated: bool = False, saturation_scheduled: bool = False):
        if saturation_scheduled and base is None:
            raise ValueError("saturation_scheduled True needs an integral base; allowed: "
                             "base=IntegralGains(...) or saturation_scheduled False")
        self.actor = actor
        self.controller = DistributedWrenchController.from_config(cfg)
        self.base = self.controller if base is None else IntegralWrenchController.from_config(
            cfg, base, SATURATION_ATTITUDE_GAIN if saturation_scheduled else 1.0)
        self.features = make_features(features, self.controller, cfg.sim.control_dt, self.base)
        self.scale = cfg.env.residual_scale if residual_scale is None else residual_scale
        self.team_scaled = bool(team_scaled)
        self.margin_clipped = bool(margin_clipped)
        self.saturation_gated = bool(saturation_gated)

    @classmethod
    def load(cls, path: str | Path, cfg: Config, residual_scale: float | None = None,
             ) -> ResidualPolicy:
        """The policy of a policy file with the options it records: an ``.npz`` (NumPy only),
        or an SB3 PPO ``.zip`` (imports torch; nothing in it is unpickled)."""
        actor, options = load_actor_and_options(path)
        return cls(actor, cfg, residual_scale, **options)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Zero the integrators of all rows or of the rows of ``mask`` (episode starts)."""
        self.features.reset(mask)
        if self.base is not self.controller:
            self.base.reset(mask)

    def base_and_features(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One step of the base and then of the features (in that order: the equilibrium
        features read the errors the base computed on this step): the base's thrusts
        (..., 4) N, its fallback flags (...) and the features (..., FEATURE_DIM)."""
        f_base, fallback = self.base.thrusts_and_fallback(obs)
        return f_base, fallback, self.features(obs)

    def actions(self, x: np.ndarray) -> np.ndarray:
        """The actor's raw actions (..., 4) on features ``x`` (..., FEATURE_DIM)."""
        a = np.asarray(self.actor(np.reshape(x, (-1, FEATURE_DIM))), float)
        return a.reshape(np.shape(x)[:-1] + (4,))

    def residual(self, obs: np.ndarray, actions: np.ndarray | None = None) -> np.ndarray:
        """Residual thrusts (..., 4) in N: ``residual_scale`` (times 8 / N with
        ``team_scaled``) times the clipped ``actions`` (default: the actor's on the features
        of ``obs``, which advances the integrators)."""
        a = self.actions(self.features(obs)) if actions is None else np.asarray(actions, float)
        scale = self.scale
        if self.team_scaled:
            n = np.asarray(obs, float)[..., OBS_SLICES["num_quadrotors"]]
            scale = self.scale * TEAM_SIZE_REFERENCE / np.maximum(n, 1.0)
        return scale * np.clip(a, -1.0, 1.0)

    def combine(self, obs: np.ndarray, f_base: np.ndarray, fallback: np.ndarray,
                actions: np.ndarray) -> np.ndarray:
        """Rotor thrusts (..., 4) in N: the base's ``f_base`` (..., 4) N plus the residual
        of ``actions`` (..., 4) under the switches (``fallback`` (...): the base's
        allocation-fallback flags, read by ``saturation_gated``), clipped to [0, f_max].
        The one place the switches act: evaluation (:meth:`thrusts_and_fallback`) and the
        PPO training env (``train.scenario_mix.base_residual_vec_env``) both call it."""
        r, f_max = self.residual(obs, actions), self.controller.f_max
        if self.saturation_gated:
            gate = saturation_gate(obs, f_max, self.controller.gravity)
            r = r * (1.0 - gate * np.asarray(fallback, float))[..., None]
        if self.margin_clipped:
            r = margin_clip(r, f_base, f_max)
        return np.clip(f_base + r, 0.0, f_max)

    def thrusts_and_fallback(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotor thrusts (..., 4) in N and the controller's allocation-fallback flags (...)."""
        f_base, fallback, x = self.base_and_features(obs)
        return self.combine(obs, f_base, fallback, self.actions(x)), fallback

    def act(self, obs: np.ndarray | AgentObs) -> np.ndarray | dict[str, np.ndarray]:
        """Thrust-mode actions (..., 4) in [-1, 1] for observations (..., OBS_DIM), or
        ``{agent: action}`` for the dict of all agents (advances the integrators)."""
        return self.features.rows.act_per_agent(
            lambda rows: thrust_to_action(self.thrusts_and_fallback(rows)[0],
                                          self.controller.f_max), obs)


def load_actor(path: str | Path) -> NumpyActor:
    """The deterministic actor ``features (n, 54) -> actions (n, 4)`` of a policy file."""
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


def base_record(base: IntegralGains | None, features: str = "own", team_scaled: bool = False,
                margin_clipped: bool = False, saturation_gated: bool = False,
                saturation_scheduled: bool = False) -> dict:
    """What a model stores as ``residual_base`` (JSON): the base controller's name and gains,
    the feature kind and the :data:`SWITCHES` (each left out at its default, as in zips from
    before it existed)."""
    out = {"name": "controller"} if base is None else \
        {"name": "integral", "gains": {k: float(v) for k, v in vars(base).items()
                                       if v is not None}}
    out = out if features == "own" else out | {"features": features}
    on = {"team_scaled": team_scaled, "margin_clipped": margin_clipped,
          "saturation_gated": saturation_gated, "saturation_scheduled": saturation_scheduled}
    return out | {k: True for k, v in on.items() if v}


def policy_options(record: dict | None) -> dict:
    """The :class:`ResidualPolicy` keyword options (``base``, ``features`` and the
    :data:`SWITCHES`) of a ``residual_base`` record (None: a zip from before the record, on
    the controller)."""
    out = {"base": base_from_record(record), "features": features_from_record(record)}
    for name in SWITCHES:
        value = record.get(name, False) if isinstance(record, dict) else False
        if not isinstance(value, bool):
            raise ValueError(f"residual_base {name} {value!r}; allowed: true or false")
        out[name] = value
    return out


def features_from_record(record: dict | None) -> str:
    """The feature kind of a ``residual_base`` record (``"own"`` when absent)."""
    kind = (record or {}).get("features", "own") if isinstance(record, dict) else "own"
    if kind not in FEATURE_KINDS:
        raise ValueError(f"residual_base features {kind!r}; allowed: {FEATURE_KINDS}")
    return kind


def base_from_record(record: dict | None) -> IntegralGains | None:
    """Inverse of :func:`base_record` for the base; ``None`` (no record) is the controller."""
    if isinstance(record, dict):
        record = {k: v for k, v in record.items() if k not in ("features",) + SWITCHES}
    if record is None or record == {"name": "controller"}:
        return None
    names, optional = set(vars(IntegralGains())), OPTIONAL_GAINS
    if (not isinstance(record, dict) or record.get("name") != "integral"
            or not isinstance(record.get("gains"), dict)
            or not names - optional <= set(record["gains"]) <= names):
        raise ValueError(f"residual_base {record!r}; allowed: {{'name': 'controller'}} or "
                         f"{{'name': 'integral', 'gains': {{{', '.join(sorted(names))}}}}} "
                         f"({', '.join(sorted(optional))} optional)")
    return IntegralGains(**{k: float(v) for k, v in record["gains"].items()})


def policy_actor(policy: object) -> object:
    """The deterministic actor (mean action, before clipping) of an SB3 ``ActorCriticPolicy``."""
    import torch

    def actor(x: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            t = torch.as_tensor(x, dtype=torch.float32, device=policy.device)
            latent = policy.mlp_extractor.forward_actor(policy.extract_features(t))
            return policy.action_net(latent).cpu().numpy()

    return actor
