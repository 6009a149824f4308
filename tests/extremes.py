"""Random float64 extremes for the fuzz tests: magnitudes up to 1e300, exact zeros, NaN and
infinities."""

import numpy as np


def extreme(rng, shape, lo=-300, hi=300, special=0.05):
    """Random values with log-uniform magnitudes 10^[lo, hi], random signs, some exact zeros
    and, with probability ``special``, NaN, +inf or -inf."""
    x = rng.choice([-1.0, 1.0], shape) * 10.0 ** rng.uniform(lo, hi, shape)
    x[rng.random(shape) < 0.05] = 0.0
    odd = rng.random(shape) < special
    x[odd] = rng.choice([np.nan, np.inf, -np.inf], odd.sum())
    return x
