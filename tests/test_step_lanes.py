"""The step run in lanes of environments (structure of arrays, vector loops) flies as the
scalar step did: a nominal ``paper_8quad`` episode and a disturbed batch agree with flights
recorded by the scalar per-environment code (``tests/data/make_nominal_flight.py``) to
1e-9 m."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).with_name("data")


def _recorder():
    spec = importlib.util.spec_from_file_location("make_nominal_flight",
                                                  DATA / "make_nominal_flight.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def recorded():
    return dict(np.load(DATA / "nominal_flight.npz"))


def test_nominal_episode_matches_the_scalar_recording(recorded):
    rec = _recorder()
    now = rec.fly(1, len(recorded["single"]))
    assert np.abs(now - recorded["single"]).max() <= 1e-9


def test_disturbed_batch_matches_the_scalar_recording(recorded):
    """70 environments: the parallel path, blocks of lanes with a partial last block; noise,
    model errors, wind and gusts drawn per environment."""
    rec = _recorder()
    steps = rec.DISTURBED["max_steps"]
    now = rec.fly(70, steps, **rec.DISTURBED)[rec.EVERY - 1::rec.EVERY]
    assert now.shape == recorded["batch"].shape
    assert np.abs(now - recorded["batch"]).max() <= 1e-9
