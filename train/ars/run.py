"""The training run of ``train/ars_residual.py`` (the method, the run folder and the options
are described there).

Imported only after the options are parsed and checked, so that ``--help`` and bad options
answer without loading the numerical core.
"""


from __future__ import annotations

import csv
import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from baselines.features import FEATURE_DIM
from baselines.integral import IntegralGains
from baselines.model_file import ModelFileError, NumpyActor, policy_file_bytes
from baselines.residual import (
    SWITCHES,
    ResidualPolicy,
    base_record,
)
from cotransport_env.config import Config
from cotransport_env.files import atomic_write, save_figure
from cotransport_env.rollout import Episodes, run_episodes
from train.ars.options import Args, check_args
from train.common import (
    SEED_BLOCK,
    VALIDATION_SEED,
    UsageError,
    parse_overrides,
    train_seed,
)
from train.runs.folder import (
    clear_run_dir,
    lock_run_dir,
    read_run_file,
    releases_run_locks,
    remove_stale_temporaries,
    stop_on_signals,
)
from train.runs.scalars import ScalarLog, validation_scalars
from train.runs.scenario_mix import Mixture, load_mixture
from train.tune_integral import load_gains

TERMINATION_PENALTY = 2.0  # an episode that ends early scores at most -2 (e^2 = 7.4x worse)
CURVE_HEADER = "iteration,wall_s,train_score,validation_score"


def switches(args: Args) -> dict:
    """The ``ResidualPolicy`` options of a run: the switches (``baselines.residual.SWITCHES``)
    and the feature kind."""
    return {name: getattr(args, name) for name in SWITCHES} | {"features": args.features}


DEFAULT_SWITCHES = switches(Args())


def population_actor(weights: np.ndarray, robots: int | None = None) -> object:
    """The actor of P linear residuals flown side by side: ``weights`` (P, 4, F); features
    (P * E * N, F) in episode-major order, episodes grouped by member (member p flies episodes
    p E .. p E + E - 1) -> actions (P * E * N, 4)."""
    weights = np.asarray(weights, float)

    def actor(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, float).reshape(len(weights), -1, weights.shape[-1])
        return np.einsum("paf,pnf->pna", weights, x).reshape(-1, 4)

    return actor


def population_episodes(weights: np.ndarray, cfg: Config, base: IntegralGains,
                        seeds: list[int], steps: int | None = None,
                        options: dict | None = None) -> Episodes:
    """The P residuals ``weights`` (P, 4, F) on the episodes ``seeds`` (E), all in one
    batched task (episode ``p E + e``: member p, seed e), with the policy switches
    ``options`` (default :data:`DEFAULT_SWITCHES`)."""
    policy = ResidualPolicy(population_actor(weights), cfg, base=base,
                            **(DEFAULT_SWITCHES if options is None else options))
    return run_episodes(cfg, policy, [s for _ in range(len(weights)) for s in seeds], steps)


def member_scores(ep: Episodes, members: int) -> tuple[np.ndarray, np.ndarray]:
    """Whole-episode and last-half RMS position error (m), each (P, E), of the episodes of
    :func:`population_episodes` with P = ``members``; terminated episodes are NaN."""
    m = ep.metrics()
    bad = ep.terminated | ~np.isfinite(m["rms_pos"]) | ~np.isfinite(m["ss_rms_pos"])
    whole, ss = (np.where(bad, np.nan, m[k]).reshape(members, -1)
                 for k in ("rms_pos", "ss_rms_pos"))
    return whole, ss


