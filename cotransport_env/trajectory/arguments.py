"""Argument checks of Algorithm 1 and the planner, run before any work.

Each failure is one ``ValueError`` line naming the argument and what is allowed,
``<name> = <value> is invalid; allowed: <allowed>`` (the form of the config errors), rather than
an ``OverflowError`` from the sampler, a SciPy bracket error or a success on a massless payload.
"""

from __future__ import annotations

import math
import reprlib
from collections.abc import Mapping
from numbers import Integral, Real

import numpy as np

from .minsnap import MIN_ORDER

SAME_POINT = 1e-6
"""m: consecutive waypoints (or start and goal) closer than this are the same point, a segment
of length zero that has no min-snap time scale (Algorithm 1's start is proportional to it)."""


def invalid(name: str, value: object, allowed: str) -> ValueError:
    """The error ``<name> = <value> is invalid; allowed: <allowed>`` (one line)."""
    shown = reprlib.repr(value.tolist() if isinstance(value, np.ndarray) else value)
    return ValueError(f"{name} = {' '.join(shown.split())} is invalid; allowed: {allowed}")


def check_number(name: str, value: object, low: float, *, above: bool = False,
                 integer: bool = False, unit: str = "") -> float | int:
    """``value`` if it is a finite real number (an integer if ``integer``; never a bool) that
    is ``>= low`` (``> low`` if ``above``), else :func:`invalid`."""
    kind = Integral if integer else Real
    ok = (isinstance(value, kind) and not isinstance(value, bool | np.bool_)
          and math.isfinite(value) and (value > low if above else value >= low))
    if not ok:
        allowed = (f"{'an integer' if integer else 'a finite number'} "
                   f"{'>' if above else '>='} {low:g}{' ' + unit if unit else ''}")
        raise invalid(name, value, allowed)
    return int(value) if integer else float(value)


def check_point(name: str, value: object) -> np.ndarray:
    """``value`` as a finite position (3,), m, else :func:`invalid`."""
    try:
        p = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        p = None
    if p is None or p.shape != (3,) or not np.all(np.isfinite(p)):
        raise invalid(name, value, "three finite numbers (x, y, z), m, inertial, z down")
    return p


def check_waypoints(waypoints: object) -> np.ndarray:
    """``waypoints`` as a finite (n+1, 3 or 4) float array, n >= 1, whose consecutive positions
    are at least :data:`SAME_POINT` apart; else a ValueError naming the waypoint."""
    try:
        w = np.asarray(waypoints, dtype=float)
    except (TypeError, ValueError, OverflowError):
        w = np.zeros((0, 0))
    if w.ndim != 2 or len(w) < 2 or w.shape[1] not in (3, 4):
        raise invalid("waypoints", waypoints, "an array (n+1, 3) of positions, m, or (n+1, 4) "
                      "with yaw, rad, n >= 1")
    bad = np.flatnonzero(~np.all(np.isfinite(w), axis=1))
    if bad.size:
        raise invalid(f"waypoints[{bad[0]}]", w[bad[0]], "finite numbers (m, and rad for yaw)")
    step = np.linalg.norm(np.diff(w[:, :3], axis=0), axis=1)
    short = np.flatnonzero(step < SAME_POINT)
    if short.size:
        i = int(short[0])
        raise invalid(f"waypoints[{i + 1}]", w[i + 1, :3], f"a position at least {SAME_POINT:g}"
                      f" m from waypoints[{i}] (consecutive waypoints must differ: a segment "
                      "of length zero has no time scale)")
    return w


def check_inertia(inertia: object) -> np.ndarray:
    """``inertia`` as (3,) positive diagonal or (3, 3) symmetric positive definite, kg m^2."""
    try:
        J = np.asarray(inertia, dtype=float)
    except (TypeError, ValueError, OverflowError):
        J = np.zeros(0)
    ok = J.shape in ((3,), (3, 3)) and np.all(np.isfinite(J))
    if ok and J.ndim == 1:
        ok = bool(np.all(J > 0))
    elif ok:
        ok = np.allclose(J, J.T) and bool(np.linalg.eigvalsh(J)[0] > 0)
    if not ok:
        raise invalid("inertia", inertia, "three finite moments > 0 (diagonal) or a symmetric "
                      "positive definite (3, 3) matrix, kg m^2")
    return J


def check_box(box: object) -> None:
    """A net-wrench box (``f_lo < f_hi`` N, ``tau_max > 0`` N m, all finite) or ``None``."""
    if box is None:
        return
    f_lo, f_hi, tau = (getattr(box, k, None) for k in ("f_lo", "f_hi", "tau_max"))
    nums = all(isinstance(v, Real) and math.isfinite(v) for v in (f_lo, f_hi, tau))
    if not (nums and f_lo < f_hi and tau > 0):
        raise invalid("box", box, "None or a WrenchBox with finite f_lo < f_hi (N) and "
                      "tau_max > 0 (N m)")


def check_algorithm1(a: Mapping) -> None:
    """Every argument of ``optimize_durations`` in ``a`` (its bound arguments, defaults
    applied; ``waypoints`` may be ``None`` when the caller makes them later)."""
    if a["waypoints"] is not None:
        check_waypoints(a["waypoints"])
    check_box(a["box"])
    check_number("mass", a["mass"], 0.0, above=True, unit="kg")
    check_inertia(a["inertia"])
    check_number("gravity", a["gravity"], 0.0, above=True, unit="m/s^2")
    for name, allowed in (("mode", ("open_loop", "closed_loop")),
                          ("objective", ("time", "snap_time")),
                          ("method", ("projected", "penalty"))):
        if a[name] not in allowed:
            raise invalid(name, a[name], " or ".join(map(repr, allowed)))
    t_max = math.inf if a["t_max"] is None else check_number("t_max", a["t_max"], 0.0,
                                                             above=True, unit="s")
    t_min = check_number("t_min", a["t_min"], 0.0, above=True, unit="s")
    if not t_min < t_max:
        raise invalid("t_min", t_min, f"0 < t_min < t_max = {t_max:g} s")
    if a["corridor"] is not None:
        check_number("corridor", a["corridor"], 0.0, above=True, unit="m (or None)")
    check_number("payload_radius", a["payload_radius"], 0.0, above=True, unit="m")
    for name in ("payload_thickness", "clearance"):
        check_number(name, a[name], 0.0, unit="m")
    check_number("rho", a["rho"], 0.0, above=True, unit="m^2/s^8")
    check_number("max_outer", a["max_outer"], 1, integer=True)
    check_number("max_rounds", a["max_rounds"], 1, integer=True)
    for name in ("insert", "certify"):
        if not isinstance(a[name], bool | np.bool_):
            raise invalid(name, a[name], "True or False")
    if a["max_seconds"] is not None:
        check_number("max_seconds", a["max_seconds"], 0.0, unit="s (or None)")
    check_number("rtol", a["rtol"], 0.0)
    check_number("xatol", a["xatol"], 0.0, above=True, unit="s")
    check_number("per_segment", a["per_segment"], 1, integer=True)
    check_number("fine_factor", a["fine_factor"], 16, integer=True)
    check_number("order", a["order"], MIN_ORDER, integer=True)
