"""Issue 12, items 2 and 7: degenerate or malformed observations give the distributed
controller's documented thrusts or a named error, and the fallback allocation saturates toward
a huge torque as the box least squares does."""

import numpy as np
import pytest

import cotransport_env
from cotransport_env.config import load_config
from cotransport_env.control.allocation import allocate
from cotransport_env.control.distributed import DistributedWrenchController
from cotransport_env.control.fallback import fallback_weights
from cotransport_env.control.observation import OBS_DIM, OBS_FIELDS
from cotransport_env.physics.geometry import mixing_matrix

SLICES = {}
_k = 0
for _name, _width in OBS_FIELDS:
    SLICES[_name] = slice(_k, _k + _width)
    _k += _width


@pytest.fixture(scope="module")
def controller():
    return DistributedWrenchController.from_config(load_config("paper_8quad"))


@pytest.fixture(scope="module")
def observation():
    env = cotransport_env.parallel_env()
    obs, _ = env.reset(seed=0)
    return obs["quad_0"].astype(float)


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
