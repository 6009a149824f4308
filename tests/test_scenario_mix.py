"""The training layers of train/runs/scenario_mix.py against the environment's own paths, and the
residual-on-a-base record that ResidualPolicy.load reads back."""

import sys
from pathlib import Path

import numpy as np
import pytest

from baselines.features import OwnErrorFeatures
from baselines.integral import IntegralGains, IntegralWrenchController
from baselines.residual import FEATURE_DIM, ResidualPolicy, base_from_record, base_record
from cotransport_env.config import ConfigError, load_config
from cotransport_env.control.distributed import DistributedWrenchController

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
pytest.importorskip("stable_baselines3")

from train.runs.scenario_mix import (
    base_residual_vec_env,
    load_mixture,
    make_mixture_vec_env,
    parse_mixture,
)


def test_base_record_round_trip_and_errors():
    g = IntegralGains(kip=1.0, kiR=14.0, force_limit=1.0, torque_limit=0.6)
    assert base_from_record(base_record(g)) == g
    assert base_from_record(base_record(None)) is None
    assert base_from_record(None) is None  # zips from before the record: the controller
    with pytest.raises(ValueError, match="allowed: .*'name': 'integral'"):
        base_from_record({"name": "integral", "gains": {"kip": 1.0}})
    from baselines.residual import policy_options

    off = {"team_scaled": False, "margin_clipped": False, "saturation_gated": False,
           "saturation_scheduled": False}
    assert policy_options(base_record(g, "gated", team_scaled=True)) == \
        {"base": g, "features": "gated"} | off | {"team_scaled": True}
    assert policy_options(base_record(g, margin_clipped=True)) == \
        {"base": g, "features": "own"} | off | {"margin_clipped": True}
    assert policy_options(base_record(g, saturation_gated=True)) == \
        {"base": g, "features": "own"} | off | {"saturation_gated": True}
    assert policy_options(None) == {"base": None, "features": "own"} | off
    with pytest.raises(ValueError, match="margin_clipped 1; allowed: true or false"):
        policy_options({"name": "controller", "margin_clipped": 1})
    with pytest.raises(ValueError, match="team_scaled 'yes'; allowed: true or false"):
        policy_options({"name": "controller", "team_scaled": "yes"})


def test_observer_base_record_round_trip_and_errors():
    """An observer base (``--base observer``) records its integral gains and its observer's
    and reads them back; a record with a field missing, an unknown field, a non-boolean
    ``integral_seen`` or a bad value is refused with the field named."""
    from baselines.observer import ObserverBase, ObserverGains
    from baselines.residual import policy_options

    g = ObserverBase(IntegralGains(kip=1.0, kiR=14.0, force_limit=1.0, torque_limit=0.6),
                     ObserverGains(cutoff_hz=3.0, leak=0.5, integral_seen=False))
    record = base_record(g, "equilibrium", team_scaled=True)
    assert record["name"] == "observer" and record["observer"]["cutoff_hz"] == 3.0
    assert base_from_record(record) == g
    assert policy_options(record)["base"] == g
    good = base_record(g)
    for bad, match in [({**good, "observer": {**good["observer"], "gain": 1.0}}, "exactly"),
                       ({k: v for k, v in good.items() if k != "observer"}, "'observer'"),
                       ({**good, "observer": {**good["observer"], "integral_seen": 1}},
                        "integral_seen true or false"),
                       ({**good, "observer": {**good["observer"], "leak": -1.0}},
                        "ObserverGains.leak = -1.0; allowed: a finite number >= 0"),
                       ({**good, "gains": {**good["gains"], "kip": 0.0}}, "kip = 0.0")]:
        with pytest.raises(ValueError, match=match):
            base_from_record(bad)
    with pytest.raises(ValueError, match="allowed: .*'name': 'integral'"):
        base_from_record({**base_record(g.integral), "observer": good["observer"]})


