"""Evaluate policies on suites of scenarios, paired by seed, with intervals.

    python train/evaluate.py                   # the three suites: paper, generalisation, stress
    python train/evaluate.py --scenario paper_robust --policy controller --policy residual

Policies: ``controller`` (``baselines.DistributedWrenchController``), ``integral``
(``baselines.IntegralWrenchController`` with its default gains), ``integral_tuned`` (the gains of
``cotransport_env/data/configs/baselines/integral_tuned.yaml``, from ``train/tune_integral.py``),
``observer`` (``baselines.observer.ObserverWrenchController``: the wrench observer of
``cotransport_env/data/configs/baselines/observer_tuned.yaml``, from ``train/tune_observer.py``,
on the tuned integral with the torque clamp tuned there), ``residual`` (``--model``, default
``cotransport_env/data/models/residual_teacher.npz``) and any ``--extra-model NAME=PATH``
(residual policy files, ``.npz`` or SB3 ``.zip``, or ``.pt`` policies of ``train/ippo.py`` and
``train/mappo.py`` through ``train.marl.policy.MarlPolicy``) and any ``--rllib NAME=RUN_DIR``
(runs of ``train/rllib_ppo.py``, through ``train.rllib.run.RLlibPolicy``; needs the ``rllib``
extra).
The first four are the baselines every other policy is compared with.

The upper rows: ``centralised`` (``baselines.CentralisedReference`` with the tuned integral
gains), ``centralised_pd`` (the same without integral action) and ``centralised_observer``
(the tuned integral and the tuned observer on the fused stream) are NOT policies of the
environment's no-communication setting: they fuse all robots' measurements and allocate all
4N rotors jointly with the true attachments (``baselines/centralised.py``).  For every other
non-baseline policy the table gives its share of the gap closed per cell and metric,
``(best baseline - policy) / (best baseline - best reference)`` of the means
(``cotransport_env.metrics.gap_closed``; "n/a" where the gap is not positive).

Suites (``cotransport_env/data/configs/suites``, see ``train/evaluation/suite.py`` for the format
and the seed table; by default all of :data:`DEFAULT_SUITES`): every
policy flies the same K episodes (default 50, seeds 100 000 + k; ``--seed`` any integer >= 0)
in each cell.  Where those seeds overlap what a model was trained, tuned or validated on
(:func:`seen_seeds`), a ``SeenSeedWarning`` says so.  Metrics per episode
(``cotransport_env.metrics``, a crash counted over the rest of the horizon): whole-episode and
steady-state (last half) RMS, max error, settling time to 2 cm, success, effort, fallbacks;
means with 95 % intervals (t for means, Wilson for rates, bootstrap for counts); differences
against each baseline and against the better baseline per metric with a paired 95 % t
interval over every episode.  Everything named is checked (suites, scenarios, policies,
models) before anything is flown.

Writes into ``--out``: ``table.txt`` (printed too), ``results.csv``, ``comparisons.csv``,
``gap_closed.csv``,
``results.json`` (or ``--json``; models recorded as repository-relative path or file name plus
sha256), ``errors_<cell>.png`` (``--plots``) and ``hard_episode.gif`` (``--gif``, off by
default: about 10 s per policy).  An ``--out`` (or ``--json``) holding the results of an
earlier evaluation is refused unless ``--overwrite``.  No policy but the ``.pt`` and
``--rllib`` ones imports torch: a residual SB3 zip is read as arrays, as its ``.npz``.
"""

from __future__ import annotations

import sys

from train.evaluation.options import parse_args


def main(argv: list[str] | None = None) -> dict:
    """Evaluate every policy on every cell; write table, CSVs, JSON, plots (and GIF); returns
    ``{cell: {summary, compare, ...}}`` over all suites run (``train.evaluation.run.evaluate``).
    The options are parsed before the numerical core is imported."""
    args = parse_args(argv, __doc__.split("\n")[0])
    from train.evaluation.run import evaluate

    return evaluate(args)


def cli(argv: list[str] | None = None) -> int:
    """:func:`main` with bad input reported as one line and exit status 2: a ``ValueError``
    (``ConfigError`` among them), a missing file, or one that could not be written; a Ctrl-C
    as one line and status 130 (the shell's 128 + SIGINT, as the trainers exit)."""
    try:
        main(argv)
    except KeyboardInterrupt:
        print("evaluate.py: interrupted (SIGINT); no table or results were written",
              file=sys.stderr)
        return 130
    except Exception as err:
        files = sys.modules.get("cotransport_env.files")  # loaded if anything was written
        if not isinstance(err, (ValueError, FileNotFoundError)
                          + ((files.WriteError,) if files else ())):
            raise
        print(f"evaluate.py: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    return 0


def console() -> None:
    """The command: ``python train/evaluate.py`` or ``cotransport-evaluate``."""
    sys.exit(cli())


if __name__ == "__main__":
    console()