def episode_scores(weights: np.ndarray, cfg: Config, base: IntegralGains, seeds: list[int],
                   steps: int | None = None, options: dict | None = None,
                   ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`member_scores` of :func:`population_episodes`: whole-episode and last-half RMS
    position error (m), each (P, E); terminated episodes are NaN."""
    return member_scores(population_episodes(weights, cfg, base, seeds, steps, options),
                         len(weights))


def relative_score(whole: np.ndarray, ss: np.ndarray, whole_base: np.ndarray,
                   ss_base: np.ndarray, loss_aversion: float = 0.0) -> np.ndarray:
    """Per-episode score ``r = -(log(whole / whole_base) + log(ss / ss_base)) / 2`` (higher is
    better, 0 = the base), at most ``-TERMINATION_PENALTY`` where an episode terminated (NaN);
    an episode worse than the base counts ``1 + loss_aversion`` times (``r + a min(r, 0)``)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        r = -0.5 * (np.log(whole / whole_base) + np.log(ss / ss_base))
    r = np.where(np.isfinite(r), r, -TERMINATION_PENALTY)
    return r + loss_aversion * np.minimum(r, 0.0)


def ars_step(theta: np.ndarray, deltas: np.ndarray, r_plus: np.ndarray, r_minus: np.ndarray,
             top: int, step_size: float) -> np.ndarray:
    """One ARS V1-t update: ``theta + step / (b sigma_R) sum_{top b} (r+ - r-) delta`` over the
    ``top`` directions with the largest ``max(r+, r-)``; ``sigma_R`` is the std of their 2b
    returns (no step when it is zero).  ``deltas`` (D, *theta.shape), ``r_plus``/``r_minus``
    (D,)."""
    order = np.argsort(-np.maximum(r_plus, r_minus), kind="stable")[:top]
    spread = np.std(np.concatenate([r_plus[order], r_minus[order]]))
    if not spread > 0:
        return theta.copy()
    diff = (r_plus[order] - r_minus[order]).reshape((-1,) + (1,) * theta.ndim)
    return theta + step_size / (len(order) * spread) * np.sum(diff * deltas[order], axis=0)


def validate(theta: np.ndarray, mixture: Mixture, base: IntegralGains, args: Args,
             ) -> tuple[float, dict]:
    """Mean :func:`relative_score` of ``theta`` over the validation cells (seeds
    ``VALIDATION_SEED + k``) and its ``train.runs.scalars``."""
    seeds = [VALIDATION_SEED + k for k in range(args.validation_episodes)]
    scores, flown = [], []
    for cfg in mixture.validation or mixture.configs[:1]:
        ep = population_episodes(np.stack([theta, np.zeros_like(theta)]), cfg, base, seeds,
                                 args.steps, switches(args))
        whole, ss = member_scores(ep, 2)
        scores.append(relative_score(whole[0], ss[0], whole[1], ss[1],
                                     args.loss_aversion).mean())
        flown.append(ep)
    return float(np.mean(scores)), validation_scalars(flown, slice(0, len(seeds)))


def iteration(theta: np.ndarray, t: int, args: Args, mixture: Mixture, base: IntegralGains,
              ) -> tuple[np.ndarray, float]:
    """ARS iteration ``t``: the updated ``theta`` and the training score of ``theta`` (mean
    relative score of the unperturbed W on this iteration's episodes)."""
    rng = np.random.default_rng((args.seed, t))
    weights = np.asarray(mixture.copies, float)
    entries = rng.choice(len(mixture.configs), size=args.scenarios, p=weights / weights.sum())
    deltas = rng.standard_normal((args.directions,) + theta.shape)
    members = np.concatenate([theta[None], np.zeros_like(theta)[None],
                              theta + args.noise * deltas, theta - args.noise * deltas])
    seed0 = train_seed(args.seed) + args.episodes * args.scenarios * t
    r = np.zeros((len(members), 0))
    for j, entry in enumerate(entries):
        seeds = [seed0 + args.episodes * j + e for e in range(args.episodes)]
        whole, ss = episode_scores(members, mixture.configs[entry], base, seeds, args.steps,
                                   switches(args))
        r = np.concatenate([r, relative_score(whole, ss, whole[1], ss[1], args.loss_aversion)],
                           axis=1)
    mean = r.mean(axis=1)
    D = args.directions
    return (ars_step(theta, deltas, mean[2:2 + D], mean[2 + D:], args.top, args.step_size),
            float(mean[0]))


def ppo_zip(theta: np.ndarray, base: IntegralGains, path: Path, options: dict | None = None,
            ) -> None:
    """Write ``theta`` as the linear actor of an SB3 PPO zip (``residual_base`` recorded), and
    the same as a policy file beside it (``.npz``, ``baselines.model_file``: weights only), so
    that ``ResidualPolicy.load`` and ``train/evaluate.py`` fly it like every residual."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO

    class Features(gym.Env):  # the spaces only; never stepped
        observation_space = gym.spaces.Box(-np.inf, np.inf, (FEATURE_DIM,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)

    model = PPO("MlpPolicy", Features(), device="cpu", seed=0, n_steps=64, batch_size=64,
                policy_kwargs=dict(net_arch=dict(pi=[], vf=[64, 64]), log_std_init=-3.0))
    with torch.no_grad():
        model.policy.action_net.weight.copy_(torch.as_tensor(theta, dtype=torch.float32))
        model.policy.action_net.bias.zero_()
    options = dict(DEFAULT_SWITCHES if options is None else options)
    model.residual_base = base_record(base, options.pop("features", "own"), **options)
    atomic_write(path, model.save)
    actor = NumpyActor((np.asarray(theta, np.float32),), (np.zeros(4, np.float32),))
    data = policy_file_bytes(actor, model.residual_base)
    atomic_write(path.with_suffix(".npz"), lambda f: f.write(data))


def initial_weights(path: str) -> np.ndarray:
    """The (4, FEATURE_DIM) weights of a linear residual policy file (``--init``: ``.npz`` or
    an SB3 zip, read without unpickling)."""
    from baselines.residual import load_actor

    if not Path(path).is_file():
        raise UsageError(f"--init {path}: no such file; allowed: a residual .npz or .zip")
    try:
        actor = load_actor(path)
    except ModelFileError as err:
        raise UsageError(f"--init: {err}") from None
    theta = np.asarray(actor(np.eye(FEATURE_DIM, dtype=np.float32)), float).T
    x = np.random.default_rng(0).standard_normal((8, FEATURE_DIM)).astype(np.float32)
    if not np.allclose(actor(x), x @ theta.T.astype(np.float32), atol=1e-4):
        raise UsageError(f"--init {path}: its actor is not linear and bias-free; allowed: a "
                         "zip of train/ars_residual.py or a linear train/ppo_residual.py run")
    return theta


def save_state(run_dir: Path, state: dict) -> None:
    """``state.json`` atomically (the commit point)."""
    atomic_write(run_dir / "state.json", lambda f: f.write(json.dumps(state, indent=1).encode()))


def resumed_args(path: Path, saved: object, iterations: object) -> Args:
    """The options a run folder's ``args.json`` (``saved``) records, with ``iterations``;
    a :class:`UsageError` naming the file and the option unless they are this command's,
    each in its range."""
    known = {f for f in asdict(Args())}
    if not isinstance(saved, dict) or set(saved) - known:
        extra = sorted(set(saved) - known) if isinstance(saved, dict) else saved
        raise UsageError(f"{path}: unknown option(s) {extra}; allowed: the options of "
                         f"train/ars_residual.py")
    args = Args(**{**saved, "resume": str(path.parent), "iterations": iterations})
    try:
        check_args(args)
    except UsageError as err:
        raise UsageError(f"{path}: {err}") from None
    return args


def check_state(path: Path, state: object, args: Args) -> None:
    """A :class:`UsageError` naming ``path`` and the field unless ``state`` is an ARS
    checkpoint of a run with options ``args``: ``iteration`` an integer >= 0 whose episodes
    stay in the run seed's block (``check_args``), ``theta`` and
    ``best_theta`` finite (4, FEATURE_DIM) weights, ``best`` None or finite, ``wall_s`` (and
    ``cpu_s``) finite >= 0.  Checked when the run opens, before anything is flown."""
    def bad(field: str, allowed: str) -> UsageError:
        shown = repr(state[field])[:60] if isinstance(state, dict) and field in state else "absent"
        return UsageError(f"{path}: {field} = {shown}; allowed: {allowed}")

    if not isinstance(state, dict):
        raise UsageError(f"{path} is a {type(state).__name__}; allowed: an ARS checkpoint")
    it, most = state.get("iteration"), SEED_BLOCK // (args.episodes * args.scenarios)
    if isinstance(it, bool) or not isinstance(it, int) or not 0 <= it <= most:
        raise bad("iteration", f"an integer in [0, {most}]")
    for field in ("theta", "best_theta"):
        try:
            w = np.asarray(state.get(field), float)
        except (TypeError, ValueError):
            w = np.zeros(0)
        if w.shape != (4, FEATURE_DIM) or not np.isfinite(w).all():
            raise bad(field, f"finite weights of shape (4, {FEATURE_DIM})")
    best = state.get("best")
    if best is not None and (isinstance(best, bool) or not isinstance(best, int | float)
                             or not np.isfinite(best)):
        raise bad("best", "null or a finite number")
    for field in ("wall_s", "cpu_s")[: 1 + ("cpu_s" in state)]:
        value = state.get(field)
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not 0 <= value < np.inf:
            raise bad(field, "a finite number >= 0")


def open_run(args: Args, given: frozenset[str] = frozenset()) -> tuple[Args, Path, dict]:
    """The run folder, the (resumed) arguments and the state to continue from.  A resume
    runs to ``--iterations`` when ``given`` (the options given explicitly) holds it, else to
    the run's own recorded target."""
    if args.resume is None:
        run_dir = Path(args.run_dir or f"runs/ars_s{args.seed}_{time.strftime('%Y%m%d_%H%M%S')}")
        lock_run_dir(run_dir)
        clear_run_dir(run_dir, args.overwrite)
        run_dir.mkdir(parents=True, exist_ok=True)
        atomic_write(run_dir / "args.json", lambda f: f.write(json.dumps(asdict(args), indent=1)
                                                                .encode()))
        (run_dir / "curve.csv").write_text(CURVE_HEADER + "\n")
        theta = np.zeros((4, FEATURE_DIM)) if args.init is None else initial_weights(args.init)
        return args, run_dir, {"iteration": 0, "theta": theta.tolist(), "best": None,
                               "best_theta": theta.tolist(), "wall_s": 0.0}
    run_dir = Path(args.resume)
    if not run_dir.is_dir():
        raise UsageError(f"--resume {run_dir}: no such run folder")
    lock_run_dir(run_dir, "--resume")
    remove_stale_temporaries(run_dir)
    saved = read_run_file(run_dir / "args.json", json.load, "the run's options")
    state = read_run_file(run_dir / "state.json", json.load, "the checkpoint")
    target = args.iterations if "iterations" in given else saved.get("iterations")
    args = resumed_args(run_dir / "args.json", saved, target)
    check_state(run_dir / "state.json", state, args)
    print(f"resuming {run_dir} at iteration {state['iteration']}, to iteration "
          f"{args.iterations} ({'--iterations' if 'iterations' in given else 'its own target'})",
          flush=True)
    if saved.get("iterations") != args.iterations:  # the run's target from now on
        record = json.dumps(asdict(args) | {"resume": saved.get("resume")}, indent=1)
        atomic_write(run_dir / "args.json", lambda f: f.write(record.encode()))
    lines = (run_dir / "curve.csv").read_text().splitlines()
    kept = [ln for ln in lines[1:] if ln.split(",")[0].isdigit()
            and int(ln.split(",")[0]) < state["iteration"] and len(ln.split(",")) == 4]
    atomic_write(run_dir / "curve.csv",
                 lambda f: f.write("\n".join([CURVE_HEADER] + kept).encode() + b"\n"))
    return args, run_dir, state


def plot_curve(run_dir: Path) -> None:
    """``curve.png``: training and validation score per iteration (0 = the integral base)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with (run_dir / "curve.csv").open() as f:
        rows = list(csv.DictReader(f))
    it = np.array([int(r["iteration"]) + 1 for r in rows])
    train = np.array([float(r["train_score"]) for r in rows])
    val = np.array([float(r["validation_score"] or "nan") for r in rows])
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(it, train, ".", color="0.6", label="training episodes (drawn scenarios)")
    ok = np.isfinite(val)
    ax.plot(it[ok], val[ok], "o-", ms=4, label="validation cells")
    ax.axhline(0.0, ls="--", color="k", lw=0.8, label="tuned integral alone")
    ax.set_xlabel("ARS iteration")
    ax.set_ylabel("score: -mean log(error / base error)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, run_dir / "curve.png", dpi=110)
    plt.close(fig)


@releases_run_locks
def train(args: Args, given: frozenset[str] = frozenset()) -> Path:
    """Train (or resume) with the checked options ``args`` (``given``: those given
    explicitly, see :func:`open_run`) and return the run folder (locked for the run's
    life)."""
    args, run_dir, state = open_run(args, given)
    check_args(args)  # a resumed run: its saved options with the new --iterations
    mixture = load_mixture(args.mixture).with_overrides(parse_overrides(args.override))
    base = load_gains()
    scales = {c.env.residual_scale for c in mixture.configs + mixture.validation}
    recorded = switches(args) | ({"residual_scale": scales.pop()} if len(scales) == 1 else {})
    theta = np.asarray(state["theta"], float)
    start = time.time() - state["wall_s"]
    cpu0 = time.process_time() - state.get("cpu_s", 0.0)
    log = ScalarLog(run_dir)
    with stop_on_signals() as stop:
        while state["iteration"] < args.iterations and not stop:
            t = state["iteration"]
            theta, train_score = iteration(theta, t, args, mixture, base)
            val = float("nan")
            if (t + 1) % args.validate_every == 0 or t + 1 == args.iterations:
                val, scalars = validate(theta, mixture, base, args)
                log.write(scalars, t + 1)
                if state["best"] is None or val > state["best"]:
                    state["best"], state["best_theta"] = val, theta.tolist()
                    ppo_zip(theta, base, run_dir / "best.zip", recorded)
            ppo_zip(theta, base, run_dir / "last.zip", recorded)
            state.update(iteration=t + 1, theta=theta.tolist(), wall_s=time.time() - start,
                         cpu_s=time.process_time() - cpu0)
            with (run_dir / "curve.csv").open("a") as f:
                csv.writer(f).writerow([t, f"{state['wall_s']:.1f}", f"{train_score:.5f}",
                                        "" if np.isnan(val) else f"{val:.5f}"])
            save_state(run_dir, state)
            print(f"iteration {t + 1}/{args.iterations}: train score {train_score:+.4f}"
                  + ("" if np.isnan(val) else f", validation {val:+.4f}")
                  + f" ({state['wall_s']:.0f} s)", flush=True)
    if stop:
        raise SystemExit(stop.exit_status)
    plot_curve(run_dir)
    return run_dir


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
