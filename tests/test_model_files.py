"""Model files that cannot run code (issue 19, items 4, 5, 9, 12): the shipped ``.npz`` policy
files equal their SB3 zips; a zip with a pickled payload is refused by every loader and the
payload never runs; normaliser statistics are arrays; bad files are named in one line."""

import base64
import io
import json
import re
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import cloudpickle

from baselines.model_file import (
    FORMAT,
    ModelBytes,
    ModelFileError,
    NumpyActor,
    policy_file_bytes,
    read_policy_file,
)
from baselines.residual import ResidualPolicy, load_actor_and_options, policy_actor
from cotransport_env.config import load_config
from cotransport_env.package_data import MODEL_DIR
from train import evaluate
from train.ars import run as ars_run
from train.common import UsageError
from train.evaluation import run as eval_run

MODELS = MODEL_DIR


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


@pytest.mark.parametrize("name", ["residual", "residual_hard", "residual_ppo_gated",
                                  "residual_ppo"])
def test_shipped_policy_files_equal_their_sb3_zips(name):
    """The ``.npz`` actor against SB3's own torch forward pass of the zip (an independent
    implementation), on random features; the records agree."""
    from stable_baselines3 import PPO

    model = PPO.load(MODELS / f"{name}.zip", device="cpu")
    torch_actor = policy_actor(model.policy)
    npz_actor, options = load_actor_and_options(MODELS / f"{name}.npz")
    x = np.random.default_rng(3).standard_normal((256, 54)).astype(np.float32) * 3
    np.testing.assert_allclose(npz_actor(x), torch_actor(x), atol=2e-5, rtol=1e-5)
    assert options == load_actor_and_options(MODELS / f"{name}.zip")[1]


