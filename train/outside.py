"""Scenarios and seeds outside this repository's suites: the check of
``cotransport_env/data/models/README.md``.

    python train/outside.py                               # every scenario, 30 episodes each
    python train/outside.py --only n20 wind_const_x --episodes 10
    python train/outside.py --smoke                       # 2 episodes of one scenario, 50 steps

Flies the controller, the tuned integral and a learned residual (``--model``, default
``cotransport_env/data/models/residual_teacher.npz``) on :data:`SCENARIOS`, none of which is in
``cotransport_env/data/configs/``, each on the same fresh seeds (default 5 000 000 + k: in no
training block of run seeds below 40, and far from the suites' and the validation seeds;
``train.common``), through the suite machinery (``train.evaluation.scoring.evaluate_suite``:
crashes counted, paired by seed, every episode a pair).
 Scenarios (every one is ``paper_robust`` or ``hard`` with one or two things changed; payload
inertias scale with the mass as in ``cotransport_env/data/configs/suites/generalisation.yaml``):

- the ten of ``cotransport_env/data/models/README.md``'s table (``n9_r0.6`` .. ``n11_gusts``), as
  described there;
- the twelve of issue 18 (``n20`` .. ``n5_fmax_min``), as its text describes them.  Where the
  issue gives no number, the value here is our reading and the scenario's comment says so:
  ``inertia_mismatch`` +-20 % per axis, ``fast_course`` a 7 s lap, ``motor_lag_x2`` twice
  hard's 20 ms.  ``authors_course`` is the course of the paper authors' public code
  (StanfordMSL/QuadsManip, MIT licence): its keyframes ``"003"`` ("waypoints used in ICRA
  paper") with the segment times of its time-optimised ``traj_time_opt.npz``, flown here as our
  min-snap through those waypoints (eq. 34), moved to start at ``trajectory.ORIGIN``
  (theirs starts at (0, 0, 0), our ground).

Writes into ``--out`` (default ``outputs/outside``), each file atomically
(``cotransport_env.files``): ``table.md`` (printed: the README-style table of
``train/readme_table.py``, with verdicts), ``table.txt`` (the full table of
``train/evaluate.py``) and ``results.json``.
"""

from __future__ import annotations

from train.common import cli, dataclass_parser
from train.evaluation.outside_options import OUTSIDE_SEED, Args

__all__ = ["OUTSIDE_SEED", "Args", "main"]


def main(argv: list[str] | None = None) -> dict:
    """Parse ``argv`` and fly (``train.evaluation.outside_run.run``); the options are parsed
    before the numerical core is imported."""
    p = dataclass_parser(Args, __doc__.splitlines()[0], {"steps": int})
    args = Args(**vars(p.parse_args(argv)))
    from train.evaluation.outside_run import run

    return run(args)


def console() -> None:
    """The command: ``python train/outside.py``."""
    cli(main)


if __name__ == "__main__":
    console()
