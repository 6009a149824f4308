"""Issue 12: bad input rejected where it enters, with the input and the allowed range named;
nothing changes on a rejection; degenerate numbers end an episode cleanly instead of raising."""

import math
import re
import warnings

import numpy as np
import pytest
from pettingzoo.test import api_test

import cotransport_env
from cotransport_env.config import load_config
from cotransport_env.control.allocation import allocate
from cotransport_env.control.distributed import DistributedWrenchController
from cotransport_env.control.fallback import fallback_weights
from cotransport_env.control.observation import OBS_DIM, OBS_FIELDS
from cotransport_env.envs.outcome import SO3_DEFECT
from cotransport_env.envs.sb3 import make_sb3_vec_env
from cotransport_env.envs.single_agent import CoTransportEnv
from cotransport_env.physics.geometry import mixing_matrix

SLICES = {}
_k = 0
for _name, _width in OBS_FIELDS:
    SLICES[_name] = slice(_k, _k + _width)
    _k += _width


def zeros(env):
    return {a: np.zeros(4) for a in env.agents}


def start_state(position=(0.0, 0.0, -2.0)):
    return np.r_[position, np.zeros(3), np.eye(3).ravel(), np.zeros(3)]


@pytest.fixture(scope="module")
def controller():
    return DistributedWrenchController.from_config(load_config("paper_8quad"))


@pytest.fixture(scope="module")
def observation():
    env = cotransport_env.parallel_env()
    obs, _ = env.reset(seed=0)
    return obs["quad_0"].astype(float)


# ---------------------------------------------------------------- item 2: no ZeroDivisionError
def test_divergent_flight_ends_nonfinite_without_raising():
    """The issue's case: huge limits, control_dt 0.05 and alternating full/zero rotors."""
    cfg = load_config("paper_8quad", max_steps=2000, **{
        "sim.control_dt": 0.05, "env.tube_radius": 1e9, "env.tilt_limit": math.pi,
        "env.ground_z": 1e9})
    env = cotransport_env.parallel_env(cfg)
    env.reset(seed=0)
    for step in range(2000):  # noqa: B007 (read after the loop)
        obs, rew, term, trunc, info = env.step({a: np.array([1.0, -1, 1, -1])
                                                for a in env.agents})
        assert all(np.isfinite(o).all() for o in obs.values())
        assert all(math.isfinite(r) for r in rew.values())
        if not env.agents:
            break
    assert step < 1999 and term["quad_0"] and not trunc["quad_0"]
    flags = [k for k, v in info["quad_0"].items() if k.startswith("terminated_") and v]
    assert flags == ["terminated_nonfinite"]
    x = env.sim.state.to_vector()[0]  # the reason is true of the state: not finite, or R has
    # left SO(3)
    R = x[6:15].reshape(3, 3)
    assert not np.isfinite(x).all() or np.abs(R.T @ R - np.eye(3)).max() > SO3_DEFECT
    assert step < 400, "a diverged rotation must end the episode before it turns into NaN"


def test_huge_finite_start_state_resets_whole_and_ends_at_the_first_step():
    env = cotransport_env.parallel_env()
    env.reset(seed=0)
    x = start_state((1e160, 0.0, -2.0))
    obs, info = env.reset(options={"state": x})
    assert env.agents == env.possible_agents and set(obs) == set(env.agents)
    np.testing.assert_array_equal(env.sim.state.to_vector()[0], x)  # exact, in float64
    assert env.state()[0] == np.inf  # beyond float32's range
    # the reference is within metres of the origin: |e_p| is 1e160 to many digits
    assert info["quad_0"]["position_error"] == pytest.approx(1e160, rel=1e-9)
    assert all(np.isfinite(o).all() for o in obs.values())
    _, _, term, _, info = env.step(zeros(env))
    assert term["quad_0"] and info["quad_0"]["terminated_tube"] and env.agents == []
    env.reset(seed=0)  # and the env is usable again
    assert np.isfinite(env.step(zeros(env))[1]["quad_0"])


def test_a_reset_that_fails_half_way_leaves_an_env_that_asks_for_reset(monkeypatch):
    env = cotransport_env.parallel_env()
    env.reset(seed=0)
    original = env.sim.reset

    def overwrite_then_fail(*args, **kwargs):
        original(*args, **kwargs)
        raise RuntimeError("injected failure after the state was written")

    monkeypatch.setattr(env.sim, "reset", overwrite_then_fail)
    with pytest.raises(RuntimeError, match="injected"):
        env.reset(seed=1)
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({a: np.zeros(4) for a in env.possible_agents})
    monkeypatch.setattr(env.sim, "reset", original)
    env.reset(seed=1)
    assert env.agents == env.possible_agents