def _entries(name="residual"):
    with np.load(MODELS / f"{name}.npz", allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _npz(tmp_path, entries):
    path = tmp_path / "m.npz"
    np.savez(path, **entries)
    return path


@pytest.mark.parametrize("change, match", [
    (lambda e: e | {"weight_0": e["weight_0"][:, :10]}, r"weight_0 \(4, 10\).*chain from 54"),
    (lambda e: e | {"weight_0": np.where(np.arange(54) == 7, np.nan, e["weight_0"])},
     r"weight_0 or bias_0 is not finite"),
    (lambda e: e | {"weight_0": np.zeros((3, 54), np.float32), "bias_0": np.zeros(3)},
     r"gives 3 actions; allowed: 4"),
    (lambda e: {k: v for k, v in e.items() if k != "bias_0"}, r"entries .*allowed: exactly"),
    (lambda e: e | {"format": np.array("something else")}, r"format 'something else'"),
    (lambda e: e | {"options": np.array("{not json")}, r"options is not JSON"),
    (lambda e: e | {"options": np.array('{"a": ' * 5000 + "1" + "}" * 5000)},
     r"options is not JSON of a record \(maximum recursion depth"),
    (lambda e: e | {"activation": np.array("sigmoid")}, r"activation 'sigmoid'"),
    (lambda e: e | {"weight_0": np.array([object()] * 4, dtype=object)},
     r"not a readable \.npz policy file"),
])
def test_a_damaged_policy_file_is_named(tmp_path, change, match):
    path = _npz(tmp_path, change(_entries()))
    with pytest.raises(ModelFileError, match=match) as err:
        load_actor_and_options(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_policy_file_round_trip_of_a_tanh_mlp():
    """Hand-computed forward pass of a two-layer tanh actor through write and read."""
    rng = np.random.default_rng(0)
    w0 = rng.standard_normal((8, 54)).astype(np.float32)
    b0 = rng.standard_normal(8).astype(np.float32)
    w1, b1 = rng.standard_normal((4, 8)).astype(np.float32), np.zeros(4, np.float32)
    data = policy_file_bytes(NumpyActor((w0, w1), (b0, b1)), {"name": "controller"})
    actor, record = read_policy_file(ModelBytes(Path("x.npz"), data))
    x = rng.standard_normal((5, 54)).astype(np.float32)
    np.testing.assert_allclose(actor(x), np.tanh(x @ w0.T + b0) @ w1.T + b1, rtol=1e-5, atol=1e-6)
    assert record == {"name": "controller"}
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        assert str(z["format"]) == FORMAT


def _pendulum_zip(path):
    import gymnasium as gym
    from stable_baselines3 import PPO

    PPO("MlpPolicy", gym.make("Pendulum-v1"), n_steps=64, device="cpu").save(path)
    return path


def _written(path, data):
    path.write_bytes(data)
    return path


@pytest.mark.parametrize("make, match", [
    (lambda d: _pendulum_zip(d / "pendulum.zip"),
     r"takes observations \(3,\) and gives actions \(1,\).*another task"),
    (lambda d: _written(d / "cut.zip", (MODELS / "residual.zip").read_bytes()[:4000]),
     r"not a zip archive \(truncated"),
    (lambda d: _written(d / "args.json", b'{"a": 1}'), r"not a zip archive"),
    (lambda d: d / "missing.zip", r"'[^']*missing\.zip': no such file"),
])
def test_unusable_model_files_give_one_line_naming_them(tmp_path, make, match):
    path = make(tmp_path)
    with pytest.raises(ModelFileError, match=match) as err:
        ResidualPolicy.load(path, load_config("paper_8quad"))
    assert "\n" not in str(err.value) and ".zip.zip" not in str(err.value)


def test_evaluation_records_the_hash_of_the_bytes_it_loaded(tmp_path):
    """The model file is replaced after it was loaded: the results still name what flew."""
    import hashlib

    model = shutil.copy(MODELS / "residual.npz", tmp_path / "m.npz")
    flown = hashlib.sha256(Path(model).read_bytes()).hexdigest()
    original = eval_run.make_policies

    def swap_after_loading(names, *args, **kwargs):
        out = original(names, *args, **kwargs)
        if "residual" in names:
            shutil.copy(MODELS / "residual_hard.npz", model)
        return out

    eval_run.make_policies = swap_after_loading
    try:
        evaluate.main(["--scenario", "paper_8quad", "--episodes", "1", "--steps", "3",
                       "--policy", "controller", "residual", "--model", str(model),
                       "--out", str(tmp_path / "out")])
    finally:
        eval_run.make_policies = original
    meta = json.loads((tmp_path / "out" / "results.json").read_text())
    assert meta["models"]["residual"]["sha256"] == flown


def _with_gain(record: dict, value: object) -> dict:
    return record | {"gains": record["gains"] | {"force_limit": value}}


BAD_GAINS = [(float("nan"), "nan"), (-50.0, "-50.0"), ("1e400", "'1e400'"),
             (float("inf"), "inf"), (-1e-9, "-1e-09"), (True, "True"), ([1.0], "[1.0]")]
"""Values of the clamp ``force_limit`` (0, integral action off, is allowed)."""


@pytest.mark.parametrize("value, shown", BAD_GAINS)
def test_every_gain_of_a_policy_file_is_checked(tmp_path, value, shown):
    """The weights were checked, the base's gains never: NaN, -50 or "1e400" (inf) loaded."""
    entries = _entries("residual_stress")
    record = _with_gain(json.loads(str(entries["options"])), value)
    path = _npz(tmp_path, entries | {"options": np.array(json.dumps(record))})
    with pytest.raises(ModelFileError, match=rf"{path}.*residual_base gains.force_limit = "
                                             rf"{re.escape(shown)}; allowed: a finite number >= 0"):
        load_actor_and_options(path)


@pytest.mark.parametrize("name", ["kip", "kiR", "kip_z"])
def test_a_zero_gain_is_refused_and_a_zero_clamp_is_not(name):
    from baselines.integral import IntegralGains

    with pytest.raises(ValueError, match=rf"{name} = 0.0; allowed: a finite number > 0"):
        IntegralGains(**{name: 0.0})
    assert IntegralGains(force_limit=0.0, torque_limit=0).torque_limit == 0.0


def test_every_gain_of_a_zip_is_checked(tmp_path):
    pytest.importorskip("stable_baselines3")
    with zipfile.ZipFile(MODELS / "residual_equilibrium.zip") as z:
        files = {n: z.read(n) for n in z.namelist()}
    data = json.loads(files["data"])
    data["residual_base"] = _with_gain(data["residual_base"], float("nan"))
    files["data"] = json.dumps(data).encode()
    path = tmp_path / "nan_gain.zip"
    with zipfile.ZipFile(path, "w") as z:
        for name, content in files.items():
            z.writestr(name, content)
    with pytest.raises(ModelFileError, match=r"nan_gain.zip.*gains.force_limit = nan"):
        load_actor_and_options(path)


@pytest.mark.parametrize("text, shown", [(".nan", "nan"), ("-50", "-50"), ("1.0e+400", "inf"),
                                         ("'1e400'", "'1e400'")])
def test_the_tuned_gains_yaml_has_the_same_ranges(tmp_path, text, shown):
    from cotransport_env.config import ConfigError
    from train.tune_integral import load_gains

    path = tmp_path / "gains.yaml"
    path.write_text("integral: {kip: 1.0, kiR: 14.0, torque_limit: 0.6, force_limit: "
                    f"{text}}}\n")
    with pytest.raises(ConfigError, match=rf"integral.force_limit = {re.escape(shown)}; "
                                          rf"allowed: a finite number >= 0"):
        load_gains(path)


def _zip_of(path: Path, files: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, content in files.items():
            z.writestr(name, content)
    return path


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


SHIPPED_ZIPS = sorted(p.relative_to(MODELS) for p in MODELS.rglob("*.zip"))


@pytest.mark.parametrize("name", SHIPPED_ZIPS, ids=str)
def test_a_zip_read_without_torch_is_what_sb3_loads(name):
    """Every shipped zip: the actor read from its arrays alone (``read_zip_actor``) is the
    one ``PPO.load`` builds, bit for bit, with the same record (issue 29 item 5)."""
    from baselines.model_file import actor_of_policy
    from baselines.sb3_zip import load_ppo
    from baselines.zip_actor import read_zip_actor

    model = ModelBytes.read(MODELS / name)
    fast, record = read_zip_actor(model)
    ppo = load_ppo(model, device="cpu")
    sb3 = actor_of_policy(ppo.policy)
    assert fast.activation == sb3.activation and len(fast.weights) == len(sb3.weights)
    for a, b in zip(fast.weights + fast.biases, sb3.weights + sb3.biases, strict=True):
        assert a.dtype == b.dtype == np.float32
        np.testing.assert_array_equal(a, b)
    assert record == getattr(ppo, "residual_base", None)


def test_a_tanh_mlp_zip_read_without_torch_acts_as_sb3_does(tmp_path):
    """A two-hidden-layer tanh actor saved by SB3 (zero-width layers nowhere, a bias on every
    layer): the arrays' forward pass against SB3's own deterministic ``predict``."""
    import gymnasium as gym
    from stable_baselines3 import PPO

    from baselines.zip_actor import read_zip_actor

    class Features(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, (54,), np.float32)
        action_space = gym.spaces.Box(-1e6, 1e6, (4,), np.float32)  # predict clips to it

        def reset(self, *, seed=None, options=None):
            return np.zeros(54, np.float32), {}

        def step(self, action):
            return np.zeros(54, np.float32), 0.0, True, False, {}

    ppo = PPO("MlpPolicy", Features(), n_steps=64, device="cpu", seed=1,
              policy_kwargs={"net_arch": {"pi": [16, 8], "vf": [8]}})
    ppo.save(tmp_path / "tanh.zip")
    actor, record = read_zip_actor(ModelBytes.read(tmp_path / "tanh.zip"))
    assert [w.shape for w in actor.weights] == [(16, 54), (8, 16), (4, 8)]
    assert actor.activation == "tanh" and record is None
    x = np.random.default_rng(0).standard_normal((32, 54)).astype(np.float32)
    want = np.stack([ppo.predict(row, deterministic=True)[0] for row in x])
    np.testing.assert_allclose(actor(x), want, rtol=1e-5, atol=1e-6)


def test_reading_a_zip_imports_neither_torch_nor_sb3():
    """Evaluating a zip cost 15-50 s more than its .npz: importing torch and SB3 for
    ``PPO.load`` (issue 29 item 5).  Read in a fresh interpreter, the actor needs neither."""
    import subprocess
    import sys

    code = ("import sys\nfrom baselines.residual import load_actor_and_options\n"
            f"load_actor_and_options({str(MODELS / 'residual_ppo.zip')!r})\n"
            "print(sorted(m for m in ('torch', 'stable_baselines3') if m in sys.modules))")
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=root, env={**__import__("os").environ,
                                                    "PYTHONPATH": str(root)})
    assert out.stdout.strip() == "[]"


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


def test_the_actor_of_a_state_dict_reads_the_actor_side_only():
    """By hand: the policy net's layers in order, then the action net; the critic's and
    ``log_std`` are not read, and a parameter that could feed the actor but is not one of
    those (a shared net) is refused, not dropped."""
    from baselines.zip_actor import actor_of_state_dict

    rng = np.random.default_rng(5)
    w0, w2 = rng.standard_normal((6, 54)), rng.standard_normal((3, 6))
    wa, ba = rng.standard_normal((4, 3)), rng.standard_normal(4)
    state = {"mlp_extractor.policy_net.2.weight": w2, "mlp_extractor.policy_net.0.weight": w0,
             "action_net.weight": wa, "action_net.bias": ba, "log_std": np.zeros(4),
             "mlp_extractor.value_net.0.weight": rng.standard_normal((5, 54)),
             "value_net.weight": rng.standard_normal((1, 5)), "critic_extra.weight": np.ones(1)}
    actor = actor_of_state_dict(state, "relu", "m")
    x = rng.standard_normal((7, 54)).astype(np.float32)
    want = np.maximum(np.maximum(x @ w0.T, 0) @ w2.T, 0) @ wa.T + ba
    np.testing.assert_allclose(actor(x), want, rtol=1e-4, atol=1e-5)
    with pytest.raises(ModelFileError, match=r"m: actor parameters \['mlp_extractor.shared_net"):
        actor_of_state_dict(state | {"mlp_extractor.shared_net.0.weight": w0}, "relu", "m")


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
