"""No half-written result (issue 19, items 3 and 16): on a full disk every writer leaves the
previous file as it was, no temporary behind, and the command ends in one line naming the
file.  The disk fills at ``fsync``, where a real ENOSPC surfaces for buffered writes."""

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cotransport_env import files
from cotransport_env.files import WriteError, atomic_write, text_file, write_json, write_text

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def full_disk(monkeypatch):
    def fsync(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(files.os, "fsync", fsync)


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_atomic_write_on_a_full_disk_keeps_the_previous_file(tmp_path, full_disk):
    path = tmp_path / "results.json"
    path.write_text('{"valid": true}')
    with pytest.raises(WriteError) as err:
        write_json(path, {"x": list(range(10_000))})
    assert json.loads(path.read_text()) == {"valid": True}
    assert _leftovers(tmp_path) == []
    message = str(err.value)
    assert str(path) in message and "No space left" in message and "\n" not in message
    assert err.value.errno == errno.ENOSPC


def test_a_failing_writer_leaves_nothing(tmp_path):
    path = tmp_path / "t.csv"
    with pytest.raises(RuntimeError):
        with text_file(path) as f:
            f.write("half,")
            raise RuntimeError("stop")
    assert not path.exists() and _leftovers(tmp_path) == []
    with pytest.raises(RuntimeError):
        atomic_write(path, lambda f: (f.write(b"x"), (_ for _ in ()).throw(RuntimeError())))
    assert not path.exists() and _leftovers(tmp_path) == []
    write_text(path, "a,b\n")
    assert path.read_text() == "a,b\n" and os.stat(path).st_mode & 0o777 == 0o644


def test_evaluate_on_a_full_disk_keeps_previous_results(tmp_path, full_disk, capsys):
    from train import evaluate

    out = tmp_path / "out"
    out.mkdir()
    for name in ("results.json", "table.txt", "comparisons.csv"):
        (out / name).write_text(f"previous {name}")
    status = evaluate.cli(["--scenario", "paper_8quad", "--episodes", "1", "--steps", "3",
                           "--policy", "controller", "--no-plots", "--no-progress-bar",
                           "--out", str(out), "--overwrite"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1
    assert err[0].startswith("evaluate.py: error: could not write ") and str(out) in err[0]
    for name in ("results.json", "table.txt", "comparisons.csv"):
        assert (out / name).read_text() == f"previous {name}"
    assert _leftovers(out) == []


def test_readme_table_update_on_a_full_disk_keeps_the_readme(tmp_path, full_disk):
    from train import readme_table

    readme = tmp_path / "README.md"
    text = f"# x\n{readme_table.START}\nold table\n{readme_table.END}\ntail\n"
    readme.write_text(text)
    with pytest.raises(WriteError, match="README.md"):
        readme_table.update(readme, "new table")
    assert readme.read_text() == text and _leftovers(tmp_path) == []


def test_benchmark_results_on_a_full_disk(tmp_path, full_disk, monkeypatch):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import common as bench_common
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    monkeypatch.setattr(bench_common, "RESULTS", tmp_path)
    (tmp_path / "speed.json").write_text('{"previous": 1}')
    with pytest.raises(WriteError, match="speed.json"):
        bench_common.write_result("speed", {"rows": [1, 2]})
    assert json.loads((tmp_path / "speed.json").read_text()) == {"previous": 1}


def test_training_on_a_full_disk_ends_in_one_line(tmp_path):
    """A real ARS run whose disk fills at its first checkpoint: exit 2, one line naming the
    file (item 16), not a traceback."""
    probe = (
        "import errno, sys\n"
        "from cotransport_env import files\n"
        "def fsync(fd):\n"
        "    raise OSError(errno.ENOSPC, 'No space left on device')\n"
        "files.os.fsync = fsync\n"
        "from train import ars_residual\n"
        "from train.common import cli\n"
        f"sys.argv = ['ars_residual.py', '--run-dir', {str(tmp_path / 'run')!r},"
        " '--iterations', '1']\n"
        "cli(ars_residual.main, 'ars_residual.py')\n")
    r = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and lines[0].startswith("ars_residual.py: error: could not write ")
    # the first file a run writes: the marker of its folder (train/runs/folder.py)
    assert ".cotransport_env-run" in lines[0] and "No space left on device" in lines[0]


def test_figures_are_written_atomically(tmp_path, full_disk):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot(np.arange(3))
    path = tmp_path / "f.png"
    path.write_bytes(b"previous")
    with pytest.raises(WriteError):
        files.save_figure(fig, path, dpi=50)
    plt.close(fig)
    assert path.read_bytes() == b"previous"


def test_a_shipped_file_has_one_name_however_its_path_is_written(tmp_path, monkeypatch):
    """``package_data.data_relative``: the shipped model named from its absolute path, from a
    path relative to the working folder and through a link is ``models/<name>``; a file
    elsewhere has no such name."""
    from cotransport_env.package_data import DATA_DIR, MODEL_DIR, data_relative

    model = MODEL_DIR / "residual_stress.npz"
    assert data_relative(model) == "models/residual_stress.npz"
    monkeypatch.chdir(DATA_DIR)
    assert data_relative(Path("models") / "residual_stress.npz") == "models/residual_stress.npz"
    link = tmp_path / "link.npz"
    link.symlink_to(model)
    assert data_relative(link) == "models/residual_stress.npz"
    assert data_relative(tmp_path / "other.npz") is None