def test_zero_residual_on_the_observer_base_flies_the_observer_row():
    """``ResidualPolicy`` with a zero actor on the observer base gives, step by step, the rotor
    thrusts of the tuned ``ObserverWrenchController`` that ``train/evaluate.py``'s
    ``observer`` row flies (built by its own code path, ``train.evaluation.run``), on a jittered
    ring where the observer's estimate is far from zero: a PPO run on ``--base observer``
    starts exactly at that row."""
    from cotransport_env.control.policy import thrust_to_action
    from cotransport_env.envs.task import TransportTask
    from train.evaluation.run import make_policies
    from train.tune_observer import load_observer_base

    cfg = load_config("paper_robust", **{"attachments.angle_jitter": 0.3})
    row = make_policies(["observer"], {})["observer"](cfg)
    zero = ResidualPolicy(lambda x: np.zeros((len(x), 4)), cfg,
                          base=load_observer_base(),
                          features="equilibrium", team_scaled=True, margin_clipped=True,
                          saturation_gated=True)
    task = TransportTask(cfg, 2)
    obs = task.reset([np.random.default_rng(s) for s in (3, 4)])
    row.reset(), zero.reset()
    for _ in range(150):
        f_row, _ = row.thrusts_and_fallback(obs)
        f_zero, _ = zero.thrusts_and_fallback(obs)
        np.testing.assert_array_equal(f_zero, f_row)
        obs = task.step(thrust_to_action(f_row, zero.controller.f_max)).obs
    assert np.abs(zero.base.estimates[..., 3:5]).max() > 0.05  # N m: the observer is at work


def test_residual_on_the_controller_equals_the_compiled_residual_mode():
    """The Python wrapper on the plain controller over thrust-mode copies flies exactly the
    trajectory of the environment's own residual mode (compiled controller) for the same
    actions: the two paths are independent implementations of f = f_ctrl + scale a."""
    from cotransport_env.envs.sb3 import make_sb3_vec_env

    cfg = load_config("paper_robust")
    residual = make_sb3_vec_env(2, load_config("paper_robust", action_mode="residual"), seed=5)
    wrapped = base_residual_vec_env(make_sb3_vec_env(2, cfg, seed=5), ResidualPolicy(None, cfg))
    obs_r = residual.reset()
    wrapped.reset()
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = rng.uniform(-1, 1, (residual.num_envs, 4))
        residual.step_async(a)
        wrapped.step_async(a)
        obs_r, rew_r, _, _ = residual.step_wait()
        _, rew_w, _, _ = wrapped.step_wait()
    np.testing.assert_allclose(wrapped.venv.task.sim.x, residual.task.sim.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rew_w, rew_r, rtol=0, atol=1e-9)


def test_zero_residual_on_the_integral_flies_the_integral_controller():
    """With zero actions the wrapper is the integral controller: its payload states equal
    those of IntegralWrenchController driving the same thrust-mode copies directly."""
    from cotransport_env.control.policy import thrust_to_action
    from cotransport_env.envs.sb3 import make_sb3_vec_env

    cfg = load_config("paper_robust")
    gains = IntegralGains(kip=1.0, kiR=14.0, force_limit=1.0, torque_limit=0.6)
    ctrl = DistributedWrenchController.from_config(cfg)
    wrapped = base_residual_vec_env(make_sb3_vec_env(2, cfg, seed=9),
                                    ResidualPolicy(None, cfg, base=gains))
    direct = make_sb3_vec_env(2, cfg, seed=9)
    integral = IntegralWrenchController.from_config(cfg, gains)
    x = wrapped.reset()
    assert x.shape == (16, FEATURE_DIM)
    obs = direct.reset()
    for _ in range(40):
        wrapped.step_async(np.zeros((16, 4)))
        wrapped.step_wait()
        direct.step_async(thrust_to_action(integral.thrusts(obs), ctrl.f_max))
        obs = direct.step_wait()[0]
    np.testing.assert_array_equal(wrapped.venv.task.sim.x, direct.task.sim.x)


