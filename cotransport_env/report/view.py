"""A 3D replay of one episode in the browser (viser).

    python -m train.view --config cluttered --policy residual     # or: cotransport-view ...

(the command lives in ``train/view.py``, since it picks the policy from ``baselines/``) flies
one episode with the episode runner (``rollout.run_episodes``) and serves an interactive replay
at http://localhost:8080: the payload, each robot with its thrust arrow (body up, length
``THRUST_ARROW`` m at f_max, coloured by mean thrust / f_max), the reference path and the
reference point now, the flown path up to now, the obstacles, a time slider and a play
button.  Needs the ``view`` extra (``pip install -c constraints-view.txt -e ".[view]"`` in a
venv of its own, see docs/viewer.md).

The scene is drawn altitude up: plot frame = inertial frame with z flipped (``F = diag(1, 1,
-1)``), so a body point ``b`` is shown at ``F (p + R b) = F p + (F R F) (F b)`` and each body's
shown rotation is ``F R F`` (a proper rotation).  Scene node names (what the tests read back
from the server): ``/bodies/payload``, ``/bodies/robot_<i>`` (i = 0 .. N-1), ``/thrust``,
``/reference``, ``/reference_now``, ``/flown``, ``/obstacles/box_<k>``.

:func:`record_replay` (NumPy only) is separate from :func:`serve` (viser), so the replay data
is testable without the extra.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from cotransport_env.envs.raster import FLIP, THRUST_ARROW, viridis

F = np.diag(FLIP)


@dataclass(frozen=True)
class Replay:
    """One episode, recorded after each kept control step (inertial frame, z down, metres).

    Attributes:
        time: (T,) s.
        position: (T, 3) m, payload (assembly centre of mass).
        rotation: (T, 3, 3) body to inertial.
        thrust: (T, N, 4) N, applied rotor thrusts.
        reference: (T, 3) m, desired position at each kept step.
        path: (M, 3) m, the whole reference path, sampled.
        attach: (N, 3) m, attachment points, body frame.
        rotors: (4, 3) m, rotor positions of a robot, robot body frame.
        obstacles: (K, 2, 3) m, box min and max corners.
        f_max: N, rotor thrust limit.
        reason: why the episode ended ("" if it was not terminated).
    """

    time: np.ndarray
    position: np.ndarray
    rotation: np.ndarray
    thrust: np.ndarray
    reference: np.ndarray
    path: np.ndarray
    attach: np.ndarray
    rotors: np.ndarray
    obstacles: np.ndarray
    f_max: float
    reason: str

    @property
    def num_robots(self) -> int:
        """N."""
        return self.attach.shape[0]

    def robot_positions(self, j: int) -> np.ndarray:
        """(N, 3) m, robot centres (attachment points) at kept step ``j``, inertial."""
        return self.position[j] + self.attach @ self.rotation[j].T


def record_replay(cfg: object, policy: object, seed: int = 0, steps: int | None = None,
                  every: int = 2) -> Replay:
    """Fly one episode (``rollout.run_episodes``) and keep every ``every``-th step.

    Args:
        cfg: scenario config; policy: any policy of the runner's convention.
        seed: episode seed (>= 0); steps: control steps (default ``cfg.sim.max_steps``).
        every: keep steps ``every - 1, 2 every - 1, ...`` (>= 1) and the last flown one.
    """
    from cotransport_env.physics.geometry import rotor_geometry
    from cotransport_env.planning.obstacles import config_corners
    from cotransport_env.rollout import run_episodes

    if not (isinstance(every, int) and every >= 1):
        raise ValueError(f"every {every!r}; allowed: an integer >= 1")
    rotation, thrust, geometry = [], [], {}

    def grab(task: object, t: int) -> None:
        sim = task.sim
        if not geometry:
            d, a = sim.episode.d[0], sim.episode.alpha[0]
            geometry["attach"] = np.stack([d * np.cos(a), d * np.sin(a), np.zeros_like(d)], -1)
            geometry["path"] = sim.reference.sample(
                np.linspace(0.0, sim.reference.duration, 400)).position
        rotation.append(sim.state.rotation[0].copy())
        thrust.append(sim.thrust[0].copy())

    ep = run_episodes(cfg, policy, [seed], steps, record=True, on_step=grab)
    flown = int(ep.steps[0])
    keep = np.unique(np.r_[np.arange(every - 1, flown, every), flown - 1])
    q = cfg.quadrotor
    xy, _ = rotor_geometry(q.rotor_layout, q.moment_arm)
    return Replay(time=ep.time[keep], position=ep.position[0, keep],
                  rotation=np.asarray(rotation)[keep], thrust=np.asarray(thrust)[keep],
                  reference=ep.reference[0, keep], path=geometry["path"],
                  attach=geometry["attach"], rotors=np.c_[xy, np.zeros(len(xy))],
                  obstacles=config_corners(cfg), f_max=float(q.f_max),
                  reason=str(ep.reason[0]))


def _wxyz(R: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) of the shown rotation ``F R F`` of a body-to-inertial ``R``."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(F @ R @ F).as_quat()
    return np.array([w, x, y, z])


class ReplayScene:
    """The replay's scene nodes on a ``viser.ViserServer`` and the time slider that poses them.

    Args:
        server: a running ``viser.ViserServer``.
        replay: what to show.
    """

    def __init__(self, server: object, replay: Replay):
        self.server, self.replay = server, replay
        scene, gui = server.scene, server.gui
        scene.set_up_direction("+z")
        path = replay.path * FLIP
        mid = 0.5 * (path.max(0) + path.min(0))
        reach = max(2.0, float(np.ptp(path, axis=0).max()))
        server.initial_camera.look_at = tuple(mid)
        # From the -y side and above, far enough that the whole path is in view.
        server.initial_camera.position = tuple(mid + reach * np.array([0.2, -0.9, 0.75]))
        side = float(np.ceil(reach + 4.0))
        scene.add_grid("/ground", width=side, height=side, cell_size=1.0,
                       position=(float(mid[0]), float(mid[1]), 0.0))
        self.payload = scene.add_frame("/bodies/payload", axes_length=0.3, axes_radius=0.015)
        ring = replay.attach[np.argsort(np.arctan2(replay.attach[:, 1], replay.attach[:, 0]))]
        if len(ring) > 2:  # the attachment polygon as a fan of triangles, body frame shown
            verts = np.vstack([np.zeros(3), ring]) * FLIP
            n = len(ring)
            faces = np.array([[0, 1 + i, 1 + (i + 1) % n] for i in range(n)])
            scene.add_mesh_simple("/bodies/payload/plate", verts, faces, color=(40, 40, 40),
                                  opacity=0.6, side="double")
        self.robots = []
        arm = float(np.linalg.norm(replay.rotors[0] - replay.rotors[1]))
        for i in range(replay.num_robots):
            node = scene.add_frame(f"/bodies/robot_{i}", show_axes=False)
            for a, pair in enumerate(((0, 1), (2, 3))):
                u = replay.rotors[pair[1]] - replay.rotors[pair[0]]
                yaw = float(np.arctan2(u[1], u[0]))
                scene.add_box(f"/bodies/robot_{i}/arm_{a}", color=(90, 90, 90),
                              dimensions=(arm, 0.02, 0.02),
                              wxyz=(np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)))
            for r, rotor in enumerate(replay.rotors):
                scene.add_cylinder(f"/bodies/robot_{i}/rotor_{r}", radius=0.06, height=0.01,
                                   color=(200, 60, 60), position=tuple(rotor * FLIP),
                                   wxyz=(np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0))
            self.robots.append(node)
        self.thrust = scene.add_arrows("/thrust", np.zeros((replay.num_robots, 2, 3)),
                                       colors=(0, 0, 0), shaft_radius=0.015, head_radius=0.04,
                                       head_length=0.06)
        scene.add_line_segments("/reference", np.stack([path[:-1], path[1:]], 1),
                                colors=(150, 150, 150), thickness=0.02)
        self.reference_now = scene.add_icosphere("/reference_now", radius=0.05,
                                                 color=(150, 150, 150))
        self.flown = scene.add_line_segments("/flown", np.zeros((1, 2, 3)),
                                             colors=(31, 119, 180), thickness=0.03)
        for k, (lo, hi) in enumerate(replay.obstacles):
            scene.add_box(f"/obstacles/box_{k}", color=(128, 128, 128),
                          dimensions=tuple(hi - lo), position=tuple(0.5 * (lo + hi) * FLIP),
                          opacity=0.35)
        T = len(replay.time)
        self.slider = gui.add_slider("step", min=0, max=T - 1, step=1, initial_value=0)
        self.clock = gui.add_text("time (s)", initial_value=f"{replay.time[0]:.2f}",
                                  disabled=True)
        self.playing = gui.add_checkbox("play", initial_value=False)
        gui.add_markdown(f"N = {replay.num_robots} robots, {len(replay.obstacles)} obstacles; "
                         f"ended: {replay.reason or 'not terminated'}")
        self.slider.on_update(lambda _: self.show(int(self.slider.value)))
        self.show(0)

    def show(self, j: int) -> None:
        """Pose every node at kept step ``j``."""
        rp = self.replay
        p, R = rp.position[j], rp.rotation[j]
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(R))):
            return
        q = _wxyz(R)
        self.payload.position, self.payload.wxyz = p * FLIP, q
        centres = rp.robot_positions(j) * FLIP
        for node, c in zip(self.robots, centres, strict=True):
            node.position, node.wxyz = c, q
        load = rp.thrust[j].mean(-1) / rp.f_max  # (N,)
        up = (F @ R @ F)[:, 2]  # shown body z, i.e. the thrust direction
        tips = centres + THRUST_ARROW * np.clip(load, 0.0, 1.5)[:, None] * up
        self.thrust.points = np.stack([centres, tips], 1).astype(np.float32)
        self.thrust.colors = viridis(load)
        self.reference_now.position = rp.reference[j] * FLIP
        flown = rp.position[: j + 1] * FLIP
        flown = flown[np.all(np.isfinite(flown), axis=1)]
        if len(flown) > 1:
            self.flown.points = np.stack([flown[:-1], flown[1:]], 1).astype(np.float32)
        self.clock.value = f"{rp.time[j]:.2f}"

    def node_names(self) -> list[str]:
        """Names of the server's scene nodes (viser's registry of handles)."""
        return sorted(self.server.scene._handle_from_node_name)

    def tick(self, fps: float) -> None:
        """Advance the slider one kept step when playing (looping at the end)."""
        if self.playing.value:
            self.slider.value = (int(self.slider.value) + 1) % len(self.replay.time)
        time.sleep(1.0 / fps)


def serve(replay: Replay, host: str = "127.0.0.1", port: int = 8080) -> ReplayScene:
    """Start a viser server showing ``replay``; returns the scene (``scene.server.stop()``)."""
    try:
        import viser
    except ModuleNotFoundError as e:
        raise ModuleNotFoundError(
            "the viewer needs viser: pip install -c constraints-view.txt -e \".[view]\" "
            "(in a venv of its own, docs/viewer.md)") from e
    server = viser.ViserServer(host=host, port=port, verbose=False)
    return ReplayScene(server, replay)
