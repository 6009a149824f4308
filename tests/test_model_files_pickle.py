"""A model file that carries a pickled payload never runs it (issue 19, items 4 and 9): a zip
with a pickle in its ``data`` or its ``policy.pth`` is refused by every loader and the payload
never runs; normaliser statistics are arrays."""

import base64
import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import cloudpickle

from baselines.model_file import ModelFileError
from baselines.residual import ResidualPolicy, load_actor_and_options
from cotransport_env.config import load_config
from tests.model_files import MODELS, _zip_of
from train import evaluate
from train.ars import run as ars_run
from train.common import UsageError


class _Payload:
    """Unpickling this creates ``marker``: the stand-in for ``os.system``."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def _with_entry(src: Path, dst: Path, key: str, marker: Path, keep_readable: bool = False) -> Path:
    """A copy of the zip ``src`` whose ``data`` has a pickled payload under ``key`` (a new
    entry, or an existing serialized one with its readable fields kept)."""
    payload = base64.b64encode(cloudpickle.dumps(_Payload(marker))).decode()
    with zipfile.ZipFile(src) as z:
        files = {n: z.read(n) for n in z.namelist()}
    data = json.loads(files["data"])
    item = dict(data[key]) if keep_readable else {":type:": "<class 'object'>"}
    data[key] = item | {":serialized:": payload}
    files["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(dst, "w") as z:
        for name, content in files.items():
            z.writestr(name, content)
    return dst


@pytest.fixture
def evil(tmp_path):
    marker = tmp_path / "PWNED"
    return _with_entry(MODELS / "residual.zip", tmp_path / "evil.zip", "payload", marker), marker


def test_payload_fixture_runs_code_when_unpickled(tmp_path):
    """The payload is real: plain SB3 loading runs it (what every loader did before)."""
    from stable_baselines3 import PPO

    marker = tmp_path / "PWNED"
    path = _with_entry(MODELS / "residual.zip", tmp_path / "evil.zip", "payload", marker)
    PPO.load(path, device="cpu")
    assert marker.exists()


def test_residual_policy_load_refuses_an_unknown_pickled_entry(evil):
    path, marker = evil
    with pytest.raises(ModelFileError, match=r"pickled entry 'payload'.*refused"):
        ResidualPolicy.load(path, load_config("paper_8quad"))
    assert not marker.exists()


def test_a_payload_in_a_known_entry_is_never_unpickled(tmp_path):
    """An entry the loader knows (``lr_schedule``) with its readable fields intact but a
    payload as its pickle: rebuilt from the readable fields, the pickle is never touched."""
    marker = tmp_path / "PWNED"
    path = _with_entry(MODELS / "residual.zip", tmp_path / "m.zip", "lr_schedule", marker, True)
    actor, options = load_actor_and_options(path)
    assert not marker.exists()
    assert options == load_actor_and_options(MODELS / "residual.zip")[1]


def test_evaluate_extra_model_refuses_the_payload(evil, tmp_path, capsys):
    path, marker = evil
    status = evaluate.cli(["--scenario", "paper_8quad", "--episodes", "1", "--steps", "3",
                           "--policy", "controller", "--extra-model", f"evil={path}",
                           "--out", str(tmp_path / "out")])
    assert status == 2 and not marker.exists()
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pickled entry 'payload'" in err


def test_ars_init_refuses_the_payload(evil):
    path, marker = evil
    with pytest.raises(UsageError, match=r"--init: .*pickled entry 'payload'"):
        ars_run.initial_weights(str(path))
    assert not marker.exists()


def test_ppo_resume_refuses_a_payload_in_last_zip_and_a_pickled_normaliser(tmp_path):
    from train import ppo_residual

    run = tmp_path / "run"
    small = ["--config", "hard", "--mixture", "none", "--num-envs", "1", "--n-steps", "32",
             "--batch-size", "32", "--n-epochs", "1",
             "--eval-freq", "1000", "--eval-episodes", "1", "--eval-steps", "10",
             "--no-progress-bar", "--teacher", "none", "--saturation-gated",
             "--residual-scale", "0.1"]
    ppo_residual.main(["--total-timesteps", "40", "--run-dir", str(run)] + small)
    good = (run / "last.zip").read_bytes()
    marker = tmp_path / "PWNED"
    _with_entry(run / "last.zip", run / "last.zip", "payload", marker)
    with pytest.raises(UsageError, match=r"last\.zip is unreadable .*pickled entry 'payload'"):
        ppo_residual.main(["--resume", str(run), "--total-timesteps", "80"])
    assert not marker.exists()
    (run / "last.zip").write_bytes(good)
    obj = np.array([_Payload(marker)], dtype=object)  # np.save pickles object arrays
    stats = dict(np.load(run / "vecnormalize.npz"))
    np.savez(run / "vecnormalize.npz", **(stats | {"returns": obj}))
    with pytest.raises(UsageError, match=r"vecnormalize\.npz is unreadable"):
        ppo_residual.main(["--resume", str(run), "--total-timesteps", "80"])
    assert not marker.exists()
    np.savez(run / "vecnormalize.npz", **(stats | {"ret_var": -np.ones(())}))
    with pytest.raises(UsageError, match=r"vecnormalize\.npz: ret_var is negative"):
        ppo_residual.main(["--resume", str(run), "--total-timesteps", "80"])
    np.savez(run / "vecnormalize.npz", **stats)
    ppo_residual.main(["--resume", str(run), "--total-timesteps", "80"])
    assert json.loads((run / "state.json").read_text())["num_timesteps"] >= 80


def _with_policy_pickle(src: Path, dst: Path, payload: bytes) -> Path:
    """A copy of the zip ``src`` whose ``policy.pth`` has ``payload`` as its ``data.pkl``."""
    with zipfile.ZipFile(src) as z:
        files = {n: z.read(n) for n in z.namelist()}
    with zipfile.ZipFile(io.BytesIO(files["policy.pth"])) as pth:
        inner = {n: pth.read(n) for n in pth.namelist()}
    name = next(n for n in inner if n.endswith("data.pkl"))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as pth:
        for n, content in (inner | {name: payload}).items():
            pth.writestr(n, content)
    return _zip_of(dst, files | {"policy.pth": buf.getvalue()})


def test_a_payload_in_the_policy_weights_never_runs(tmp_path):
    """The tensors are unpickled by an unpickler that resolves no global but the rebuild of a
    tensor: a payload in ``policy.pth`` is refused, in one line naming the file."""
    import pickle

    marker = tmp_path / "PWNED"
    path = _with_policy_pickle(MODELS / "residual.zip", tmp_path / "evil_pth.zip",
                               pickle.dumps({"action_net.weight": _Payload(marker)}))
    with pytest.raises(ModelFileError, match=r"evil_pth.zip.*policy.pth is not a readable "
                                             r"state dict .*global pathlib.*refused") as err:
        load_actor_and_options(path)
    assert not marker.exists() and "\n" not in str(err.value)