def test_mixture_concatenates_scenarios_with_distinct_seeds():
    mix = parse_mixture("""
copies:
  - {base: paper_robust, copies: 2}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 6}}
validation:
  - {base: hard}
""")
    venv = make_mixture_vec_env(mix, 1000)
    assert venv.num_envs == 2 * 8 + 6
    obs = venv.reset()
    from cotransport_env.control.observation import split_observation
    from cotransport_env.envs.sb3 import make_sb3_vec_env

    n = split_observation(obs)["num_quadrotors"]
    np.testing.assert_array_equal(n, [8] * 16 + [6] * 6)
    # entry 1 is seeded after the 16 robots of entry 0: the same as on its own
    alone = make_sb3_vec_env(1, mix.configs[1], seed=1016).reset()
    np.testing.assert_array_equal(obs[16:], alone)
    venv.step_async(np.zeros((22, 4)))
    o, r, d, infos = venv.step_wait()
    assert o.shape == (22, obs.shape[1]) and r.shape == d.shape == (22,) and len(infos) == 22


@pytest.mark.parametrize("text, match", [
    ("copies: []", "non-empty list"),
    ("copies: [{base: paper_robust, copies: 0}]", r"copies\[0\].copies = 0; allowed"),
    ("copies: [{base: paper_robust, overrides: {gains.kp: 3.0}}, {base: paper_robust}]",
     "changes the controller's parameters"),
    ("copies: [{base: paper_robust, colour: red}]", "allowed: a mapping with 'base'"),
    ("copies: [{base: paper_robust, overrides: {payload.mass: -1}}]", r"copies\[0\]"),
])
def test_bad_mixture_is_refused_with_the_entry_named(text, match):
    with pytest.raises(ConfigError, match=match):
        parse_mixture(text)


@pytest.mark.parametrize("text, match", [  # issue 19, item 7
    ("copies: [{base: paper_robust}]\ncopies: [{base: hard}]", r"line 2.*duplicate key 'copies'"),
    ("copies: [{base: paper_robust, overrides: {payload.mass: 2.1, payload.mass: 2.2}}]",
     r"duplicate key 'payload.mass'"),
    ("overrides: {env.attitude_weight: 0.1, env.attitude_weight: 0.2}\n"
     "copies: [{base: paper_robust}]", r"duplicate key 'env.attitude_weight'"),
    ("copies: [{base: paper_robust}]\nvalidaton: [{base: hard}]",
     r"unknown key\(s\) \['validaton'\]; allowed: \['copies', 'name', 'overrides', 'validation'\]"),
    ("name: [1, 2]\ncopies: [{base: paper_robust}]", r"name = \[1, 2\] is invalid; allowed: a "),
    ("copies: [{base: paper_robust}]\nvalidation: {base: hard}", r"validation = .*a list"),
    ("copies: [{base: paper_robust}]\nvalidation:", r"validation = None .*a list"),
    ("overrides:\ncopies: [{base: paper_robust}]", r"overrides = None .*a mapping"),
    ("copies: [{base: 5}]", r"copies\[0\]: base = 5 is invalid; allowed: a config name"),
    ("copies: [{base: null}]", r"copies\[0\]: base = None is invalid"),
    ("copies: [{base: paper_robust, overrides: {1: 2}}]", r"copies\[0\]: overrides key 1"),
    ("copies: [{base: paper_robust, overrides: [1]}]", r"copies\[0\]: overrides = \[1\]"),
    ("copies: [{base: paper_robust, copies: 2.0}]", r"copies\[0\]\.copies = 2\.0"),
    ("copies: [{base: paper_robust}]\nvalidation: [{base: paper_robust, copies: 2}]",
     r"validation\[0\]: .*'copies'.*allowed: a mapping with 'base'"),
    ("copies: [{base: paper_robust}, {base: paper_robust, overrides: {gains.kp: 3.0}}]",
     r"copies\[1\] changes the controller's parameters"),
    ("copies: [{base: paper_robust}]\nvalidation: [{base: paper_robust, overrides: "
     "{gains.kp: 3.0}}]", r"validation\[0\] changes the controller's parameters"),
    ("copies: [{base: paper_robust, copies: 200}]", r"copies: 1600 robots .*fewer than 1000"),
    ("copies: [{base: paper_robust}]\nname: 1.0e3", r"line 2.*1\.0e\+3"),
])
def test_mixture_files_are_read_with_the_scenario_loaders_checks(text, match):
    with pytest.raises(ConfigError, match=match) as err:
        parse_mixture(text, "m.yaml")
    assert str(err.value).startswith("m.yaml") and "\n" not in str(err.value)


