"""Every face of the environment driven by the third-party client that users run, unmodified:
PettingZoo's test functions, Gymnasium's checker and RecordVideo, SB3's VecEnv tools, TorchRL."""

import itertools
import os
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from pettingzoo.test import max_cycles_test, render_test, seed_test, state_test

import cotransport_env
from cotransport_env.envs.outcome import REWARD_TERMS, TERMINATIONS
from cotransport_env.envs.parallel import INFO_KEYS, NumbaCompileWarning, kernels_cached
from cotransport_env.envs.render import MatplotlibRenderer

ROOT = Path(__file__).resolve().parents[1]
GYM_ID = "cotransport_env/CoTransport-v0"
SMALL = dict(num_quadrotors=2, f_max=3.0)  # a 2-robot fleet that lifts the 2 kg payload


def _quiet(factory, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return factory(*args, **kwargs)


def _check_info(info, n=None):
    """The documented keys, with numeric values of the documented types."""
    assert set(info) == set(INFO_KEYS)
    for key, value in info.items():
        if key == "thrust":
            assert value.dtype == np.float64 and value.shape == ((4,) if n is None else (n, 4))
        elif n is not None and key in ("feasible", "fallback", "nonfinite_replaced"):
            assert value.shape == (n,) and value.dtype.kind in "bi"
        elif key.startswith("terminated_") or key in ("feasible", "fallback"):
            assert type(value) is bool, key
        elif key == "nonfinite_replaced":
            assert type(value) is int
        else:
            assert type(value) is float, key


# ---------------------------------------------------------------- item 1: typed, stable infos
@pytest.mark.parametrize("mode", ["thrust", "residual"])
def test_infos_have_the_same_numeric_keys_at_reset_and_every_step(mode):
    env = cotransport_env.parallel_env("paper_robust", action_mode=mode, max_steps=15)
    _, infos = env.reset(seed=0)
    for info in infos.values():
        _check_info(info)
        assert all(info[f"reward_{k}"] == 0.0 for k in REWARD_TERMS)
        assert not any(info[f"terminated_{k}"] for k in TERMINATIONS)
    np.testing.assert_allclose(infos["quad_0"]["thrust"], env.sim.thrust[0, 0])
    rng = np.random.default_rng(1)
    feasible = []
    while env.agents:
        _, rew, _, _, infos = env.step({a: rng.uniform(-1, 1, 4) for a in env.agents})
        for a, info in infos.items():
            _check_info(info)
            assert sum(info[f"reward_{k}"] for k in REWARD_TERMS) == pytest.approx(rew[a])
            feasible.append(info["feasible"])
    assert any(feasible) == (mode == "residual"), "thrust mode solves no allocation: False"


def _tube(x):
    x[0] += 1.5  # |e_p| > tube_radius = 1 m; level, above ground


def _tilt(x):
    c, s = np.cos(1.2), np.sin(1.2)  # 1.2 rad about x > tilt_limit = 1 rad
    x[6:15] = np.array([[1, 0, 0], [0, c, -s], [0, s, c]]).ravel()


@pytest.mark.parametrize(("change", "reason"), [(_tube, "tube"), (_tilt, "tilt")])
def test_each_termination_reason_sets_its_own_flag(change, reason):
    env = cotransport_env.parallel_env()
    env.reset(seed=0)
    x = env.state()
    change(x)
    env.reset(seed=0, options={"state": x})
    *_, term, _, infos = env.step({a: np.zeros(4) for a in env.agents})
    assert all(term.values())
    flags = {k: infos["quad_0"][f"terminated_{k}"] for k in TERMINATIONS}
    assert flags == {k: k == reason for k in TERMINATIONS}


@pytest.mark.parametrize("mode", ["thrust", "residual"])
def test_torchrl_pettingzoo_wrapper_check_env_specs_and_rollout(mode):
    pytest.importorskip("torchrl")
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # TorchRL names the PettingZoo version it tested
        env = PettingZooWrapper(cotransport_env.parallel_env(
            "paper_robust", action_mode=mode, max_steps=12, **SMALL), seed=0)
        check_env_specs(env)
        td = env.rollout(30, break_when_any_done=False)  # crosses two resets
    assert td["next", "quad", "observation"].shape == (30, 2, 44)
    info = td["next", "quad", "info"]
    assert set(info.keys()) == set(INFO_KEYS)
    assert info["thrust"].shape == (30, 2, 4)
    done = td["next", "quad", "truncated"][:, 0, 0]
    assert done.nonzero().flatten().tolist() == [11, 23], "truncation at max_steps"


# ---------------------------------------------------------------- items 2, 3: PettingZoo, RLlib
def test_pettingzoo_max_cycles_seed_state_and_render_tests():
    max_cycles_test(cotransport_env)
    env = cotransport_env.parallel_env(max_cycles=7)
    assert env.max_steps == 7
    with pytest.raises(ValueError, match="max_cycles = 7 and max_steps = 8"):
        cotransport_env.parallel_env(max_cycles=7, max_steps=8)
    _quiet(seed_test, lambda: cotransport_env.env("paper_robust", max_steps=20), num_cycles=10)
    _quiet(state_test, cotransport_env.env("paper_robust", max_steps=20),
           cotransport_env.parallel_env("paper_robust", max_steps=20))
    _quiet(render_test, lambda render_mode: cotransport_env.env(
        "paper_robust", render_mode=render_mode, max_steps=20, **SMALL))


def test_render_takes_the_mode_argument_as_rllib_passes_it():
    """RLlib's ParallelPettingZooEnv.render() calls ``par_env.render(self.render_mode)``."""
    env = cotransport_env.parallel_env("paper_robust", render_mode="rgb_array", **SMALL)
    env.reset(seed=0)
    img = env.render(None)  # RLlib's MultiAgentEnv.render_mode defaults to None
    assert img.dtype == np.uint8 and img.shape[2] == 3
    np.testing.assert_array_equal(env.render("rgb_array"), img)
    plain = cotransport_env.parallel_env("paper_robust", **SMALL)
    plain.reset(seed=0)
    np.testing.assert_array_equal(plain.render("rgb_array"), img)
    with pytest.raises(ValueError, match="'ansi'.*allowed"):
        plain.render("ansi")
    env.close()
    plain.close()


# ---------------------------------------------------------------- item 4: Gymnasium
def test_gymnasium_make_spec_checker_and_fps():
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(GYM_ID, config="paper_robust", max_steps=40)
    assert env.spec.max_episode_steps == 40 == env.unwrapped.max_steps
    assert env.metadata["render_fps"] == 100 == round(1 / env.unwrapped.config.sim.control_dt)
    slow = gymnasium.make(GYM_ID, config="paper_robust", **{"sim.control_dt": 0.02})
    assert slow.metadata["render_fps"] == 50
    assert gymnasium.make(env.spec).spec.max_episode_steps == 40
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")
        check_env(env.unwrapped)
    _, info0 = env.reset(seed=0)
    _, _, _, _, info1 = env.step(env.action_space.sample())
    for info in (info0, info1):
        _check_info(info, n=8)


def test_gymnasium_make_without_a_prior_import():
    code = ("import gymnasium, sys; env = gymnasium.make("
            f"'cotransport_env:{GYM_ID}', max_steps=3); env.reset(seed=0); "
            "assert 'cotransport_env' in sys.modules; print(env.spec.max_episode_steps)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "3"


def test_record_video_plays_in_simulated_time(tmp_path):
    pytest.importorskip("moviepy")
    import imageio.v2 as imageio
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(gymnasium.make(GYM_ID, config="paper_robust", render_mode="rgb_array",
                                     max_steps=20, **SMALL),
                      str(tmp_path), episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        *_, term, trunc, _ = env.step(env.action_space.sample() * 0)
        done = term or trunc
    env.close()
    (video,) = tmp_path.glob("*.mp4")
    reader = imageio.get_reader(video)
    fps = reader.get_meta_data()["fps"]
    frames = reader.count_frames()
    reader.close()
    assert fps == pytest.approx(100)
    assert frames == 21, "the reset frame and one per step"
    assert frames / fps == pytest.approx(21 * env.unwrapped.config.sim.control_dt)


def _gap(a, b):
    """Pixels between two boxes (negative: they overlap)."""
    return max(b.x0 - a.x1, a.x0 - b.x1, b.y0 - a.y1, a.y0 - b.y1)


@pytest.mark.parametrize("size", [360, 480])  # evaluate's GIF and the env's frames
def test_tick_labels_and_axis_labels_do_not_collide(size, monkeypatch):
    """No two texts of the axes (tick labels, axis labels) overlap in a frame.  mplot3d places
    the tick labels only while drawing, so their boxes are recorded during the draw (with
    matplotlib's default ticks the y tick "0.0" overlapped "y (m)" by 7.5 px)."""
    from matplotlib.text import Text

    drawn = []
    draw = Text.draw

    def recording_draw(self, renderer):
        draw(self, renderer)
        if self.get_visible() and self.get_text():
            drawn.append((self, self.get_window_extent(renderer)))

    monkeypatch.setattr(Text, "draw", recording_draw)
    env = cotransport_env.parallel_env("hard")
    env.reset(seed=0)
    renderer = MatplotlibRenderer(env.sim, size=(size, size))
    renderer.draw(np.zeros((1, 3)))
    frame, ax = renderer.fig.bbox, renderer.ax
    texts = []
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        ours = {id(t) for t in axis.get_ticklabels()} | {id(axis.label)}
        texts += [(t.get_text(), box) for t, box in drawn
                  if id(t) in ours and frame.contains(box.x0, box.y0)]
    renderer.close()
    assert len(texts) >= 3 * (2 + 1), "at least two tick labels and a label per axis"
    clashes = [(a, b) for (a, box_a), (b, box_b) in itertools.combinations(texts, 2)
               if _gap(box_a, box_b) <= 0]
    assert not clashes


# ---------------------------------------------------------------- item 6: first compile
def test_first_compile_notice_once_when_the_cache_is_cold(tmp_path):
    code = ("import warnings, cotransport_env\n"
            "from cotransport_env.envs.parallel import NumbaCompileWarning\n"
            "with warnings.catch_warnings(record=True) as w:\n"
            "    warnings.simplefilter('always')\n"
            "    cotransport_env.parallel_env(); cotransport_env.parallel_env()\n"
            "print(sum(issubclass(x.category, NumbaCompileWarning) for x in w))\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT), NUMBA_CACHE_DIR=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "1"
    env = cotransport_env.parallel_env(max_steps=2)
    env.reset(seed=0)
    env.step({a: np.zeros(4) for a in env.agents})
    assert kernels_cached(), "compiled in this process: nothing left to announce"
    with warnings.catch_warnings():
        warnings.simplefilter("error", NumbaCompileWarning)
        cotransport_env.parallel_env()


# ---------------------------------------------------------------- item 7: SB3
def test_sb3_vec_env_render_mode_get_images_and_video_recorder(tmp_path):
    pytest.importorskip("moviepy")
    from stable_baselines3.common.vec_env import VecVideoRecorder

    venv = cotransport_env.make_sb3_vec_env(2, "paper_robust", render_mode="rgb_array",
                                            max_steps=6, **SMALL)
    assert venv.render_mode == "rgb_array" and venv.metadata["render_fps"] == 100
    venv.reset()
    images = venv.get_images()
    assert len(images) == 4 and images[0] is images[1] and images[1] is not images[2]
    assert images[0].dtype == np.uint8 and images[0].shape[2] == 3
    par = cotransport_env.parallel_env("paper_robust", render_mode="rgb_array", max_steps=6,
                                       **SMALL)
    venv.seed(5)
    venv.reset()
    par.reset(seed=5)
    np.testing.assert_array_equal(venv.get_images()[0], par.render())
    recorder = VecVideoRecorder(venv, str(tmp_path), lambda step: step == 0, video_length=8)
    recorder.reset()
    for _ in range(8):
        recorder.step(np.zeros((4, 4), np.float32))
    recorder.close()
    assert len(list(tmp_path.glob("*.mp4"))) == 1
    with pytest.raises(ValueError, match="render_mode 'human'"):
        cotransport_env.make_sb3_vec_env(1, render_mode="human")
