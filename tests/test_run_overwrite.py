"""``--overwrite`` deletes only what a run of ours wrote (issue 31, items 2 and 17): a folder
without our marker is refused, a symlinked run folder is never followed, the refusal lists
exactly what ``--overwrite`` deletes, and a resume removes only our own temporaries."""

import os
import re
from pathlib import Path

import pytest

from train import ars_residual
from train.common import UsageError
from train.runs import folder as run_folder


def _tree(folder: Path) -> dict[str, bytes | None]:
    """Relative path -> contents (None for a folder), links not followed."""
    out = {}
    for root, dirs, files in os.walk(folder):
        for name in dirs:
            out[str(Path(root, name).relative_to(folder))] = None
        for name in files:
            out[str(Path(root, name).relative_to(folder))] = Path(root, name).read_bytes()
    return out


def _users_folder(folder: Path) -> Path:
    """A user's folder whose names look like a run's (the issue's case)."""
    (folder / "tb").mkdir(parents=True)
    (folder / "state.json").write_text('{"mine": 1}')
    (folder / "curve.csv").write_text("my,own,data\n")
    (folder / "tb" / "events.mine").write_text("my tensorboard")
    (folder / ".backup.tmp").write_text("my backup")
    return folder


@pytest.fixture(autouse=True)
def _release():
    yield
    run_folder.release_run_locks()


def test_a_symlinked_run_folder_is_never_followed(tmp_path):
    mine = _users_folder(tmp_path / "mine")
    before = _tree(mine)
    link = tmp_path / "run"
    link.symlink_to(mine)
    for extra in ([], ["--overwrite"]):
        with pytest.raises(UsageError, match=rf"--run-dir {link} is a symbolic link to {mine}"):
            ars_residual.main(["--run-dir", str(link), "--iterations", "1"] + extra)
    with pytest.raises(UsageError, match="is a symbolic link"):
        ars_residual.main(["--resume", str(link)])
    assert _tree(mine) == before


def test_overwrite_deletes_nothing_in_a_folder_no_run_of_ours_made(tmp_path):
    mine = _users_folder(tmp_path / "mine")
    before = _tree(mine)
    with pytest.raises(UsageError, match=r"no run of ours made it .* --overwrite deletes nothing"):
        ars_residual.main(["--run-dir", str(mine), "--iterations", "1", "--overwrite"])
    assert _tree(mine) == before


def _marked_run(run: Path) -> Path:
    """A run folder of ours, after a run and with the user's files added to it."""
    run_folder.lock_run_dir(run)
    run_folder.clear_run_dir(run, overwrite=False)
    (run / "tb" / "PPO_1").mkdir(parents=True)
    for name in ("state.json", "curve.csv", "last.zip", "tb/events.out.tfevents.1.host",
                 "tb/PPO_1/events.out.tfevents.2.host", ".last.zip.x1y2.tmp"):
        (run / name).write_text("ours")
    (run / "tb" / "mine").mkdir()
    for name in ("tb/events.mine", "tb/mine/notes.txt", ".backup.tmp", "notes.txt"):
        (run / name).write_text("the user's")
    (tmp_path_target := run.parent / "elsewhere").mkdir()
    (tmp_path_target / "keep.txt").write_text("not in the run folder")
    (run / "best.zip").symlink_to(tmp_path_target / "keep.txt")
    return run


def test_the_refusal_lists_exactly_what_overwrite_deletes(tmp_path):
    run = _marked_run(tmp_path / "run")
    with pytest.raises(UsageError, match="already exists and is not empty") as refusal:
        run_folder.clear_run_dir(run, overwrite=False)
    listed = re.search(r"--overwrite would delete: (.*?)(; and keep: |$)", str(refusal.value))
    listed = {name.rstrip("/") for name in listed.group(1).split(", ")}
    before = _tree(run)
    run_folder.clear_run_dir(run, overwrite=True)
    after = _tree(run)
    deleted = set(before) - set(after) - {"best.zip"}  # a link: os.walk lists no target
    assert deleted | {"best.zip"} == listed
    assert listed == {"state.json", "curve.csv", "last.zip", "best.zip",
                      "tb/events.out.tfevents.1.host", "tb/PPO_1/events.out.tfevents.2.host",
                      "tb/PPO_1", ".last.zip.x1y2.tmp"}
    assert not (run / "best.zip").is_symlink()
    assert (tmp_path / "elsewhere" / "keep.txt").read_text() == "not in the run folder"
    for name in ("tb/events.mine", "tb/mine/notes.txt", ".backup.tmp", "notes.txt"):
        assert after[name] == b"the user's"
    assert (run / run_folder.RUN_MARKER).is_file()  # still ours, for the next --overwrite


def test_a_resume_removes_only_our_own_temporaries(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / ".last.zip.k9x2.tmp").write_text("half a checkpoint")
    (run / ".backup.tmp").write_text("the user's")
    assert run_folder.remove_stale_temporaries(run) == [run / ".last.zip.k9x2.tmp"]
    assert sorted(p.name for p in run.iterdir()) == [".backup.tmp"]


def test_a_run_folder_that_cannot_be_written_is_one_line(tmp_path, monkeypatch, capsys):
    """A read-only --run-dir once ended in ``OSError: [Errno 30]`` from ``lock_run_dir``."""
    import errno

    from train.common import cli

    (tmp_path / "a_file").write_text("")
    below_a_file = tmp_path / "a_file" / "run"
    read_only = tmp_path / "ro" / "run"

    def refuse(path, flags, mode=0o777):
        raise OSError(errno.EROFS, "Read-only file system", path)

    for run, why in ((below_a_file, "Not a directory"), (read_only, "Read-only file system")):
        if run is read_only:
            monkeypatch.setattr(run_folder.os, "open", refuse)
        with pytest.raises(SystemExit) as stop:
            cli(lambda run=run: ars_residual.main(["--run-dir", str(run), "--iterations", "1"]),
                "ars_residual.py")
        assert stop.value.code == 2
        assert capsys.readouterr().err.splitlines() == [
            f"ars_residual.py: error: --run-dir {run} cannot be written ({why}); allowed: a "
            f"folder this user can write to"]


def test_overwrite_never_deletes_through_a_linked_tensorboard_subfolder(tmp_path):
    """``tb/<run>`` a link to the user's own TensorBoard folder: the event files seen through
    it are not ours, and neither the link's target nor its files are touched."""
    run = tmp_path / "run"
    run_folder.lock_run_dir(run)
    run_folder.clear_run_dir(run, overwrite=False)
    (run / "tb").mkdir()
    (run / "tb" / "events.out.tfevents.1.host").write_text("ours")
    theirs = tmp_path / "their_logs"
    theirs.mkdir()
    (theirs / "events.out.tfevents.9.host").write_text("the user's")
    (run / "tb" / "PPO_1").symlink_to(theirs, target_is_directory=True)
    assert run / "tb" / "PPO_1" / "events.out.tfevents.9.host" not in run_folder.overwritten(run)
    run_folder.clear_run_dir(run, overwrite=True)
    assert (theirs / "events.out.tfevents.9.host").read_text() == "the user's"
    assert not (run / "tb" / "events.out.tfevents.1.host").exists()
    assert (run / "tb" / "PPO_1").is_symlink()
