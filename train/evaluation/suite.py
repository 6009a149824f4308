"""Evaluation suites: the file format of named sets of scenario cells
(``cotransport_env/data/configs/suites/*.yaml``), and the checks of their cells and seeds (flying a
suite: ``train.evaluation.scoring``).

A suite YAML holds ``name``, ``description``, ``episodes`` (per cell and policy),
``steady_fraction`` and ``settle_threshold`` (see ``cotransport_env.metrics``) and ``cells``:
``{cell name: {base: <scenario>, overrides: {dotted.path: value}, references: <int>}}``.  A cell
with ``references: R > 1`` (the ``random`` reference) flies R courses: its episodes are split into
R equal groups and group g follows ``reference.seed`` = the seed of its first episode.  The file
is read as the scenario configs are (``config.parse_yaml``: a key given twice, such as two
cells of one name, is an error), other keys are errors, and every field is checked against its
range (:class:`Suite`, :class:`Cell`) before anything is flown.

Seeds (see ``train.common`` for the training side):

| use                               | seeds                                   |
|-----------------------------------|-----------------------------------------|
| suite episodes (every cell)       | ``SUITE_SEED + k`` = 100 000 + k, k < K |
| validation during training        | 900 000 + k                             |
| training and tune_integral.py     | 1 000 000 and up                        |

Any non-negative first seed is allowed (:func:`check_seeds`); where the episodes overlap the
seeds an evaluated model was trained or validated on (``train.common.run_seeds``), a
:class:`SeenSeedWarning` says so: those results are not held out.
"""

from __future__ import annotations

import math
import numbers
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from cotransport_env import metrics
from cotransport_env.config import Config, ConfigError, check_entry, load_config, parse_yaml
from cotransport_env.config.schema import hover_thrust
from cotransport_env.envs.checks import check_layout
from cotransport_env.package_data import CONFIG_DIR

SUITE_DIR = CONFIG_DIR / "suites"
MAX_EPISODES = 800_000  # per cell and policy: a bound on a suite file's work, not on seeds
HOVER_LIMIT = 0.95  # largest hover thrust / f_max of a suite cell (N = 6 at 2 kg: 91 %)


def _check(ok: bool, name: str, value: object, allowed: str) -> None:
    if not ok:
        raise ConfigError(f"{name} = {value!r} is invalid; allowed: {allowed}")


def _integer(value: object) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _finite(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) \
        and math.isfinite(value)


@dataclass(frozen=True)
class Cell:
    """One scenario of a suite: ``load_config(base, **overrides)``, checked when built
    (:class:`ConfigError` naming the cell and the field).

    Attributes:
        name: cell name (a non-empty string); base: scenario name or ``.yaml`` path;
        overrides: dotted paths -> values.
        references: number of random courses (``reference.seed`` per group of episodes), an
            integer >= 1.
    """

    name: str
    base: str
    overrides: dict = field(default_factory=dict)
    references: int = 1

    def __post_init__(self) -> None:
        _check(isinstance(self.name, str) and self.name != "", "suite cell name", self.name,
               "a non-empty string")
        where = f"suite cell {self.name!r}"
        base, overrides = check_entry(self.base, self.overrides, where)
        _check(_integer(self.references) and self.references >= 1,
               f"{where}: references", self.references, "an integer >= 1")
        object.__setattr__(self, "overrides", overrides)
        object.__setattr__(self, "references", int(self.references))

    def config(self, reference_seed: int | None = None) -> Config:
        """The validated scenario (with ``reference.seed`` when given)."""
        extra = {} if reference_seed is None else {"reference.seed": int(reference_seed)}
        try:
            return load_config(self.base, **self.overrides, **extra)
        except ConfigError as err:
            raise ConfigError(f"suite cell {self.name!r}: {err}") from None

    def groups(self, seeds: list[int]) -> list[tuple[Config, list[int]]]:
        """``(config, seeds)`` per course: one group, or ``references`` equal groups."""
        if self.references == 1:
            return [(self.config(), list(seeds))]
        if len(seeds) % self.references:
            raise ValueError(f"cell {self.name!r}: {len(seeds)} episodes do not split into "
                             f"{self.references} equal groups (references)")
        size = len(seeds) // self.references
        parts = [list(seeds[g * size:(g + 1) * size]) for g in range(self.references)]
        return [(self.config(part[0]), part) for part in parts]


