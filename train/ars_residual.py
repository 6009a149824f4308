"""Augmented random search (ARS) for the decentralised linear residual on the integral base.

    python train/ars_residual.py --run-dir runs/ars_s0

trains the shipped ``cotransport_env/data/models/residual.zip``: one linear, bias-free map ``a = W
x`` (W: 4 x 54) shared by every robot, from the robot's own error features ``x``
(``baselines.features.OwnErrorFeatures``, its own observation stream only) to a thrust residual
``residual_scale * clip(a, -1, 1)`` N per rotor on top of the tuned integral controller,
scaled by 8/N (``--team-scaled``) and clipped to the margin the base thrust leaves both ways
(``--margin-clipped``; ``cotransport_env.control.actions.margin_clip``).

## Why random search and not PPO here
The metric a user checks first on a long mission is the steady-state error, and after the 0.1 m
initial error the integral controller's error is a slow mode: RMS over 2 s windows falls from
24 mm (4-6 s) to 2.5 mm (18-20 s) on paper_robust.  PPO with ``gamma = 0.99`` at 100 Hz sees a 1 s
horizon, so what a residual does to the integrator's windup is invisible to it; the PPO residuals of
``cotransport_env/data/models/README.md`` win the whole-episode RMS and lose the steady state.  ARS
(Mania, Guy and Recht, "Simple random search of static linear policies is competitive for
reinforcement learning", NeurIPS 2018; version V1-t: top-b directions, step scaled by the std of
their returns) optimises the episode metric itself:

    r(W) = - mean over episodes of (log(rms / rms_base) + log(ss / ss_base)) / 2

with ``rms`` the whole-episode and ``ss`` the last-half RMS position error of the policy and
``*_base`` those of the integral base alone on the same episode (the same seed and scenario), so
that every scenario weighs the same whatever its error scale.  An episode that terminates
scores at most ``-TERMINATION_PENALTY``, and an episode worse than the base counts
``1 + --loss-aversion`` times (default 3 times): the evaluation asks for a paired interval
below zero, which a few bad episodes spoil, and near saturation (6 robots hover at 91 % of
f_max) a linear residual had rare episodes far worse than the base.  Each iteration draws
``--scenarios`` entries of the training mixture
(``cotransport_env/data/configs/train/ars_mix.yaml``) and, for each, flies the unperturbed ``W``,
the base and ``W +- noise * delta_j`` (j < ``--directions``) on the same ``--episodes`` seeds in one
batched task (common random numbers; sb3-contrib's
ARS evaluates one perturbation at a time through a single-agent env, far slower here
(``benchmarks/results/design_measurements.md``), and its models are not PPO zips).

## Run folder (``--run-dir``)
``state.json`` (iteration, W, the best W and its validation score, wall and CPU time: written
atomically after every iteration, the commit point of ``--resume``), ``curve.csv`` (one row per
iteration) and ``curve.png`` (at the end), ``best.npz``/``last.npz`` (policy files, weights
only, whose linear actor is ``W``; ``baselines.model_file``) with ``best.zip``/``last.zip`` (the
same as SB3 PPO zips), each loadable by ``baselines.residual.ResidualPolicy.load``,
``args.json`` and ``tb/`` (TensorBoard: the scalars of ``train.runs.scalars`` at each validation,
by iteration).  Validation every ``--validate-every`` iterations on the mixture's validation
cells (seeds 900 000 + k); the best ``W`` by validation score is ``best.npz``.  SIGINT/SIGTERM
stop after the current iteration (exit 130/143).

Seeds: iteration ``t`` of run seed ``s`` draws episode seeds ``TRAIN_SEED_BASE + 100 000 s +
E t + e`` (e < E) and its directions and scenarios from ``numpy.random.default_rng((s, t))``,
so a resumed run is the uninterrupted one.
"""

from __future__ import annotations

from pathlib import Path

from train.ars.options import check_args, given_options, parse_args
from train.common import cli


def main(argv: list[str] | None = None) -> Path:
    """Train (or resume) and return the run folder (``train.ars.run.train``); the options are
    parsed and checked before the numerical core is imported."""
    args = parse_args(argv, __doc__.splitlines()[0])
    check_args(args)
    from train.ars.run import train

    return train(args, given_options(argv))


def console() -> None:
    """The command: ``python train/ars_residual.py`` or its console script (``pyproject.toml``)."""
    cli(main)


if __name__ == "__main__":
    console()