def test_shipped_mixture_spans_team_sizes_6_to_16():
    mix = load_mixture("residual_mix")
    sizes = {c.attachments.num_quadrotors for c in mix.configs}
    assert min(sizes) == 6 and max(sizes) == 16
    assert {c.env.action_mode for c in mix.configs} == {"thrust"}


def test_residual_policy_on_integral_base_resets_both_integrators():
    cfg = load_config("paper_robust")
    gains = IntegralGains()
    pol = ResidualPolicy(lambda x: np.zeros((len(x), 4)), cfg, base=gains)
    ref = IntegralWrenchController.from_config(cfg, gains)
    from cotransport_env.sim.simulator import TransportSim

    sim = TransportSim(cfg, 1)
    rngs = [np.random.default_rng(2)]
    sim.reset(rngs)
    for _episode in range(2):
        for _ in range(5):
            o = sim.observe(rngs)
            f = ref.thrusts(o)
            np.testing.assert_array_equal(pol.thrusts_and_fallback(o)[0], f)
            sim.step(f, rngs)
        pol.reset()
        ref.reset()


@pytest.mark.parametrize("base", [None, IntegralGains()])
def test_training_env_survives_episode_ends_with_terminal_features(base):
    """All robots of a copy end together; their terminal features come from the episode's
    integrators (the per-row peek of the first version was refused by RobotRows at the first
    episode end, i.e. at step 2000 of every full-length training run)."""
    from train.ppo.model import make_env

    cfg = load_config("hard", action_mode="residual", **{"sim.max_steps": 5})
    env = make_env(cfg, 2, 0, base)
    env.reset()
    for t in range(6):
        x, _, done, infos = env.step(np.zeros((env.num_envs, 4)))
        assert done.all() == (t == 4) and done.any() == (t == 4)
        if t == 4:
            last = np.stack([i["terminal_observation"] for i in infos])
            assert last.shape == (env.num_envs, FEATURE_DIM)
            # I_p (entries 6:9) after 5 steps of the episode vs 1 step of the new one
            assert np.all(np.abs(last[:, 6:9]).sum(1) > np.abs(x[:, 6:9]).sum(1))


def test_gated_features_are_own_features_times_the_closed_form_gate():
    """Constant own position error e: the filter after k calls is e (1 - (1 - dt/T)^k), and
    the gated features are the plain ones times r^2 / (1 + r^2), r = |filter| / GATE_SCALE."""
    from baselines.features import GATE_SCALE, GATE_TIME, GatedErrorFeatures
    from cotransport_env.control.observation import OBS_DIM, OBS_SLICES
    from cotransport_env.sim.simulator import TransportSim

    cfg = load_config("paper_robust")
    ctrl = DistributedWrenchController.from_config(cfg)
    dt = cfg.sim.control_dt
    sim = TransportSim(cfg, 1)
    rngs = [np.random.default_rng(1)]
    sim.reset(rngs)
    obs = sim.observe(rngs).reshape(-1, OBS_DIM)
    e = np.array([0.03, -0.01, 0.02])
    obs[:, OBS_SLICES["pos_error"]] = e
    gated, plain = GatedErrorFeatures(ctrl, dt), OwnErrorFeatures(ctrl, dt)
    for k in range(1, 60):
        g, x = gated(obs), plain(obs)
        r2 = np.sum((e * (1 - (1 - dt / GATE_TIME) ** k)) ** 2) / GATE_SCALE ** 2
        np.testing.assert_allclose(g, x * (r2 / (1 + r2)), rtol=1e-6, atol=1e-7)
    saved = gated.state
    first = gated(obs)
    gated.state = saved
    np.testing.assert_array_equal(gated(obs), first)  # peeking leaves the state as it was
    gated.reset()
    assert np.all(np.abs(gated(obs)) <= np.abs(plain(obs)) * 0.01)  # a fresh filter: gate ~ 0