@dataclass(frozen=True)
class Suite:
    """A named set of cells and how they are scored (see the module docstring), checked when
    built: every field against its range (:class:`ConfigError` naming the field).

    Attributes:
        name: a non-empty string; cells: a non-empty tuple of :class:`Cell` with distinct
            names; description: a string.
        episodes: per cell and policy, an integer in ``[1, MAX_EPISODES]`` and a multiple of
            every cell's ``references``.
        steady_fraction: the last fraction of each episode scored as steady state, in (0, 1]
            (``metrics.steady_window``).
        settle_threshold: m, the settling band of ``|e_p|``, finite and > 0.
    """

    name: str
    cells: tuple[Cell, ...]
    description: str = ""
    episodes: int = 50
    steady_fraction: float = 0.5
    settle_threshold: float = metrics.SETTLE_THRESHOLD

    def __post_init__(self) -> None:
        _check(isinstance(self.name, str) and self.name != "", "name", self.name,
               "a non-empty string")
        _check(isinstance(self.description, str), "description", self.description, "a string")
        cells = tuple(self.cells) if isinstance(self.cells, (tuple, list)) else None
        _check(bool(cells) and all(isinstance(c, Cell) for c in cells), "cells", self.cells,
               "a non-empty sequence of suite cells")
        names = [c.name for c in cells]
        twice = [n for n in names if names.count(n) > 1]
        _check(not twice, "cells", names, f"distinct cell names ({twice[:1]} given twice)")
        _check(_integer(self.episodes) and 1 <= self.episodes <= MAX_EPISODES, "episodes",
               self.episodes, f"an integer in [1, {MAX_EPISODES}]")
        for c in cells:
            _check(self.episodes % c.references == 0, "episodes", self.episodes,
                   f"a multiple of every cell's references (cell {c.name!r}: {c.references})")
        _check(_finite(self.steady_fraction) and 0 < self.steady_fraction <= 1,
               "steady_fraction", self.steady_fraction, "a finite number in (0, 1]")
        _check(_finite(self.settle_threshold) and self.settle_threshold > 0, "settle_threshold",
               self.settle_threshold, "a finite number > 0, m")
        for name, value in (("cells", cells), ("episodes", int(self.episodes)),
                            ("steady_fraction", float(self.steady_fraction)),
                            ("settle_threshold", float(self.settle_threshold))):
            object.__setattr__(self, name, value)


_SUITE_KEYS = {"name", "description", "episodes", "steady_fraction", "settle_threshold", "cells"}
_CELL_KEYS = {"base", "overrides", "references"}


def suite_names() -> list[str]:
    """Names of the suites in ``cotransport_env/data/configs/suites``."""
    return sorted(p.stem for p in SUITE_DIR.glob("*.yaml"))


def load_suite(suite: str | Path) -> Suite:
    """A suite by name (``cotransport_env/data/configs/suites/<name>.yaml``) or path, read with the
    unique-key loader (``config.parse_yaml``), every field checked (:class:`Suite`, :class:`Cell`)
    and every cell loaded and checked (:func:`check_flyable`), so that a bad file fails before
    anything is flown; errors start with the file."""
    path = Path(suite)
    if path.suffix not in (".yaml", ".yml"):
        path = SUITE_DIR / f"{suite}.yaml"
    if not path.is_file():
        raise ConfigError(f"suite {str(suite)!r} not found; known: {suite_names()}")
    try:
        out = _parse_suite(parse_yaml(path.read_text(), f"suite file {path}"), path.stem)
        for cell in out.cells:
            check_flyable(cell.config(), cell.name)
    except ConfigError as err:
        text = str(err)
        raise ConfigError(text if text.startswith(f"suite file {path}")
                          else f"suite file {path}: {text}") from None
    return out


