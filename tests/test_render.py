"""Rendering: rgb_array images for every fleet size and action mode, and the GIF helper."""

import warnings

import imageio.v2 as imageio
import numpy as np
import pytest

import cotransport_env
from cotransport_env.envs.render import record_episode


@pytest.mark.parametrize("mode", ["thrust", "residual"])
@pytest.mark.parametrize(("n", "f_max"), [(1, 5.0), (2, 3.0), (8, 0.9)])
def test_rgb_array(n, f_max, mode):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = cotransport_env.parallel_env(render_mode="rgb_array", num_quadrotors=n,
                                           f_max=f_max, action_mode=mode, max_steps=5)
    env.reset(seed=0)
    first = env.render()
    for _ in range(3):
        env.step({a: np.zeros(4) for a in env.agents})
    img = env.render()
    env.close()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert img.shape == first.shape and img.std() > 10, "a picture, not a blank canvas"
    assert not np.array_equal(img, first), "the title shows the time"


def test_render_none_warns_and_returns_none():
    env = cotransport_env.parallel_env()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode=None"):
        assert env.render() is None


def test_episode_to_gif(tmp_path):
    env = cotransport_env.parallel_env(render_mode="rgb_array", action_mode="residual",
                                       max_steps=12)
    path = tmp_path / "flight.gif"
    n = record_episode(env, lambda obs: {a: np.zeros(4) for a in obs}, path, seed=0, every=4)
    assert n == 4 and path.stat().st_size > 1000
    frames = imageio.mimread(path)
    assert len(frames) == 4


def test_box_faces_cover_the_box_surface():
    from cotransport_env.envs.render import FLIP, box_faces

    lo, hi = np.array([1.0, -2.0, -3.0]), np.array([1.5, 2.0, -1.0])
    faces = [f * FLIP for f in box_faces(np.array([[lo, hi]]))]  # back to inertial
    assert len(faces) == 6
    ext = hi - lo
    area = 0.0
    for f in faces:
        fixed = [a for a in range(3) if np.ptp(f[:, a]) == 0]
        assert len(fixed) == 1 and f[0, fixed[0]] in (lo[fixed[0]], hi[fixed[0]])
        u, v = f[1] - f[0], f[3] - f[0]
        area += np.linalg.norm(np.cross(u, v))
        assert abs(np.dot(u, v)) < 1e-12  # rectangles
    assert area == pytest.approx(2 * (ext[0] * ext[1] + ext[1] * ext[2] + ext[0] * ext[2]))


def test_rgb_array_shows_the_obstacles():
    from cotransport_env.planning import fig10_course

    images = []
    for boxes in ([], fig10_course()["obstacles"] - [3.0, 0.0, 0.0]):
        env = cotransport_env.parallel_env(render_mode="rgb_array", reference="hover",
                                           obstacles=boxes, max_steps=5)
        env.reset(seed=0)
        images.append(env.render().astype(int))
        env.close()
    changed = np.any(images[0] != images[1], axis=-1)
    assert changed.mean() > 0.05, "the walls cover part of the picture"
