"""The residual scale a model was trained at, recorded in its file (``residual_scale`` in the
``residual_base`` record, ``baselines.residual``): a file written at 0.3 flies 0.3 through
every loader (``ResidualPolicy.load``, ``train/evaluate.py --extra-model``, the zip and its
``.npz``, the PPO validation flights) in a scenario at the default 0.1; files without it (every
shipped one but the default PPO run's) fly the scenario's, as before; a bad recorded scale is
refused by name."""

import json

import numpy as np
import pytest

from baselines.model_file import FEATURE_DIM, ModelFileError, NumpyActor, policy_file_bytes
from baselines.residual import (
    DEFAULT_RESIDUAL_SCALE,
    ResidualPolicy,
    base_record,
    load_actor_and_options,
    policy_actor,
    policy_options,
    scale_from_record,
)
from baselines.zip_actor import read_actor_and_record
from cotransport_env.config import load_config
from cotransport_env.package_data import MODEL_DIR as MODELS
from tests.shipped import controller_stream, tiny_ppo

SCALE = 0.3  # three times the default: S3U's (cotransport_env/data/models/README.md)


def _actor(seed=0, hidden=16):
    rng = np.random.default_rng(seed)
    w0 = rng.normal(0, 1 / np.sqrt(FEATURE_DIM), (hidden, FEATURE_DIM)).astype(np.float32)
    w1 = rng.normal(0, 1e3, (4, hidden)).astype(np.float32)  # |a| past 1 on small errors
    return NumpyActor((w0, w1), (np.zeros(hidden, np.float32), np.zeros(4, np.float32)), "tanh")


def _thrusts(policy, stream):
    policy.reset()
    return np.stack([policy.thrusts_and_fallback(obs)[0] for obs in stream])


def _fly_like(policy, actor, cfg, stream, options=None, atol=0.0):
    """``policy`` gives the thrusts of ``actor`` at SCALE and not those at the default
    (``atol``: for a torch ``actor``, whose float32 sums round apart from NumPy's)."""
    options = options or {}
    got = _thrusts(policy, stream)
    np.testing.assert_allclose(got, _thrusts(ResidualPolicy(actor, cfg, SCALE, **options),
                                             stream), rtol=0, atol=atol)
    assert np.abs(got - _thrusts(ResidualPolicy(actor, cfg, **options), stream)).max() > 1e-3


def test_the_scale_is_recorded_only_off_the_default():
    assert DEFAULT_RESIDUAL_SCALE == load_config("paper_8quad").env.residual_scale == 0.1
    assert base_record(None, "own", residual_scale=DEFAULT_RESIDUAL_SCALE) == \
        base_record(None, "own", residual_scale=None) == base_record(None, "own")
    record = base_record(None, "gated", team_scaled=True, residual_scale=SCALE)
    assert record == {"name": "controller", "features": "gated", "team_scaled": True,
                      "residual_scale": SCALE}
    assert policy_options(record)["residual_scale"] == SCALE
    assert "residual_scale" not in policy_options(base_record(None))


def test_a_file_at_0_3_flies_0_3_through_load_and_evaluate(tmp_path):
    """In a scenario at the default 0.1, ``ResidualPolicy.load`` and ``--extra-model`` of an
    ``.npz`` recorded at 0.3 fly the actor's thrusts at 0.3, thrust for thrust; without the
    record they would fly 0.1, which the test tells apart."""
    from train.evaluation.options import parse_args
    from train.evaluation.run import policy_factories

    cfg = load_config("paper_8quad")
    actor, path = _actor(1), tmp_path / "s.npz"
    path.write_bytes(policy_file_bytes(actor, base_record(None, "own", residual_scale=SCALE)))
    stream = controller_stream(cfg, 12, 2, seed=4)
    loaded = ResidualPolicy.load(path, cfg)
    assert loaded.scale == SCALE
    _fly_like(loaded, actor, cfg, stream)
    args = parse_args(["--scenario", "paper_8quad", "--policy", "controller",
                       "--extra-model", f"s={path}"])
    _fly_like(policy_factories(args)["s"](cfg), actor, cfg, stream)
    assert ResidualPolicy.load(path, cfg, residual_scale=SCALE).scale == SCALE


