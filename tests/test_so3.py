"""The package's one rotation convention (``physics.so3``) against SciPy's ``Rotation``."""

import numpy as np
from scipy.spatial.transform import Rotation

from cotransport_env.physics.so3 import euler_zyx, from_euler_zyx, vee


def random_angles(rng, n):
    """ZYX angles (n, 3) ``(phi, theta, psi)`` inside the chart: |theta| < pi / 2."""
    return np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-1.5, 1.5, n),
                            rng.uniform(-np.pi, np.pi, n)])


def test_euler_round_trip_at_random_angles():
    angles = random_angles(np.random.default_rng(0), 500)
    np.testing.assert_allclose(euler_zyx(from_euler_zyx(angles)), angles, atol=1e-12)


def test_euler_angles_match_scipy():
    """SciPy's intrinsic "ZYX" sequence is ``Rz(psi) Ry(theta) Rx(phi)``, the module's
    convention; the angles of random rotations (any yaw, any roll) agree both ways."""
    rng = np.random.default_rng(1)
    angles = random_angles(rng, 500)
    scipy_R = Rotation.from_euler("ZYX", angles[:, ::-1]).as_matrix()
    np.testing.assert_allclose(from_euler_zyx(angles), scipy_R, atol=1e-14)
    R = Rotation.random(500, random_state=2).as_matrix()
    np.testing.assert_allclose(euler_zyx(R), Rotation.from_matrix(R).as_euler("ZYX")[:, ::-1],
                               atol=1e-9)
    assert euler_zyx(R[0]).shape == (3,) and euler_zyx(R.reshape(5, 100, 3, 3)).shape == (5, 100, 3)


def test_yaw_is_the_heading_of_the_body_x_axis():
    """A closed form: for any roll and pitch, yaw is the angle of the body x axis's inertial
    projection on the x-y plane, ``atan2(R[1, 0], R[0, 0])``."""
    angles = random_angles(np.random.default_rng(3), 200)
    R = from_euler_zyx(angles)
    x_axis = R[:, :, 0]
    np.testing.assert_allclose(np.arctan2(x_axis[:, 1], x_axis[:, 0]), angles[:, 2], atol=1e-12)
    np.testing.assert_allclose(euler_zyx(R)[:, 2], angles[:, 2], atol=1e-12)


def test_vee_inverts_the_hat_map():
    v = np.random.default_rng(4).normal(size=(20, 3))
    b = np.random.default_rng(5).normal(size=(20, 3))
    hat = np.cross(v[:, None, :], -np.eye(3)[None])  # row j: e_j x v, so hat @ b = v x b
    np.testing.assert_allclose(np.einsum("kij,kj->ki", hat, b), np.cross(v, b), atol=1e-14)
    np.testing.assert_allclose(vee(hat), v, atol=0)
