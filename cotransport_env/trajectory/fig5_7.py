"""Reproduce the paper's Fig. 5-7: snap-only with hand-picked times against Algorithm 1.

``python -m cotransport_env.trajectory.fig5_7`` runs Algorithm 1 (open loop, the Fig. 5-7
bounds ``f in [m g - 0.5, m g + 0.5]`` N and ``|tau| <= 0.01`` N m, m = 2 kg,
J = diag(0.17, 0.17, 0.34), corridor 1 m about the waypoint polyline) on the stored six
waypoints, prints the segment times and the worst (normalised, <= 0 where satisfied)
violations of both trajectories, and writes ``summary.json``, ``fig5_trajectory.png``,
``fig6_thrust.png`` and ``fig7_moments.png``.  The waypoints are ours (the paper's came from
FMT* and are unpublished).

``--sweep 8 10 12 20`` adds one Algorithm 1 run per ``T_max`` and prints a table: total time,
largest distance from the waypoint polyline, and the worst violation on the fine grid.

Every number in ``summary.json`` is measured on the returned trajectory: ``penalty`` is the
fine-grid penalty (the progress bar shows the best feasible total and the penalty of the
current, not yet stretched, iterate), ``status``/``message`` say why the run stopped and
whether it converged.
"""

from __future__ import annotations

import argparse
from pathlib import Path

# Standard library only up to the parsing: the work is in
# ``cotransport_env.trajectory.fig5_7_run`` (and this package's names load lazily).


def parser() -> argparse.ArgumentParser:
    """The command's options."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("outputs/trajectory"),
                   help="folder of summary.json and the figures (default: %(default)s)")
    p.add_argument("--t-max", type=float, default=10.0, help="T_max of Algorithm 1, s")
    p.add_argument("--max-outer", type=int, default=8,
                   help="Algorithm 1's outer iterations at most (a count, so that the result "
                        "does not depend on the machine's speed; default: %(default)s)")
    p.add_argument("--method", choices=("projected", "penalty"), default="projected",
                   help="line-search trial points stretched to feasibility, or the paper's "
                        "pure penalty")
    p.add_argument("--sweep", type=float, nargs="*", default=None, metavar="T_MAX",
                   help="also run these T_max values and print a table")
    return p


def main(argv: list[str] | None = None) -> dict:
    """Run Algorithm 1 and write the figures; returns the summary."""
    args = parser().parse_args(argv)
    from cotransport_env.trajectory.fig5_7_run import run

    return run(args)


if __name__ == "__main__":
    from cotransport_env.files import one_line_errors

    one_line_errors(main, "trajectory.fig5_7")
