"""The distributed controller closes the loop on the simulator (Proposition 1 in action)."""

import numpy as np
import pytest
from scipy.linalg import expm

from baselines import DistributedWrenchController
from cotransport_env.config import load_config
from cotransport_env.rollout import fly
from tests.analytic import Hover


def _policy(cfg):
    ctrl = DistributedWrenchController.from_config(cfg)

    def policy(obs):
        out = ctrl.compute(obs)
        return out.thrusts, out.allocation.fallback

    return policy


def _linear_horizontal_response(t, x0, m=2.0, J=0.17, g=9.8, kp=4.0, kv=6.0, kR=15.0, kw=8.0):
    """Small-angle model of one horizontal channel at hover: m x'' = -m g theta, and the
    attitude loop J theta'' = k_R (theta_des - theta) - k_w theta' with theta_des = (k_p x +
    k_v x') / (m g) (w_des is the nominal one, zero at hover).  Returns x(t)."""
    A = np.array([[0, 1, 0, 0], [0, 0, -g, 0], [0, 0, 0, 1],
                  [kR * kp / (m * g * J), kR * kv / (m * g * J), -kR / J, -kw / J]])
    return np.array([(expm(A * tk) @ [x0, 0, 0, 0])[0] for tk in t])


def test_hover_error_decays_exponentially_as_the_linearised_loop_predicts():
    """From 0.1 m: the vertical error decays like exp(-t) (m s^2 + k_v s + k_p = 2 s^2 + 6 s + 4
    has roots -1, -2); the horizontal error follows the linearised position-attitude loop,
    whose slowest poles are -0.517 +- 2.16j; the error settles below 1 mm."""
    cfg = load_config(**{"initial.position_error": 0.1, "sim.max_steps": 1000})
    tr = fly(cfg, _policy(cfg), seed=3, trajectory=Hover())
    e = tr.position - tr.reference
    ez = np.abs(e[:, 2])
    k = (tr.time > 2.0) & (ez > 1e-6)
    slope = np.polyfit(tr.time[k], np.log(ez[k]), 1)[0]
    assert -slope == pytest.approx(1.0, rel=0.05)

    u = e[0, :2] / np.linalg.norm(e[0, :2])
    x0 = np.linalg.norm(e[0, :2])
    x_lin = _linear_horizontal_response(tr.time - tr.time[0], x0)
    assert np.max(np.abs(e[:, :2] @ u - x_lin)) < 0.03 * x0
    roots = np.roots([2.0 * 0.17, 2.0 * 8.0, 2.0 * 15.0, 15.0 * 6.0, 15.0 * 4.0])
    rate = -np.max(roots.real)
    assert rate == pytest.approx(0.517, abs=1e-3)
    assert np.all(tr.pos_error <= 3 * x0 * np.exp(-rate * tr.time)), "exponential envelope"
    assert tr.pos_error[tr.time >= 8].max() < 1e-3
    assert tr.fallbacks.sum() == 0


def test_figure_eight_from_initial_error_tracks_below_5mm_rms():
    cfg = load_config(**{"initial.position_error": 0.1})
    tr = fly(cfg, _policy(cfg), seed=4)
    assert tr.pos_error[0] > 0.09
    s = tr.summary(settle=8.0)
    assert s["rms_position_error_m"] < 5e-3
    assert s["allocation_fallbacks"] == 0
    assert tr.summary()["max_position_error_m"] < 0.11


@pytest.mark.slow
def test_tracking_error_is_first_order_in_the_control_period():
    """The remaining error on the nominal figure-eight comes from the zero-order hold of the
    thrusts: halving the control period halves it."""
    errs = []
    for dt, n in [(0.01, 1000), (0.005, 2000)]:
        cfg = load_config(**{"sim.control_dt": dt, "sim.max_steps": n})
        errs.append(fly(cfg, _policy(cfg)).summary()["rms_position_error_m"])
    assert errs[1] / errs[0] == pytest.approx(0.5, rel=0.05)
