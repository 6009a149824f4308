"""Fast ``rgb_array`` pictures: the scene of ``envs.render`` drawn by a 2D rasteriser.

The plot shows altitude up (plot frame = inertial frame with z flipped, ``FLIP``), seen through
an orthographic camera from matplotlib's default 3D view (azimuth -60 deg, elevation 30 deg),
so the pictures look like the matplotlib ones of ``render.MatplotlibRenderer``: the three back
panes of the view cube with grid lines, the reference path (dashed grey), the flown path (blue),
the payload outline (the attachment polygon, black), each quadrotor as a cross of its rotor arms
and a thrust arrow along its body up axis, both coloured by its mean thrust / f_max (viridis),
the scenario's box obstacles (translucent grey), the time as title and a legend.

Drawn with PIL's ``ImageDraw`` at twice the size and box-filtered down (antialiasing); the
obstacles and the assembly are painted back to front (painter's algorithm on each box's centre
depth against the payload's).  The panes, grid, labels, legend and reference are one cached
background per view cube (the cube only moves when the payload leaves it).  Its speed against
matplotlib 3D: ``benchmarks/bench_render.py`` (``benchmarks/results/render.json``).

The numerical part is plain NumPy: :func:`view_basis` and :func:`project`.
"""

from __future__ import annotations

import functools

import numpy as np

from cotransport_env.physics.geometry import rotor_geometry
from cotransport_env.planning.obstacles import config_corners

FLIP = np.array([1.0, 1.0, -1.0])  # inertial z down -> plot z up
AZIMUTH, ELEVATION = -60.0, 30.0  # deg, matplotlib's default 3D view
SUPERSAMPLE = 2  # drawn at this multiple of the size, then box-filtered down
# The six faces of a box as indices into its corners, corner j = (x_j&1, y_j&2, z_j&4).
BOX_FACES = ((0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5))
THRUST_ARROW = 0.35  # m, arrow length at f_max (mean of the robot's rotors)
FLOWN, REFERENCE, PAYLOAD = (31, 119, 180), (150, 150, 150), (0, 0, 0)
BOX_FILL, BOX_EDGE = (128, 128, 128, 64), (77, 77, 77, 255)
PANE, GRID = (242, 242, 242), (215, 215, 215)


def view_basis(azimuth: float = AZIMUTH, elevation: float = ELEVATION) -> np.ndarray:
    """(3, 3) rows: the screen's right and up axes and the direction towards the viewer, in
    plot coordinates (z up), for a camera at ``azimuth``/``elevation`` deg (matplotlib's
    convention: azimuth about +z from +x, elevation above the xy plane)."""
    a, e = np.radians(azimuth), np.radians(elevation)
    toward = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    right = np.array([-np.sin(a), np.cos(a), 0.0])
    return np.stack([right, np.cross(toward, right), toward])


