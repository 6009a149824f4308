"""Model files are bounded before they are read (issue 19; STYLE 26): the sizes an archive's
entries declare, their sum, an array header's shape and a zip's ``data`` entry are checked
before anything is expanded, and a file at exactly the bound loads."""

import io
import zipfile

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines.model_file import ModelFileError
from baselines.residual import load_actor_and_options
from tests.model_files import MODELS, _entries, _written, _zip_of


def test_an_archive_is_bounded_before_it_is_expanded(tmp_path, monkeypatch):
    """A 0.88 MB .npz declaring a (4, 56 623 104) array took 2 GB and 61 s before its shape
    was refused: the declared sizes are checked first (the limit lowered here, so that the
    test builds a small file)."""
    from baselines import model_file

    monkeypatch.setattr(model_file, "MAX_MODEL_BYTES", 2**20)
    entries = _entries() | {"weight_0": np.zeros((4, 2**18), np.float32)}  # 4 MiB
    path = tmp_path / "bomb.npz"
    np.savez_compressed(path, **entries)
    assert path.stat().st_size < 2**16
    monkeypatch.setattr(np, "load", lambda *a, **k: pytest.fail("read before it was bounded"))
    with pytest.raises(ModelFileError, match=r"bomb.npz.*expand to \d+ bytes \(weight_0.npy: "
                                             r"4194432\); allowed: at most 1048576"):
        load_actor_and_options(path)
    big = _written(tmp_path / "big.npz", b"\0" * (2**20 + 1))
    with pytest.raises(ModelFileError, match=r"big.npz'?: 1048577 bytes; allowed: at most"):
        load_actor_and_options(big)


def test_an_archive_bomb_spread_over_many_entries_is_bounded_by_their_sum(tmp_path,
                                                                         monkeypatch):
    """Five entries of 0.3 MiB each stay below the (lowered) 1 MiB bound one by one; together
    they expand to 1.5 MiB, and that sum is what is refused, before anything is read."""
    from baselines import model_file

    monkeypatch.setattr(model_file, "MAX_MODEL_BYTES", 2**20)
    files = {f"{k}.npy": _npy(v) for k, v in _entries().items()}
    files |= {f"pad_{i}.npy": _npy(np.zeros(300 * 2**10, np.uint8)) for i in range(5)}
    path = _zip_of(tmp_path / "spread.npz", files)
    total = sum(len(b) for b in files.values())
    assert total > 2**20 > max(len(b) for b in files.values())
    monkeypatch.setattr(np, "load", lambda *a, **k: pytest.fail("read before it was bounded"))
    with pytest.raises(ModelFileError, match=rf"spread.npz.*expand to {total} bytes"):
        load_actor_and_options(path)


def _npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array)
    return buf.getvalue()


def test_an_array_header_that_declares_more_than_its_entry_holds_is_named(tmp_path):
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f4", "fortran_order": False,
                                                  "shape": (4, 10**9)})
    files = {f"{k}.npy": _npy(v) for k, v in _entries().items()}
    files["weight_0.npy"] = header.getvalue() + b"\0" * 64
    path = _zip_of(tmp_path / "liar.npz", files)
    with pytest.raises(ModelFileError, match=r"liar.npz.*entry 'weight_0.npy' declares shape "
                                             r"\(4, 1000000000\) \(float32, 16000000000 bytes\) "
                                             r"but holds \d+ bytes"):
        load_actor_and_options(path)


def test_a_zip_data_entry_is_bounded_before_it_is_read(tmp_path):
    """A 0.5 MB zip whose ``data`` was 500 MB of spaces was read in full, then refused for
    the wrong reason; here 5 MiB of spaces before valid JSON, which loaded."""
    from baselines.model_file import MAX_DATA_BYTES

    with zipfile.ZipFile(MODELS / "residual.zip") as z:
        files = {n: z.read(n) for n in z.namelist()}
    files["data"] = b" " * (MAX_DATA_BYTES + 1) + files["data"]
    path = _zip_of(tmp_path / "spaces.zip", files)
    assert path.stat().st_size < 2**20
    with pytest.raises(ModelFileError, match=rf"spaces.zip.*'data' entry is "
                                             rf"{len(files['data'])} bytes; allowed: at most "
                                             rf"{MAX_DATA_BYTES}"):
        load_actor_and_options(path)


def test_a_zip_data_entry_of_exactly_the_bound_loads(tmp_path):
    """At most :data:`MAX_DATA_BYTES`, the bound included: the same file with its ``data``
    entry padded to exactly that many bytes loads as the original does."""
    from baselines.model_file import MAX_DATA_BYTES

    with zipfile.ZipFile(MODELS / "residual.zip") as z:
        files = {n: z.read(n) for n in z.namelist()}
    original = load_actor_and_options(MODELS / "residual.zip")[0]
    files["data"] = b" " * (MAX_DATA_BYTES - len(files["data"])) + files["data"]
    assert len(files["data"]) == MAX_DATA_BYTES
    actor = load_actor_and_options(_zip_of(tmp_path / "padded.zip", files))[0]
    for a, b in zip(actor.weights, original.weights, strict=True):
        np.testing.assert_array_equal(a, b)