def _parse_suite(data: object, default_name: str) -> Suite:
    """The :class:`Suite` of a parsed suite file (unknown keys are errors)."""
    if not isinstance(data, dict) or not isinstance(data.get("cells"), dict) or not data["cells"]:
        raise ConfigError("needs a mapping with a non-empty 'cells' mapping (cell name: "
                          "{base: <scenario>, overrides: {...}, references: R})")
    unknown = set(data) - _SUITE_KEYS
    if unknown:
        raise ConfigError(f"unknown key(s) {sorted(unknown, key=str)}; allowed: "
                          f"{sorted(_SUITE_KEYS)}")
    cells = []
    for name, spec in data["cells"].items():
        if not isinstance(spec, dict) or "base" not in spec:
            raise ConfigError(f"suite cell {name!r} = {spec!r} is invalid; allowed: a mapping "
                              "with 'base' and optionally 'overrides', 'references'")
        extra = set(spec) - _CELL_KEYS
        if extra:
            raise ConfigError(f"suite cell {name!r}: unknown key(s) {sorted(extra, key=str)}; "
                              f"allowed: {sorted(_CELL_KEYS)}")
        cells.append(Cell(name, spec["base"], spec.get("overrides", {}),
                          spec.get("references", 1)))
    return Suite(**{"name": default_name, **data, "cells": tuple(cells)})


def scenario_suite(names: list[str], episodes: int = 50) -> Suite:
    """An ad-hoc suite of whole scenarios (``--scenario``), each loaded and checked."""
    suite = Suite("scenarios", tuple(Cell(n, n) for n in names), episodes=episodes)
    for cell in suite.cells:
        check_flyable(cell.config(), cell.name)
    return suite


def worst_hover_fraction(cfg: Config) -> float:
    """Largest per-rotor hover thrust over ``f_max`` the episodes can draw: the true mass up
    to ``m (1 + mass_error)`` shared by the 4N rotors of a level assembly."""
    worst = hover_thrust(cfg) * (1.0 + cfg.disturbances.mass_error)
    return worst / cfg.quadrotor.f_max


def check_flyable(cfg: Config, name: str) -> float:
    """Raise a ConfigError unless hover leaves a control margin (:func:`worst_hover_fraction` below
    :data:`HOVER_LIMIT`; config validation already rejects 100 %), and warn where the paper's
    controller cannot fly the layout (``envs.checks.check_layout``); returns the fraction."""
    frac = worst_hover_fraction(cfg)
    if frac >= HOVER_LIMIT:
        raise ConfigError(f"suite cell {name!r}: hover needs {frac:.0%} of f_max per rotor "
                          f"(N = {cfg.attachments.num_quadrotors}, m = {cfg.payload.mass} kg); "
                          f"allowed: below {HOVER_LIMIT:.0%}, to leave thrust for control")
    check_layout(cfg)
    return frac


class SeenSeedWarning(UserWarning):
    """Evaluation seeds that an evaluated model was trained or validated on."""


def check_seeds(seed0: int, episodes: int,
                seen: Mapping[str, Mapping[str, range]] | None = None) -> list[int]:
    """The suite seeds ``seed0 .. seed0 + episodes - 1`` (any integer ``seed0 >= 0``).

    Args:
        seed0: first seed; episodes: how many (>= 1).
        seen: ``{policy: {use: range}}``, the seeds each evaluated model was trained or
            validated on (``use``: "training", "validation"; ``train.common.run_seeds``).
            Each overlap with the suite seeds gives a :class:`SeenSeedWarning`.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes = {episodes!r}; allowed: an integer >= 1")
    if isinstance(seed0, bool) or not isinstance(seed0, int) or seed0 < 0:
        raise ValueError(f"seed = {seed0!r}; allowed: an integer >= 0")
    seeds = range(seed0, seed0 + episodes)
    for policy, uses in (seen or {}).items():
        for use, r in uses.items():
            lo, hi = max(seeds.start, r.start), min(seeds.stop, r.stop)
            if lo < hi:
                warnings.warn(f"seeds {lo} .. {hi - 1} are among the {use} seeds of {policy!r} "
                              f"({r.start} .. {r.stop - 1}): its results there are not held "
                              "out", SeenSeedWarning, stacklevel=2)
    return list(seeds)


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