def project(points: np.ndarray, basis: np.ndarray, centre: np.ndarray, scale: float,
            origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthographic projection of plot-frame points.

    Args:
        points: (..., 3) m, plot frame (z up).
        basis: (3, 3) from :func:`view_basis`.
        centre: (3,) m, the point drawn at ``origin``.
        scale: px per m.
        origin: (2,) px, image position (column, row) of ``centre``.

    Returns:
        Pixels (..., 2) (column, row; rows grow downwards) and depth (...) m towards the
        viewer (larger is nearer).
    """
    c = (np.asarray(points, float) - centre) @ basis.T
    px = np.stack([origin[0] + scale * c[..., 0], origin[1] - scale * c[..., 1]], -1)
    return px, c[..., 2]


def box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(8, 3) corners of the box ``lo``..``hi`` (3,), corner j = (x_j&1, y_j&2, z_j&4)."""
    j = np.arange(8)[:, None]
    return np.where((j >> np.arange(3)) & 1, hi, lo)


def nice_step(span: float, bins: int = 3) -> float:
    """A 1-2-5 step giving about ``bins`` intervals over ``span``."""
    raw = span / bins
    mag = 10.0 ** np.floor(np.log10(raw))
    return float(mag * min((s for s in (1, 2, 5, 10) if s * mag >= raw), default=10))


def viridis(x: np.ndarray) -> np.ndarray:
    """(..., 3) uint8 viridis colours of ``x`` in [0, 1] (clipped)."""
    return _viridis_table()[np.clip((np.asarray(x) * 255).round().astype(int), 0, 255)]


@functools.cache
def _viridis_table() -> np.ndarray:
    """(256, 3) uint8, matplotlib's viridis (imported on first use, not with the module)."""
    from matplotlib import colormaps

    return (colormaps["viridis"](np.linspace(0.0, 1.0, 256))[:, :3] * 255).round().astype(
        np.uint8)


class RasterRenderer:
    """Draws one environment of a ``TransportSim`` (index ``env_index``) as an RGB image.

    Args:
        sim: the simulator; its reference is sampled once for the path.
        human: show each frame in a matplotlib window instead of returning it.
        size: image size in pixels (width, height).
        env_index: which environment of the batch.
        title: a line above the time (e.g. the policy's name).
    """

    def __init__(self, sim: object, human: bool = False, size: tuple[int, int] = (480, 480),
                 env_index: int = 0, title: str | None = None):
        from PIL import ImageFont

        self.sim, self.human, self.k, self.title = sim, human, env_index, title
        self.size = (int(size[0]), int(size[1]))
        s = SUPERSAMPLE
        self.font = ImageFont.load_default(size=max(8, round(s * min(self.size) / 40)))
        self.small = ImageFont.load_default(size=max(7, round(s * min(self.size) / 52)))
        t = np.linspace(0.0, sim.reference.duration, 400)
        self.path = sim.reference.sample(t).position * FLIP  # (400, 3) m, plot frame
        q = sim.cfg.quadrotor
        xy, _ = rotor_geometry(q.rotor_layout, q.moment_arm)
        self.rotors = np.c_[xy, np.zeros(len(xy))]  # (4, 3) m, body frame
        self.boxes = config_corners(sim.cfg)  # (K, 2, 3) m, inertial
        self.box_points = np.array([box_corners(lo, hi) for lo, hi in self.boxes]).reshape(
            -1, 8, 3) * FLIP  # (K, 8, 3) plot frame
        self.basis = view_basis()
        self._cube: tuple | None = None
        self._background = None
        self._window = None

    def _view(self, c: np.ndarray) -> tuple[np.ndarray, float]:
        """The view cube (centre, half side) m: around the reference path, or centred on the
        payload ``c`` (plot frame) once it leaves that cube (as the matplotlib renderer)."""
        span = max(1.0, float(np.ptp(self.path, axis=0).max()) / 2 + 0.5)
        mid = 0.5 * (self.path.max(0) + self.path.min(0))
        inside = np.all(np.isfinite(c)) and bool((np.abs(c - mid) < span).all())
        return (mid if inside or not np.all(np.isfinite(c)) else c.copy()), span

    def _camera(self, mid: np.ndarray, span: float) -> None:
        """Scale and origin so that the view cube fills the image below the title."""
        W, H = (s * SUPERSAMPLE for s in self.size)
        cube = box_corners(mid - span, mid + span)
        px, _ = project(cube, self.basis, mid, 1.0, np.zeros(2))
        top = 0.12 * H  # title
        scale = min(0.9 * W / np.ptp(px[:, 0]), (0.95 * H - top) / np.ptp(px[:, 1]))
        self.scale = float(scale)
        self.origin = np.array([W / 2 - scale * px[:, 0].mean(),
                                top + (H - top) / 2 - scale * px[:, 1].mean()])

    def _px(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return project(points, self.basis, self._cube[0], self.scale, self.origin)

    def _make_background(self) -> None:
        """Panes and grid of the view cube, axis labels, reference path, legend, colour bar."""
        from PIL import Image, ImageDraw

        mid, span = self._cube
        self._camera(mid, span)
        s = SUPERSAMPLE
        img = Image.new("RGB", tuple(v * s for v in self.size), "white")
        d = ImageDraw.Draw(img)
        lo, hi = mid - span, mid + span
        # Back panes: for each axis the side of the cube facing away from the viewer.
        back = np.where(self.basis[2] > 0, lo, hi)
        step = nice_step(2 * span)
        for axis in range(3):
            u, v = [a for a in range(3) if a != axis]
            quad = np.array([[lo[u], lo[v]], [hi[u], lo[v]], [hi[u], hi[v]], [lo[u], hi[v]]])
            pts = np.zeros((4, 3))
            pts[:, axis], pts[:, u], pts[:, v] = back[axis], quad[:, 0], quad[:, 1]
            px, _ = self._px(pts)
            d.polygon([tuple(p) for p in px], fill=PANE, outline=GRID)
            for w, o in ((u, v), (v, u)):
                for g in np.arange(np.ceil(lo[w] / step) * step, hi[w] + 1e-9, step):
                    seg = np.zeros((2, 3))
                    seg[:, axis], seg[:, w], seg[:, o] = back[axis], g, (lo[o], hi[o])
                    px, _ = self._px(seg)
                    d.line([tuple(p) for p in px], fill=GRID, width=s)
        # Tick labels along two front edges of the floor and the rightmost vertical edge.
        front = np.where(self.basis[2] > 0, hi, lo)
        edges = (np.array([mid[0], front[1], lo[2]]), np.array([front[0], mid[1], lo[2]]),
                 np.array([front[0], back[1], mid[2]]))
        for axis, name, edge in zip(range(3), ("x (m)", "y (m)", "altitude -z (m)"), edges,
                                    strict=True):
            below = axis < 2
            anchor, gap = ("mt", np.array([0, 4 * s])) if below else ("lm", np.array([5 * s, 0]))
            for g in np.arange(np.ceil(lo[axis] / step) * step, hi[axis] + 1e-9, step):
                p = edge.copy()
                p[axis] = g
                d.text(tuple(self._px(p)[0] + gap), f"{g:.3g}", fill=(60, 60, 60),
                       font=self.small, anchor=anchor)
            if below:
                d.text(tuple(self._px(edge)[0] + 4 * gap), name, fill=(30, 30, 30),
                       font=self.small, anchor=anchor)
            else:  # above the top of the vertical edge
                top = edge.copy()
                top[2] = hi[2]
                d.text(tuple(self._px(top)[0] - (0, 6 * s)), name, fill=(30, 30, 30),
                       font=self.small, anchor="mb")
        px, _ = self._px(self.path)
        _dashed(d, px, REFERENCE, s, 6 * s)
        # Legend, top left; colour bar of thrust / f_max, top right.
        x0, y0 = 6 * s, 0.12 * self.size[1] * s
        for i, (label, colour, dash) in enumerate((("reference", REFERENCE, True),
                                                   ("flown", FLOWN, False))):
            y = y0 + i * 14 * s
            seg = np.array([[x0, y], [x0 + 24 * s, y]])
            if dash:
                _dashed(d, seg, colour, s, 6 * s)
            else:
                d.line([tuple(p) for p in seg], fill=colour, width=2 * s)
            d.text((x0 + 28 * s, y), label, fill=(30, 30, 30), font=self.small, anchor="lm")
        W = self.size[0] * s
        bar = viridis(np.linspace(1.0, 0.0, 60 * s))
        for i, colour in enumerate(bar):
            d.line([(W - 14 * s, y0 + i), (W - 8 * s, y0 + i)], fill=tuple(int(c) for c in colour))
        d.text((W - 16 * s, y0), "f/f_max 1", fill=(30, 30, 30), font=self.small, anchor="rt")
        d.text((W - 16 * s, y0 + 60 * s), "0", fill=(30, 30, 30), font=self.small, anchor="rb")
        self._background = img

    def draw(self, trail: np.ndarray) -> np.ndarray | None:
        """Draw the current state with the flown ``trail`` (T, 3) m (inertial); returns the
        RGB image (H, W, 3) uint8, or None in human mode."""
        from PIL import ImageDraw

        sim, k, s = self.sim, self.k, SUPERSAMPLE
        p, R = sim.state.position[k], sim.state.rotation[k]
        d_, alpha = sim.episode.d[k], sim.episode.alpha[k]
        attach = np.stack([d_ * np.cos(alpha), d_ * np.sin(alpha), np.zeros_like(d_)], -1)
        c = p * FLIP
        cube = self._view(c)
        if self._cube is None or not (np.array_equal(cube[0], self._cube[0])
                                      and cube[1] == self._cube[1]):
            self._cube = cube
            self._make_background()
        img = self._background.copy()
        draw = ImageDraw.Draw(img, "RGBA")
        trail = np.asarray(trail, float).reshape(-1, 3) * FLIP
        trail = trail[np.all(np.isfinite(trail), axis=1)]
        if len(trail) > 1:
            px, _ = self._px(trail)
            draw.line(px.ravel().tolist(), fill=FLOWN, width=2 * s)
        _, depth = self._px(c)
        items = [(float(dz), "box", i) for i, dz in
                 enumerate(self._px(self.box_points.mean(1))[1])] if len(self.boxes) else []
        items.append((float(depth) if np.isfinite(depth) else 0.0, "assembly", 0))
        load = np.mean(sim.thrust[k], axis=-1) / sim.cfg.quadrotor.f_max  # (N,)
        for _, kind, i in sorted(items):
            if kind == "box":
                self._box(draw, self.box_points[i])
            elif np.all(np.isfinite(p)) and np.all(np.isfinite(R)):
                self._assembly(draw, p, R, attach, alpha, load)
        head = f"t = {sim.time[k]:.2f} s"
        draw.text((img.width / 2, 0.03 * img.height), head if self.title is None else
                  f"{self.title}\n{head}", fill=(0, 0, 0), font=self.font, anchor="ma",
                  align="center")
        out = np.asarray(img.reduce(s))
        if self.human:
            self._show(out)
            return None
        return out

    def _box(self, draw: object, corners: np.ndarray) -> None:
        """One translucent box, corners (8, 3) plot frame, faces back to front."""
        px, depth = self._px(corners)
        faces = sorted(BOX_FACES, key=lambda f: depth[list(f)].mean())
        for f in faces:
            draw.polygon([tuple(px[j]) for j in f], fill=BOX_FILL, outline=BOX_EDGE)

    def _assembly(self, draw: object, p: np.ndarray, R: np.ndarray, attach: np.ndarray,
                  alpha: np.ndarray, load: np.ndarray) -> None:
        """Payload polygon, rotor arms and thrust arrows (``load`` (N,) mean thrust / f_max)."""
        s = SUPERSAMPLE
        world = (p + attach @ R.T) * FLIP  # (N, 3) attachment points, plot frame
        order = np.argsort(alpha)
        ring, _ = self._px(world[np.r_[order, order[:1]]])
        if len(attach) > 2:
            draw.polygon([tuple(q) for q in ring[:-1]], fill=(0, 0, 0, 25))
        draw.line([tuple(q) for q in ring], fill=PAYLOAD, width=2 * s, joint="curve")
        colours = viridis(load)
        up = -(R[:, 2]) * FLIP  # body -z (thrust direction), plot frame
        N = len(attach)
        tips = world + THRUST_ARROW * np.clip(load, 0.0, 1.5)[:, None] * up
        rotors = (p + (attach[:, None] + self.rotors) @ R.T) * FLIP  # (N, 4, 3)
        px, _ = self._px(np.concatenate([rotors.reshape(-1, 3), world, tips]))
        rotors, bases, tips = px[:4 * N].reshape(N, 4, 2), px[4 * N:5 * N], px[5 * N:]
        for i in range(N):
            colour = tuple(colours[i].tolist())
            for pair in ((0, 1), (2, 3)):
                draw.line(rotors[i, list(pair)].ravel().tolist(), fill=colour, width=2 * s)
            _arrow(draw, bases[i], tips[i], colour, s)

    def _show(self, image: np.ndarray) -> None:
        import matplotlib.pyplot as plt

        if self._window is None:
            fig = plt.figure(figsize=(self.size[0] / 80, self.size[1] / 80), dpi=80)
            ax = fig.add_axes((0, 0, 1, 1))
            ax.set_axis_off()
            self._window = (fig, ax.imshow(image))
        else:
            self._window[1].set_data(image)
        plt.pause(1e-3)

    def close(self) -> None:
        """Close the window, if any."""
        if self._window is not None:
            import matplotlib.pyplot as plt

            plt.close(self._window[0])
            self._window = None


def _dashed(draw: object, px: np.ndarray, colour: tuple, width: int, dash: float) -> None:
    """A dashed polyline through ``px`` (M, 2): dashes and gaps of ``dash`` px."""
    px = px[np.all(np.isfinite(px), axis=1)]
    if len(px) < 2:
        return
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(px, axis=0), axis=1))]
    on = (arc // dash) % 2 == 0
    start = 0
    for j in range(1, len(px)):
        if on[j] != on[start] or j == len(px) - 1:
            if on[start] and j > start:
                draw.line(px[start:j + 1].ravel().tolist(), fill=colour, width=width)
            start = j


def _arrow(draw: object, base: np.ndarray, tip: np.ndarray, colour: tuple, s: int) -> None:
    """A line from ``base`` to ``tip`` (px) with a filled head."""
    v = tip - base
    n = float(np.hypot(*v))
    if n < 1e-6:
        return
    draw.line([tuple(base), tuple(tip)], fill=colour, width=s)
    u = v / n
    w = np.array([-u[1], u[0]])
    h = min(5.0 * s, 0.4 * n)
    draw.polygon([tuple(tip), tuple(tip - h * u + 0.5 * h * w), tuple(tip - h * u - 0.5 * h * w)],
                 fill=colour)
