"""The allowed ranges of a :class:`cotransport_env.config.Config` and how a bad value is named:
the limits (each with the reason for its value), :class:`ConfigError`, the quotation of a bad
value, the bound on a batch and the allowed references and QP solvers.  The checks of a config
against them are in :mod:`cotransport_env.config.checks`.

The stored courses among the references (:mod:`cotransport_env.trajectory.references`) and
``qpsolvers``'s installed solvers are asked for only when a check needs them, so that
``import cotransport_env.config`` (a command's ``--help``) stays light.
"""

from __future__ import annotations

import functools
import numbers

TIMED_REFERENCES = ("line", "circle", "figure_eight")
"""References whose ``period`` (and ``scale``, ``height``) set their speed."""
MIN_PERIOD_STEPS = 20
"""``reference.period >= MIN_PERIOD_STEPS * sim.control_dt``: the fastest harmonic of a timed
reference (two cycles per period for ``figure_eight``) then spans >= 10 control steps, five
times the Nyquist rate of the controller that samples it."""
LAYOUTS = ("ring", "explicit", "random")
"""``attachments.layout``: evenly spaced, given points, or drawn per episode."""
COM_OFFSET_MODES = ("disc", "circle")
"""``disturbances.com_offset_mode``: uniform in the disc, or on its circle (fixed magnitude)."""
POSITION_ERROR_MODES = ("sphere", "ball")
"""``initial.position_error_mode``: exactly ``position_error`` long in a uniform direction, or
uniform in the ball of that radius (``config.InitialConfig``)."""
COINCIDENT_POINTS = 1e-6
"""m: two attachment points closer than this are the same point (two robots in one place)."""
MAX_QUADROTORS = 4096
"""Largest ``attachments.num_quadrotors``: building an env is O(N log N) in the robots (the
pairing of :func:`cotransport_env.physics.geometry.centro_symmetry`) and a step O(N), so 4096
robots build in about a second (``benchmarks/bench_env.py``); the bound keeps a typo such
as ``num_quadrotors: 100000`` from stalling the setup and the observation dicts."""
MAX_EPISODE_SECONDS = 3600.0
MAX_STEPS = 360_000
"""Bounds on ``sim.max_steps * sim.control_dt`` (s) and ``sim.max_steps``: the simulator
tabulates the reference at every control step and integrates its yaw over the whole episode
when it is built (measured: 18 s and 0.43 GB for 200 000 steps of ``figure_eight`` at 100 Hz,
about linear in both), so an hour at 100 Hz is the largest episode whose setup stays under a
minute and a gigabyte."""
MAX_ROBOT_ROWS = 2**22
"""Largest ``num_envs * num_quadrotors`` of one batch (simulator, task, environments): a robot
row takes about :data:`BYTES_PER_ROBOT_ROW` of memory, so the largest batch needs about 16 GiB.
``num_envs = 10**9`` once failed with a bare ``MemoryError`` for 134 GiB at its first array."""
BYTES_PER_ROBOT_ROW = 4096
"""Bytes of memory per robot row of a batch, measured (``tracemalloc`` peak over construction,
reset and a step: 3.9-4.0 KB at N = 16 and 64)."""
MAX_OBSTACLES = 4096
"""Most ``obstacles`` boxes: every step tests the assembly's disc against each box in every
environment, so the count sets the work of a step as the substeps do (the shipped scenarios
have at most 3, the random worlds tens)."""
MAX_PHYSICS_SUBSTEPS = 1000
"""Largest ``sim.physics_substeps``: the RK4 steps of one control step, the work of a step
(about 0.8 us each at N = 8, so 1000 take about a millisecond; 10**7 validated and took 8.2 s
per control step).  At 100 Hz that is a physics step of 10 us, far below the fastest time
constant of the model."""


class ConfigError(ValueError):
    """An invalid configuration value; the message names the field and the allowed range."""


SHOWN_CHARACTERS = 60
"""Longest quotation of a bad value in an error message: a ``base:`` linked to ``/etc/passwd``
put about 300 characters of that file in one."""


def shown(value: object) -> str:
    """``repr(value)`` (escaped), cut to :data:`SHOWN_CHARACTERS` with its length said."""
    text = repr(value)
    if len(text) <= SHOWN_CHARACTERS:
        return text
    return f"{text[:SHOWN_CHARACTERS]}... ({len(text)} characters)"


def check_num_envs(num_envs: object, num_robots: int) -> int:
    """``num_envs`` (B) as an int if it is an integer >= 1 with ``B * num_robots`` at most
    :data:`MAX_ROBOT_ROWS`; a ``ValueError`` naming it, the range and the memory it would
    need otherwise."""
    if isinstance(num_envs, bool) or not isinstance(num_envs, numbers.Integral) or num_envs < 1:
        raise ValueError(f"num_envs = {num_envs!r} is invalid; allowed: an integer >= 1")
    most = MAX_ROBOT_ROWS // num_robots
    if num_envs > most:
        need = num_envs * num_robots * BYTES_PER_ROBOT_ROW / 2**30
        raise ValueError(f"num_envs = {num_envs} is invalid; allowed: at most {most} with "
                         f"{num_robots} robots (num_envs * N <= {MAX_ROBOT_ROWS} robot rows, "
                         f"about {BYTES_PER_ROBOT_ROW} bytes each): this batch would need about "
                         f"{need:.4g} GiB of memory")
    return int(num_envs)


def reference_names() -> tuple[str, ...]:
    """Allowed ``reference.name`` values: hover, the timed shapes, random and the stored
    courses (:data:`cotransport_env.trajectory.references.COURSES`)."""
    from cotransport_env.trajectory.references import COURSES

    return ("hover", *TIMED_REFERENCES, "random", *COURSES)


@functools.cache
def qp_solvers() -> tuple[str, ...]:
    """The qpsolvers solvers installed here (``qpsolvers.available_solvers``)."""
    import qpsolvers

    return tuple(qpsolvers.available_solvers)
