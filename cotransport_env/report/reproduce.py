"""Reproduce the paper's figures and tables in one command.

``python -m cotransport_env.report.reproduce --out DIR`` writes into ``DIR``:

- ``fig4_pair_torque.png``: a pair's y-torque profile (eqs. 19-21) without compensation, and
  with the compensation of eqs. (22)-(25), against the desired ``2 tau_cy`` (Proposition 1);
- ``fig5-7/``: Algorithm 1 against snap-only with hand-picked times
  (:mod:`cotransport_env.trajectory.fig5_7`);
- the Fig. 10 course (:data:`COURSE`, ``cotransport_env/data/configs/maneuvers.yaml``: over a wall,
  under a wall, around a pillar) flown over 20 seeds: ``fig8_tracking.png`` (seed 0, nominal:
  desired and flown position, Euler angles), ``fig9_errors.png`` (5 cm attachment errors) and
  ``fig11_errors.png`` (those plus sensor noise and an initial error) as the mean and 10-90 %
  band of ``|e_p|`` and ``|e_R|`` (arrays in ``bands.npz``), and ``fig10_course.png``: the
  boxes, the reference, the flown paths and snapshots of the assembly;
- ``report.md``: the tables (Proposition 1 check, allocation against linear programs, the
  course flights: collisions, clearance, tracking errors), each with the command that made it,
  and ``report.json`` with the same numbers.

The package flies the paper's controller only: it never imports ``baselines``.  The second
panel of Figs. 9 and 11 (the tuned integral controller and the learned residual) comes from
``python -m train.reproduce --out DIR``, which runs this module's :func:`main` with those
policies as ``peers``.

``--quick`` runs a reduced version (fewer samples, seeds and steps; Algorithm 1 with two
outer iterations) for the tests.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from cotransport_env.report.figures import PolicyFactory

# Standard library only up to the parsing: the work is in ``cotransport_env.report.reproduce_run``.

COMMAND = "python -m cotransport_env.report.reproduce --out {out}"


def parser() -> argparse.ArgumentParser:
    """The command's options."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("outputs/reproduce"),
                   help="folder of the figures and the report (default: %(default)s)")
    p.add_argument("--quick", action="store_true", help="reduced version (tests)")
    p.add_argument("--seeds", type=int, default=None, help="seeds of the course flights "
                   "(default 20; --quick: 2)")
    return p


def main(argv: list[str] | None = None, peers: Mapping[str, PolicyFactory] | None = None,
         command: str = COMMAND) -> dict:
    """Run everything; returns the numbers of ``report.json``.

    ``peers``: further policies for the second panel of Figs. 9 and 11 and the course table,
    ``{label: factory(cfg) -> policy}`` (the runner's convention, ``rollout``); the package
    has none of its own (``train.reproduce`` passes the tuned integral and the learned
    residual).  ``command``: how the report names the command that made it."""
    args = parser().parse_args(argv)
    from cotransport_env.report.reproduce_run import run

    return run(args, peers, command)


if __name__ == "__main__":
    from cotransport_env.files import one_line_errors

    one_line_errors(main, "reproduce")
