"""The Fig. 5-7 reproduction runs end to end and its trajectory meets the bounds it reports."""

import pytest

from cotransport_env.trajectory.fig5_7 import main


@pytest.mark.slow
def test_fig5_to_7_reproduction(tmp_path):
    summary = main(["--out", str(tmp_path)])
    alg, hand = summary["Algorithm 1"], summary["snap only, hand-picked times"]
    assert summary["penalty"] == 0.0 and summary["success"]
    assert summary["converged"] == (summary["status"] == 0) and summary["message"]
    assert max(summary["durations_s"]) <= summary["t_max_s"]
    assert alg["max_violation_fine"] <= 1e-9 < hand["max_violation_at_samples"]
    assert alg["max_distance_from_polyline_m"] <= 1.0  # the default corridor
    assert alg["duration_s"] < hand["duration_s"]
    for name in ("fig5_trajectory.png", "fig6_thrust.png", "fig7_moments.png", "summary.json"):
        assert (tmp_path / name).stat().st_size > 0
