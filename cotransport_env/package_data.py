"""Where the package's data lives: ``cotransport_env/data/``, found through
:mod:`importlib.resources`, so that a clone, an editable install and an installed wheel read
the same files.

| folder                          | what                                                     |
|---------------------------------|----------------------------------------------------------|
| ``data/configs/*.yaml``         | the scenarios (:data:`CONFIG_DIR`, ``load_config(name)``) |
| ``data/configs/suites/``        | the evaluation suites (``train/evaluation/suite.py``)     |
| ``data/configs/train/``         | the training mixtures (``train/runs/scenario_mix.py``)    |
| ``data/configs/baselines/``     | the tuned integral gains (``train/tune_integral.py``)     |
| ``data/models/``                | the shipped policy files (:data:`MODEL_DIR`) and, in the  |
|                                 | repository only, their curves and evaluation runs         |

The package runs from a folder, never from a zip archive (Numba caches its kernels beside
the sources), so the data folder is a :class:`pathlib.Path` that NumPy, PyTorch and SB3 open
directly.  Imports only the standard library.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path


def _data_dir() -> Path:
    root = files("cotransport_env") / "data"
    if not isinstance(root, Path):
        raise ImportError(f"cotransport_env's data is at {root}, not in a folder: install the "
                          "package into a folder (pip install), not as a zip archive")
    return root


DATA_DIR = _data_dir()
CONFIG_DIR = DATA_DIR / "configs"
MODEL_DIR = DATA_DIR / "models"


def data_relative(path: str | Path) -> str | None:
    """``path`` relative to :data:`DATA_DIR` (``models/residual_stress.npz``), the same from a
    clone and from an installed wheel; None if it lies elsewhere."""
    try:
        return Path(path).resolve().relative_to(DATA_DIR.resolve()).as_posix()
    except ValueError:
        return None
