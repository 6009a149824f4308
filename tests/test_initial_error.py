"""``initial.position_error_mode``: "sphere" puts the start exactly ``r`` from the reference
(what paper_robust uses), "ball" uniformly in the ball of radius ``r``. Both checked against
the closed-form laws: ``|e0| = r``, and ``P(|e0| <= s r) = s^3`` (Kolmogorov-Smirnov), with
the same directions and every other episode draw unchanged."""

import numpy as np
import pytest
from scipy import stats

from cotransport_env.config import ConfigError, load_config
from cotransport_env.physics.state import STATE_SLICES
from cotransport_env.sim.simulator import TransportSim

B, R = 400, 0.1
POS = STATE_SLICES["position"]


def _starts(**overrides):
    cfg = load_config("paper_robust", **overrides)
    sim = TransportSim(cfg, B)
    sim.reset([np.random.default_rng(s) for s in range(B)])
    return sim


def test_sphere_is_exact_and_ball_is_uniform_in_the_ball():
    none = _starts(**{"initial.position_error": 0.0})  # same draws, no offset: the reference
    sims = {m: _starts(**{"initial.position_error_mode": m}) for m in ("sphere", "ball")}
    e = {m: s.data.x[:, POS] - none.data.x[:, POS] for m, s in sims.items()}
    r = {m: np.linalg.norm(v, axis=1) for m, v in e.items()}
    np.testing.assert_allclose(r["sphere"], R, rtol=1e-9)
    assert r["ball"].max() <= R * (1 + 1e-12)
    assert stats.kstest((r["ball"] / R) ** 3, "uniform").pvalue > 1e-3
    assert stats.kstest(r["ball"] / R, "uniform").pvalue < 1e-6  # a uniform radius is not it
    np.testing.assert_allclose(e["ball"] / r["ball"][:, None], e["sphere"] / R, atol=1e-9)
    rest = [k for k in range(sims["ball"].data.x.shape[1]) if k not in range(POS.start, POS.stop)]
    np.testing.assert_array_equal(sims["ball"].data.x[:, rest], sims["sphere"].data.x[:, rest])
    np.testing.assert_array_equal(sims["ball"].data.mixing, sims["sphere"].data.mixing)


def test_default_is_the_sphere():
    assert load_config("paper_robust").initial.position_error_mode == "sphere"


def test_an_unknown_mode_names_the_field_and_the_choices():
    with pytest.raises(ConfigError, match=r"initial.position_error_mode.*'sphere' or 'ball'"):
        load_config("paper_robust", **{"initial.position_error_mode": "cube"})
