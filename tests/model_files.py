"""Model files for the tests of ``test_model_files_*.py``: the shipped files' folder, the
arrays of a shipped ``.npz``, and files and zips written from bytes."""

import zipfile
from pathlib import Path

import numpy as np

from cotransport_env.package_data import MODEL_DIR

MODELS = MODEL_DIR


def _entries(name="residual"):
    with np.load(MODELS / f"{name}.npz", allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _written(path, data):
    path.write_bytes(data)
    return path


def _zip_of(path: Path, files: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, content in files.items():
            z.writestr(name, content)
    return path