def test_an_explicit_scale_that_disagrees_with_the_record_is_refused(tmp_path):
    cfg = load_config("paper_8quad")
    path = tmp_path / "s.npz"
    path.write_bytes(policy_file_bytes(_actor(), base_record(None, "own", residual_scale=SCALE)))
    with pytest.raises(ValueError, match=r"residual_scale 0.1 disagrees with the "
                                         r"residual_scale 0.3 that model"):
        ResidualPolicy.load(path, cfg, residual_scale=0.1)
    plain = tmp_path / "p.npz"
    plain.write_bytes(policy_file_bytes(_actor(), base_record(None, "own")))
    assert ResidualPolicy.load(plain, cfg, residual_scale=0.2).scale == 0.2


@pytest.mark.parametrize("value", [-0.1, float("nan"), float("inf"), "0.3", True, None, [0.3]])
def test_a_bad_recorded_scale_is_refused_naming_the_field(tmp_path, value):
    record = {"name": "controller", "residual_scale": value}
    with pytest.raises(ValueError, match=r"residual_base residual_scale .*; allowed: a finite "
                                         r"number >= 0"):
        scale_from_record(record)
    path = tmp_path / "bad.npz"
    path.write_bytes(policy_file_bytes(_actor(), record))
    with pytest.raises(ModelFileError, match=r"bad.npz.*residual_base residual_scale"):
        ResidualPolicy.load(path, load_config("paper_8quad"))


RECORDED = {"residual_teacher.npz": SCALE, "residual_teacher.zip": SCALE}
"""The shipped files trained off the default scale: the default PPO run's (session 13's s1)."""


def test_every_shipped_file_flies_its_recorded_scale_or_the_scenarios():
    """The shipped files are read as before: those without a scale in their options fly the
    scenario's (here 0.1 and an override 0.2), and their records are what ``base_record``
    writes today for their options at the default scale (a file written now at 0.1 is the same
    file); those of :data:`RECORDED` fly their own scale in both scenarios."""
    files = sorted(p for p in MODELS.iterdir() if p.suffix in (".npz", ".zip"))
    assert len(files) >= 10 and set(RECORDED) <= {p.name for p in files}
    plain, wider = load_config("paper_8quad"), load_config("paper_8quad", residual_scale=0.2)
    from baselines.model_file import ModelBytes

    for path in files:
        record = read_actor_and_record(ModelBytes.read(path))[1]
        options = load_actor_and_options(path)[1]
        scale = options.pop("residual_scale", None)
        assert scale == RECORDED.get(path.name), path.name
        if record is not None:
            rest = {k: v for k, v in options.items() if k not in ("base", "features")}
            assert base_record(options["base"], options["features"], **rest,
                               residual_scale=scale or DEFAULT_RESIDUAL_SCALE) == record, path.name
        assert ResidualPolicy.load(path, plain).scale == (scale or 0.1)
        assert ResidualPolicy.load(path, wider).scale == (scale or 0.2)


def test_a_model_trained_at_0_3_records_it_in_its_zip_npz_and_resume(tmp_path):
    """``--residual-scale 0.3``: the scenario, the model's zip (read without torch, and by
    ``load_ppo`` for a resume) and its ``.npz`` all carry 0.3, the validation flights fly it,
    and ``ResidualPolicy.load`` of the zip in a 0.1 scenario gives the torch actor's thrusts
    at 0.3."""
    from baselines.model_file import ModelBytes
    from baselines.sb3_zip import load_ppo
    from train.ppo.callbacks import Flights

    args, cfg, model, zip_path, npz_path = tiny_ppo(
        tmp_path, "--base", "controller", "--features", "own", "--teacher", "none",
        "--residual-scale", str(SCALE))
    assert cfg.env.residual_scale == SCALE
    for path in (zip_path, npz_path):
        assert load_actor_and_options(path)[1]["residual_scale"] == SCALE
    assert load_ppo(ModelBytes.read(zip_path), device="cpu").residual_base["residual_scale"] \
        == SCALE
    assert Flights(args, cfg).options["residual_scale"] == SCALE
    options = {k: v for k, v in load_actor_and_options(zip_path)[1].items()
               if k != "residual_scale"}
    plain = load_config("paper_robust", action_mode="residual")
    stream = controller_stream(plain, 10, 1, seed=2)
    _fly_like(ResidualPolicy.load(zip_path, plain), policy_actor(model.policy), plain, stream,
              options, atol=1e-6)


