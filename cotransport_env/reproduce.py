"""Reproduce the paper's figures and tables in one command.

``python -m cotransport_env.reproduce --out DIR`` writes into ``DIR``:

- ``fig4_pair_torque.png``: a pair's y-torque profile (eqs. 19-21) without compensation, and
  with the compensation of eqs. (22)-(25), against the desired ``2 tau_cy`` (Proposition 1);
- ``fig5-7/``: Algorithm 1 against snap-only with hand-picked times
  (:mod:`cotransport_env.trajectory.reproduce`);
- ``fig8_tracking.png`` (nominal figure-eight), ``fig9_errors.png`` (5 cm attachment errors)
  and ``fig11_errors.png`` (those plus sensor noise and a 0.1 m initial error), flown by the
  distributed controller (:func:`cotransport_env.demo.plot`);
- ``fig10_cluttered.png``: the Fig. 10 flight through the corridor and under the wall
  (``configs/cluttered.yaml``) with the boxes, the reference and the flown paths;
- ``report.md``: the tables (Proposition 1 check, allocation against linear programs, tracking
  errors, the cluttered flight over seeds), each with the command that made it, and
  ``report.json`` with the same numbers.

``--quick`` runs a reduced version (fewer samples, seeds and steps; Algorithm 1 under a time
budget) for the tests.  The full run takes about a minute on two cores once compiled.
"""

from __future__ import annotations

import argparse
from pathlib import Path

# Standard library only up to the parsing: the work is in ``cotransport_env.reproduce_run``.


def parser() -> argparse.ArgumentParser:
    """The command's options."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("outputs/reproduce"),
                   help="folder of the figures and the report (default: %(default)s)")
    p.add_argument("--quick", action="store_true",
                   help="reduced version: fewer samples, seeds and steps (for the tests)")
    p.add_argument("--seeds", type=int, default=None,
                   help="seeds of the cluttered flights (default: 20, 2 with --quick)")
    return p


def main(argv: list[str] | None = None) -> dict:
    """Run everything; returns the numbers of ``report.json``."""
    args = parser().parse_args(argv)
    from cotransport_env.reproduce_run import run

    return run(args)


if __name__ == "__main__":
    from cotransport_env.files import one_line_errors

    one_line_errors(main, "reproduce")
