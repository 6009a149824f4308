"""The whole reproduction with the project's own policies beside the paper's controller.

    python -m train.reproduce --out DIR [--quick] [--seeds K]

runs :func:`cotransport_env.report.reproduce.main` (same options, same files) with two peers in the
second panel of Figs. 9 and 11 and in the course table: the integral controller with the tuned gains
of ``cotransport_env/data/configs/baselines/integral_tuned.yaml`` (``train/tune_integral.py``) and
the shipped learned residual (``train.evaluation.options.DEFAULT_MODEL``,
``cotransport_env/data/models/residual_teacher.npz``; ``baselines.residual.ResidualPolicy``).
The package never imports ``baselines``, so it takes the policies as factories and this
command, which may, hands them in (as ``train.view`` does for ``cotransport_env.report.view``).
"""

from __future__ import annotations

from pathlib import Path

from cotransport_env.files import one_line_errors
from train.evaluation.options import DEFAULT_MODEL

COMMAND = "python -m train.reproduce --out {out}"
TUNED = "tuned integral"
RESIDUAL = "learned residual"


def peers(model: str | Path = DEFAULT_MODEL) -> dict:
    """``{label: factory(cfg) -> policy}``: the tuned integral controller and the learned
    residual loaded from ``model`` (``.npz``)."""
    from baselines import IntegralWrenchController
    from baselines.residual import ResidualPolicy
    from train.tune_integral import load_gains

    gains = load_gains()
    return {TUNED: lambda cfg: IntegralWrenchController.from_config(cfg, gains),
            RESIDUAL: lambda cfg: ResidualPolicy.load(model, cfg)}


def main(argv: list[str] | None = None) -> dict:
    """Run the reproduction with :func:`peers`; returns the numbers of ``report.json``.  The
    options are parsed before anything numerical is imported (``--help`` answers at once)."""
    from cotransport_env.report.reproduce import parser

    args = parser().parse_args(argv)
    from cotransport_env.report.reproduce_run import run

    return run(args, peers(), COMMAND)


def console() -> None:
    """The command ``python -m train.reproduce``."""
    one_line_errors(main, "train.reproduce")


if __name__ == "__main__":
    console()
