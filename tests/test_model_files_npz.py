"""The ``.npz`` policy files (issue 19, items 5 and 12): the shipped ones equal their SB3 zips,
a damaged or unusable model file is named in one line, every gain a file carries is checked
with the ranges of its YAML twin, and an evaluation records the hash of the bytes it flew."""

import io
import json
import re
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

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
from tests.model_files import MODELS, _entries, _written
from train import evaluate
from train.evaluation import run as eval_run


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