BAD_RESETS = [
    ({"seed": -1}, "seed = -1"), ({"seed": 1.5}, "seed = 1.5"), ({"seed": "3"}, "seed = '3'"),
    ({"seed": True}, "seed = True"), ({"options": [1, 2]}, "options = \\[1, 2\\]"),
    ({"options": {"state": [np.nan] * 18}}, "finite"),
    ({"options": {"state": [0.0] * 17}}, "18 entries"),
    ({"options": {"state": np.r_[np.zeros(6), 2 * np.eye(3).ravel(), np.zeros(3)]}},
     "rotation"),
    ({"options": {"state": np.r_[np.zeros(6), np.diag([1.0, 1, -1]).ravel(), np.zeros(3)]}},
     "rotation"),
]


@pytest.mark.parametrize(("kwargs", "match"), BAD_RESETS)
def test_a_rejected_reset_names_the_input_and_changes_nothing(kwargs, match):
    env, twin = cotransport_env.parallel_env(), cotransport_env.parallel_env()
    env.reset(seed=4)
    twin.reset(seed=4)
    env.step(zeros(env))
    twin.step(zeros(twin))
    before = env.state()
    with pytest.raises(ValueError, match=match) as err:
        env.reset(**kwargs)
    assert "allowed" in str(err.value) or "expected" in str(err.value) \
        or "must" in str(err.value)
    np.testing.assert_array_equal(env.state(), before)
    assert env.agents == env.possible_agents
    # the generator was not touched either: the episode continues exactly as its twin's
    a, b = env.step(zeros(env)), twin.step(zeros(twin))
    for k in a[0]:
        np.testing.assert_array_equal(a[0][k], b[0][k])
    np.testing.assert_array_equal(env.state(), twin.state())


# ---------------------------------------------------------------- item 2: the controller
def test_controller_degenerate_observations_give_the_documented_thrusts(controller,
                                                                        observation):
    f_max = controller.f_max
    N = observation[SLICES["num_quadrotors"]][0]
    f_z = controller.compute(observation).command.wrench[0]  # the heading only sets the yaw

    def with_field(name, value):
        o = observation.copy()
        o[SLICES[name]] = value
        return o

    cases = {  # observation -> the thrust on every rotor (module docstring of distributed)
        "all zero (N = 0)": (np.zeros(OBS_DIM), 0.0),
        "N = 0": (with_field("num_quadrotors", 0.0), 0.0),
        "NaN position error": (with_field("pos_error", np.nan), 0.0),
        "heading (0, 0)": (with_field("heading", 0.0), min(max(f_z / (4 * N), 0), f_max)),
        "inf angular velocity": (with_field("omega", np.inf),
                                 min(max(f_z / (4 * N), 0), f_max)),
    }
    for label, (o, thrust) in cases.items():
        f, fallback = controller.thrusts_and_fallback(o)
        np.testing.assert_allclose(f, np.full(4, thrust), rtol=1e-12, err_msg=label)
        assert fallback, label
        np.testing.assert_array_equal(controller.compute(o).thrusts, f, err_msg=label)
        act = controller.act(o)
        np.testing.assert_allclose(act, 2 * f / f_max - 1, atol=1e-12, err_msg=label)
    assert 0 < f_z / (4 * N) < f_max  # so the heading case is the hover share, not a bound
    for scale in (1e154, 1e200, 1e300, -1e154, -1e300):  # |F| overflows: torque NaN
        o = with_field("pos_error", scale)
        f, fallback = controller.thrusts_and_fallback(o)
        assert fallback and np.all(f == f[0]) and 0 <= f[0] <= f_max, scale
        assert np.all(np.abs(controller.act(o)) <= 1)
    acts = controller.act({"quad_0": np.zeros(OBS_DIM), "quad_1": observation})
    np.testing.assert_array_equal(acts["quad_0"], -np.ones(4))
    np.testing.assert_array_equal(acts["quad_1"], controller.act(observation))


@pytest.mark.parametrize("obs", [np.zeros(43), np.zeros((2, 45)), np.zeros(OBS_DIM, complex),
                                 np.array(["a"] * OBS_DIM), object()])