def test_both_ways_of_giving_the_scale_at_once_and_bad_values_are_refused():
    from train.common import UsageError
    from train.ppo import options as ppo_options

    for argv, match in ((["--residual-scale", "-0.1"], r"--residual-scale.*finite number >= 0"),
                        (["--residual-scale", "nan"], r"--residual-scale.*finite number >= 0"),
                        (["--residual-scale", "0.3", "--override", "env.residual_scale=0.3"],
                         r"--residual-scale.*--override env.residual_scale"),
                        (["--residual-scale", "0.3", "--override", "residual_scale=0.2"],
                         r"--residual-scale"),
                        (["--override", "env.residual_scale=0.2"],  # the default is given
                         r"--residual-scale.*its default is 0.3")):
        with pytest.raises(UsageError, match=match):
            ppo_options.check_args(ppo_options.parse_args(argv))
    assert ppo_options.parse_args([]).residual_scale == 0.3
    ppo_options.check_args(ppo_options.parse_args(["--residual-scale", "0.1"]))


def test_a_default_run_records_its_scale_and_resume_keeps_it(tmp_path):
    """The default ``--residual-scale`` (0.3; S3U was trained with ``--override
    env.residual_scale=0.3``, which is the same scenario) end to end: ``base.json`` and the
    run's files record 0.3, and a resume with another ``--residual-scale`` is refused."""
    from train import ppo_residual
    from train.common import UsageError

    run = tmp_path / "run"
    ppo_residual.main(["--mixture", "none", "--num-envs", "1", "--n-steps", "16",
                       "--batch-size", "64", "--n-epochs", "1", "--eval-episodes", "1",
                       "--confirm-episodes", "2", "--eval-steps", "10", "--critic-warmup", "0",
                       "--teacher", "none", "--no-progress-bar",
                       "--total-timesteps", "128", "--run-dir", str(run)])
    assert json.loads((run / "base.json").read_text())["residual_scale"] == SCALE
    for name in ("best.npz", "best.zip", "last.zip", "start.npz"):
        assert load_actor_and_options(run / name)[1]["residual_scale"] == SCALE, name
    with pytest.raises(UsageError, match="--residual-scale 0.2 does not match"):
        ppo_residual.main(["--resume", str(run), "--residual-scale", "0.2"])


def test_an_init_file_must_be_at_the_runs_scale(tmp_path):
    """``--init``: a linear residual recorded at 0.3 starts a run at 0.3 and is refused by a run
    at the default (and a file at the default by a run at 0.3)."""
    from train.common import UsageError
    from train.ppo import model as ppo_model
    from train.ppo import options as ppo_options
    from train.ppo import run as ppo_run

    w = np.random.default_rng(5).normal(0, 0.1, (4, FEATURE_DIM)).astype(np.float32)
    linear = NumpyActor((w,), (np.zeros(4, np.float32),))
    args = ppo_options.parse_args(["--init", str(tmp_path / "w.npz"), "--base", "integral_tuned"])
    base = ppo_run.base_gains(args.base)
    rest = ppo_model.switches(args)
    for scale, other in ((SCALE, None), (None, SCALE)):
        (tmp_path / "w.npz").write_bytes(policy_file_bytes(
            linear, base_record(base, args.features, **rest, residual_scale=scale)))
        np.testing.assert_array_equal(ppo_model.linear_init(args, base, scale), w)
        with pytest.raises(UsageError, match="--residual-scale"):
            ppo_model.linear_init(args, base, other)


def test_an_ars_run_with_an_override_records_its_scale(tmp_path):
    """``train/ars_residual.py --override env.residual_scale=0.3``: its zip and ``.npz`` record
    0.3 (its episodes flew the mixture's copies at 0.3)."""
    from train import ars_residual

    run = ars_residual.main(["--iterations", "1", "--directions", "2", "--top", "1",
                             "--scenarios", "1", "--episodes", "1", "--validate-every", "1",
                             "--validation-episodes", "1", "--steps", "20", "--override",
                             f"env.residual_scale={SCALE}", "--run-dir", str(tmp_path / "a")])
    for name in ("best.zip", "best.npz", "last.zip", "last.npz"):
        assert load_actor_and_options(run / name)[1]["residual_scale"] == SCALE, name