def test_mixture_run_on_the_integral_resumes_with_its_base_and_mixture(tmp_path):
    """A gated, integral-base mixture run: base.json and mixture.yaml in the folder, the base
    recorded in every zip, and --resume rebuilds the same env from the run's own files even
    after the original mixture file is gone."""
    from baselines.residual import load_actor_and_options
    from train import ppo_residual

    mix = tmp_path / "mix.yaml"
    mix.write_text("copies:\n  - {base: paper_robust}\n"
                   "  - {base: paper_robust, overrides: {attachments.num_quadrotors: 6}}\n")
    run = tmp_path / "run"
    small = ["--n-steps", "32", "--batch-size", "224", "--n-epochs", "1", "--eval-freq", "2000",
             "--eval-episodes", "1", "--eval-steps", "30", "--no-progress-bar",
             "--teacher", "none", "--saturation-gated", "--residual-scale", "0.1"]
    ppo_residual.main(["--config", "paper_robust", "--base", "integral_tuned", "--features",
                       "gated", "--init", "none", "--mixture", str(mix), "--total-timesteps", "900",
                       "--run-dir", str(run)] + small)
    assert (run / "mixture.yaml").read_text() == mix.read_text()
    mix.unlink()
    ppo_residual.main(["--resume", str(run), "--total-timesteps", "1400", "--no-progress-bar"])
    _, options = load_actor_and_options(run / "last.zip")
    base, kind = options["base"], options["features"]
    from train.tune_integral import TUNED_PATH, load_gains

    assert base == load_gains(TUNED_PATH) and kind == "gated"
    import json

    state = json.loads((run / "state.json").read_text())
    assert state["resumes"] == 1 and state["num_timesteps"] >= 1400


def test_a_layout_warning_names_its_mixture_entry():
    """The load-time warning of a layout without centro-symmetric pairs says which copies
    entry of the mixture it is about (the default PPO run's N = 7 entry printed it unnamed)."""
    mix = parse_mixture("""
name: two_teams
copies:
  - {base: paper_robust}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 7, attachments.radius: 0.45}}
""")
    with pytest.warns(UserWarning, match=r"mixture 'two_teams', copies entry 2 \(N = 7, "
                                         r"radius 0.45 m\): attachment layout is not centro"):
        venv = make_mixture_vec_env(mix, 0)
    assert venv.num_envs == 15


def test_other_warnings_of_an_entry_pass_unchanged(monkeypatch):
    """Only the layout warning is about the entry: any other warning raised while an entry's
    env is built (the first-compile notice) keeps its text and category."""
    import warnings

    import cotransport_env.envs.sb3 as sb3
    from cotransport_env.envs.parallel import NumbaCompileWarning

    build = sb3.make_sb3_vec_env

    def noisy(*args, **kwargs):
        warnings.warn("compiling the kernels", NumbaCompileWarning, stacklevel=2)
        return build(*args, **kwargs)

    monkeypatch.setattr(sb3, "make_sb3_vec_env", noisy)
    mix = parse_mixture("copies:\n  - {base: paper_robust}\n")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        make_mixture_vec_env(mix, 0)
    compile_notes = [w for w in caught if issubclass(w.category, NumbaCompileWarning)]
    assert [str(w.message) for w in compile_notes] == ["compiling the kernels"]


def test_ppo_validation_flies_the_config_once_when_the_mixture_lists_it(tmp_path, monkeypatch):
    """``--config paper_robust`` with a mixture whose validation also lists paper_robust: each
    validation flies it once (issue 29 item 5), and every other cell too."""
    import train.ppo.callbacks as cb
    from train.ppo.options import Args

    flown = []

    class _Flown:
        def metrics(self):
            return {"rms_pos": np.zeros(1), "ss_rms_pos": np.zeros(1)}

    def fake(cfg, policy, seeds, steps=None):
        flown.append(cfg)
        return _Flown()

    monkeypatch.setattr(cb, "run_episodes", fake)
    monkeypatch.setattr(cb, "validation_score", lambda ep: (0.0, 0.0))
    mix = load_mixture("ppo_layout_mix")
    cfg = load_config("paper_robust", action_mode="residual")
    cb.validation_callback(Args(), cfg, tmp_path, {}, lambda: 0.0, base=IntegralGains(),
                           cells=mix.validation)
    thrust = [load_config(c, **{"env.action_mode": "thrust"}) for c in flown]
    assert len(flown) == len(mix.validation)
    assert thrust.count(load_config("paper_robust", **{"env.action_mode": "thrust"})) == 1