def test_controller_rejects_malformed_observation_arrays(controller, obs):
    for method in (controller.compute, controller.thrusts_and_fallback, controller.act):
        with pytest.raises(ValueError, match=f"\\(\\.\\.\\., {OBS_DIM}\\)"):
            method(obs)


# ---------------------------------------------------------------- item 7: huge torques
def test_fallback_saturates_toward_a_huge_torque():
    """``|b| >> f_max``: the box least squares tends to the vertex maximising ``(A^T b) . f``
    (the quadratic term is below round-off), ``f_k = f_max [(A^T b)_k > 0]``."""
    r, c, f_max, d = 0.1414, 0.02, 0.9, 0.5
    M = mixing_matrix("x", r, c)
    A = fallback_weights(r)[:, None] * np.array([M[0], M[1], d * M[0] + M[2], M[3]])  # alpha 0
    got = allocate([[2.45, 1e155, 0, 0]], [d], [0], r, c, f_max)  # the case
    np.testing.assert_array_equal(got.thrusts, [[0, f_max, f_max, 0]])
    rng = np.random.default_rng(7)
    for scale in (1e20, 1e60, 1e155, 1e200, 1e300):
        for _ in range(20):
            w = rng.normal(size=4) * scale
            b = fallback_weights(r) * np.array([w[0], w[1], w[2] + d * w[0], w[3]])
            g = A.T @ (b / scale)
            if np.min(np.abs(g)) < 1e-6:  # a near tie: the vertex is not determined
                continue
            res = allocate(w[None], [d], [0.0], r, c, f_max)
            assert res.fallback[0]
            np.testing.assert_array_equal(res.thrusts[0], f_max * (g > 0), err_msg=str(w))


# ---------------------------------------------------------------- item 8: the VecEnv's options
@pytest.fixture(scope="module")
def venv():
    return make_sb3_vec_env(2)


@pytest.mark.parametrize(("state", "match"), [
    ([np.nan] * 18, "finite"), ([0.0] * 17, "18 entries"), ([0.0] * 19, "18 entries"),
    (np.r_[np.zeros(6), 2 * np.eye(3).ravel(), np.zeros(3)], "rotation")])
def test_vec_env_rejects_the_start_states_the_parallel_env_rejects(venv, state, match):
    env = cotransport_env.parallel_env()
    with pytest.raises(ValueError, match=match) as par_err:
        env.reset(options={"state": state})
    with pytest.raises(ValueError, match=match) as vec_err:
        venv.set_options({"state": state})
    assert str(vec_err.value) == str(par_err.value)  # the same check, the same words
    with pytest.raises(ValueError, match=r"options\[3\]\['state'\]"):
        venv.set_options([{}] * 3 + [{"state": state}] + [{}] * (venv.num_envs - 4))
    venv.seed(5)
    obs = venv.reset()  # the rejected options were not stored
    twin = make_sb3_vec_env(2, seed=5)
    np.testing.assert_array_equal(obs, twin.reset())


def test_vec_env_warns_on_unknown_option_keys_like_the_parallel_env(venv):
    env = cotransport_env.parallel_env()
    with pytest.warns(UserWarning, match=r"unknown reset option\(s\) \['bogus'\]"):
        env.reset(options={"bogus": 1})
    with pytest.warns(UserWarning, match=r"unknown reset option\(s\) \['bogus'\]") as rec:
        venv.set_options({"bogus": 1})
    assert len([w for w in rec if "bogus" in str(w.message)]) == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # warned once, at set_options, not again per copy
        venv.reset()
    with pytest.raises(ValueError, match="list of 16 dicts"):
        venv.set_options([{}] * 3)


# ---------------------------------------------------------------- item 12: the AEC env
def test_aec_env_rejects_a_nan_action_at_its_own_turn():
    aec, twin = cotransport_env.env(), cotransport_env.env()
    aec.reset(seed=2)
    twin.reset(seed=2)
    for _ in range(3):
        aec.step(np.zeros(4))
        twin.step(np.zeros(4))
    assert aec.agent_selection == "quad_3"
    before = aec.unwrapped.state()
    with pytest.raises(ValueError, match=r"action of quad_3 .* not finite"):
        aec.step(np.full(4, np.nan))
    assert aec.agent_selection == "quad_3"  # asked again, nothing stored
    np.testing.assert_array_equal(aec.unwrapped.state(), before)
    for agent in aec.possible_agents[3:]:  # the cycle completes as its twin's
        assert aec.agent_selection == agent
        aec.step(np.zeros(4))
        twin.step(np.zeros(4))
    np.testing.assert_array_equal(aec.unwrapped.state(), twin.unwrapped.state())
    assert aec.unwrapped.state()[0] != before[0] or aec.unwrapped.state()[2] != before[2]
    with pytest.raises(ValueError, match="action of quad_0 has dtype"):
        aec.step(np.zeros(3))


