"""Allocation problems for the tests of ``test_allocation_*.py`` and the formulas of Section
III typed here without the package: the control mixing ``W_c`` of eqs. (1), (2), (11), the
control-frame share of eqs. (11)-(12), random shares near hover and infeasible ones."""

import numpy as np

from cotransport_env.control import allocation as al

C_YAW = 0.02  # m
F_MAX = 0.9  # N
LAYOUTS = [("x", 0.1414), ("+", 0.2)]  # (layout, moment arm m): config.QuadrotorConfig
ROTORS = {  # rotor positions / r and spin signs, typed here from eq. (1) and the "+" layout
    "x": (np.array([[1, 1], [-1, -1], [1, -1], [-1, 1]], float), np.array([1, 1, -1, -1.0])),
    "+": (np.array([[1, 0], [-1, 0], [0, 1], [0, -1]], float), np.array([1, 1, -1, -1.0])),
}


def wc_independent(d, alpha, layout, r):
    """W_c = Rc T M of eqs. (1), (2), (11), built here without the package, shape (4, 4)."""
    pos, spin = ROTORS[layout]
    m = np.stack([np.ones(4), -r * pos[:, 1], r * pos[:, 0], C_YAW * spin])
    t = np.eye(4)
    t[1, 0], t[2, 0] = -d * np.sin(alpha), d * np.cos(alpha)
    ca, sa = np.cos(alpha), np.sin(alpha)
    rc = np.array([[1, 0, 0, 0], [0, ca, sa, 0], [0, -sa, ca, 0], [0, 0, 0, 1.0]])
    return rc @ t @ m


def random_shares(rng, n, fz=(1.0, 3.4), tau=0.1, yaw=0.012):
    """Object-frame 1/N shares near hover (8 robots, 2 kg: 2.45 N), shape (n, 4)."""
    return np.stack([rng.uniform(*fz, n), rng.normal(0, tau, n), rng.normal(0, tau, n),
                     rng.normal(0, yaw, n)], axis=-1)


def control_share(w, alpha):
    """Eqs. (11)-(12), typed here; broadcasts w (..., 4) against alpha (...)."""
    w = np.broadcast_to(w, np.broadcast_shapes(w.shape, np.shape(alpha) + (4,)))
    ca, sa = np.cos(alpha), np.sin(alpha)
    return np.stack([w[..., 0], ca * w[..., 1] + sa * w[..., 2], -sa * w[..., 1] + ca * w[..., 2],
                     w[..., 3]], axis=-1)


def infeasible_problems(rng, n, layout, r):
    w = random_shares(rng, 4 * n, fz=(2.5, 3.8), tau=0.3, yaw=0.04)
    d, a = rng.uniform(0.2, 1, 4 * n), rng.uniform(-np.pi, np.pi, 4 * n)
    bad = ~al.bias_torque_range(w, d, a, r, C_YAW, F_MAX, layout=layout)[2]
    return w[bad][:n], d[bad][:n], a[bad][:n]
