"""Issue 12: bad input rejected where it enters (a reset's seed and options, actions in every
face, the VecEnv's options and counts, batch sizes, configs), with the input and the allowed
range named; nothing changes on a rejection."""

import re
import warnings

import numpy as np
import pytest

import cotransport_env
from cotransport_env.config import load_config
from cotransport_env.envs.sb3 import make_sb3_vec_env
from cotransport_env.envs.single_agent import CoTransportEnv


def zeros(env):
    return {a: np.zeros(4) for a in env.agents}


def start_state(position=(0.0, 0.0, -2.0)):
    return np.r_[position, np.zeros(3), np.eye(3).ravel(), np.zeros(3)]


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