def test_checked_aec_env_passes_the_pettingzoo_api_test():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        api_test(cotransport_env.env(max_steps=25), num_cycles=30)


# ---------------------------------------------------------------- unclear errors
def _torch_actions():
    torch = pytest.importorskip("torch")
    return [(torch.zeros(4, dtype=torch.bfloat16), "bfloat16"),
            (torch.zeros(4, requires_grad=True), "requires grad")]


@pytest.mark.parametrize("case", ["huge int", "bf16", "grad"])
def test_actions_that_cannot_be_float64_are_named(case):
    value, match = {"huge int": ([10**400, 0, 0, 0], "beyond the float64 range")}.get(
        case, (None, None))
    if value is None:
        value, match = _torch_actions()[case == "grad"]
    env = cotransport_env.parallel_env()
    env.reset(seed=0)
    before = env.state()
    actions = zeros(env)
    actions["quad_5"] = value
    with pytest.raises(ValueError, match=f"action of quad_5 .*{match}") as err:
        env.step(actions)
    assert "shape (4,) with entries in [-1, 1]" in str(err.value)
    np.testing.assert_array_equal(env.state(), before)
    single = CoTransportEnv()
    single.reset(seed=0)
    flat = value * 8 if case == "huge int" else value.repeat(8)  # (32,) for 8 robots
    with pytest.raises(ValueError, match=f"action .*{match}"):
        single.step(flat)
    venv = make_sb3_vec_env(1)
    venv.reset()
    rows = [value] * 8 if case == "huge int" else value.repeat(8, 1)  # (8, 4)
    with pytest.raises(ValueError, match=f"actions .*{match}"):
        venv.step(rows)


def test_float32_torch_actions_are_still_accepted():
    torch = pytest.importorskip("torch")
    env, twin = cotransport_env.parallel_env(), cotransport_env.parallel_env()
    env.reset(seed=0)
    twin.reset(seed=0)
    a = env.step({k: torch.full((4,), 0.25) for k in env.agents})
    b = twin.step({k: np.full(4, 0.25) for k in twin.agents})
    np.testing.assert_array_equal(a[0]["quad_0"], b[0]["quad_0"])


@pytest.mark.parametrize("seed", [-1, 1.5, "3", True])
def test_bad_seeds_are_named_in_every_face(seed):
    match = f"seed = {seed!r}.*allowed: None or an integer >= 0"
    with pytest.raises(ValueError, match=match.replace("(", "\\(")):
        cotransport_env.parallel_env().reset(seed=seed)
    with pytest.raises(ValueError, match=match):
        CoTransportEnv().reset(seed=seed)
    with pytest.raises(ValueError, match=match):
        make_sb3_vec_env(1).seed(seed)


def test_render_before_reset_says_to_reset():
    env = cotransport_env.parallel_env(render_mode="rgb_array")
    with pytest.raises(RuntimeError, match=r"render\(\) before reset\(\)"):
        env.render()
    env.reset(seed=0)
    assert env.render().ndim == 3


@pytest.mark.parametrize("num_envs", [1.5, "2", True, 0, -3])
def test_vec_env_num_envs_must_be_a_positive_integer(num_envs):
    with pytest.raises(ValueError, match=f"num_envs = {num_envs!r}.*an integer >= 1"):
        make_sb3_vec_env(num_envs)


def test_vec_env_accepts_numpy_integer_counts():
    assert make_sb3_vec_env(np.int64(2)).num_envs == 16


@pytest.mark.parametrize("config", [5, 1.5, ["paper_8quad"]])
def test_config_of_the_wrong_type_is_named(config):
    with pytest.raises(ValueError, match="config = .*allowed: a scenario name"):
        cotransport_env.parallel_env(config)
    with pytest.raises(ValueError, match="config = .*allowed: a scenario name"):
        make_sb3_vec_env(1, config)


@pytest.mark.parametrize("num_envs", [-1, 0, 1.5, True, "2"])
def test_a_batch_size_must_be_a_positive_integer(num_envs):
    """``TransportTask(cfg, -1)`` gave numpy's "negative dimensions"; B = 0 was accepted."""
    from cotransport_env.envs.task import TransportTask

    with pytest.raises(ValueError, match=rf"num_envs = {re.escape(repr(num_envs))} is invalid; "
                                         rf"allowed: an integer >= 1"):
        TransportTask(load_config("paper_8quad"), num_envs)


def test_a_batch_too_large_for_memory_names_the_memory_it_would_need():
    """B = 10**9 gave a bare ``MemoryError`` for 134 GiB (its first array)."""
    from cotransport_env.config.validation import MAX_ROBOT_ROWS, check_num_envs
    from cotransport_env.envs.task import TransportTask

    with pytest.raises(ValueError, match=r"num_envs = 1000000000 is invalid; allowed: at most "
                                         r"524288 with 8 robots .*would need about 3.052e\+04 GiB"):
        TransportTask(load_config("paper_8quad"), 10**9)
    assert check_num_envs(MAX_ROBOT_ROWS // 8, 8) == MAX_ROBOT_ROWS // 8  # the limit itself
    with pytest.raises(ValueError, match="at most 524288"):
        check_num_envs(MAX_ROBOT_ROWS // 8 + 1, 8)


def test_state_before_reset_raises_as_step_does():
    """``state()`` before ``reset()`` returned zeros."""
    env = cotransport_env.parallel_env()
    with pytest.raises(RuntimeError, match=r"state\(\) before reset\(\).*call reset\(\) first"):
        env.state()
    with pytest.raises(RuntimeError, match=r"call reset\(\) first"):
        env.step({})
    env.reset(seed=0)
    np.testing.assert_array_equal(env.state()[:3], env.sim.state.position[0].astype(np.float32))


@pytest.mark.parametrize("make", [cotransport_env.parallel_env, CoTransportEnv])
def test_an_env_pickled_after_a_step_continues_as_the_original(make):
    """Pickling after the first step raised ``cannot pickle '_dynfunc._Closure'``."""
    import pickle

    env = make()
    env.reset(seed=3)
    parallel = not isinstance(env, CoTransportEnv)
    act = ({a: np.full(4, 0.1) for a in env.agents} if parallel
           else np.full(env.action_space.shape, 0.1, np.float32))
    env.step(act)
    twin = pickle.loads(pickle.dumps(env))
    for _ in range(3):
        mine, theirs = env.step(act), twin.step(act)
        flat = [np.concatenate([np.ravel(v) for v in r.values()]) if isinstance(r, dict)
                else np.ravel(r) for r in (mine[0], theirs[0])]
        np.testing.assert_array_equal(*flat)  # noise drawn from the pickled generators
    np.testing.assert_array_equal(env.state(), twin.state())


def test_a_step_from_a_second_thread_during_a_step_is_refused(monkeypatch):
    """One env stepped from two threads once gave ``zip() argument 2 is longer``."""
    import threading

    env = cotransport_env.parallel_env()
    env.reset(seed=0)
    act = {a: np.zeros(4) for a in env.agents}
    inside, release = threading.Event(), threading.Event()
    step = env._task.step

    def slow_step(actions):
        inside.set()
        release.wait(30)
        return step(actions)

    monkeypatch.setattr(env._task, "step", slow_step)
    first = threading.Thread(target=env.step, args=(act,))
    first.start()
    assert inside.wait(30)
    try:
        with pytest.raises(RuntimeError, match="not thread-safe; use one env per thread"):
            env.step(act)
    finally:
        release.set()
        first.join()
    monkeypatch.undo()
    env.step(act)  # the flag is down again after the first step ended


@pytest.mark.parametrize("robots", [1, 3, 16, 64])
def test_the_batch_bound_counts_robot_rows_for_any_team_size(robots):
    """``num_envs * N <= MAX_ROBOT_ROWS`` exactly: the largest batch of ``robots`` robots is
    accepted, one more environment is refused with that bound named."""
    from cotransport_env.config.validation import MAX_ROBOT_ROWS, check_num_envs

    most = MAX_ROBOT_ROWS // robots
    assert most * robots <= MAX_ROBOT_ROWS < (most + 1) * robots
    assert check_num_envs(most, robots) == most
    with pytest.raises(ValueError, match=rf"allowed: at most {most} with {robots} robots"):
        check_num_envs(most + 1, robots)
