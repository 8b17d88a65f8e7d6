"""Cheap RGB rendering in pure NumPy (no pygame, no GL): a few filled shapes per frame.

Frames are ``uint8`` arrays of shape ``(height, width, 3)``. Drawing is vectorised over the pixels
of each shape's bounding box, so a frame costs well under a millisecond and a whole episode can be
recorded with Gymnasium's ``RecordVideo`` (which needs ``moviepy``) or saved with ``imageio``.
"""

from __future__ import annotations

import math

import numpy as np

from smoothgym.dynamics import vehicle as veh

Color = tuple[int, int, int]


class Canvas:
    """A tiny raster canvas with a world-to-pixel transform (y up, like a plot)."""

    def __init__(
        self, width: int, height: int, x_range: tuple[float, float], y_center: float,
        background: Color,
    ) -> None:
        self.frame = np.empty((height, width, 3), dtype=np.uint8)
        self.frame[:] = background
        self.width, self.height = width, height
        self.scale = width / (x_range[1] - x_range[0])  # pixels per metre
        self.x0 = x_range[0]
        self.y0 = y_center + 0.5 * height / self.scale  # world y of the top row

    def to_px(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (np.asarray(x) - self.x0) * self.scale, (self.y0 - np.asarray(y)) * self.scale

    def _box(self, px: np.ndarray, py: np.ndarray, pad: float):
        c0 = max(int(math.floor(px.min() - pad)), 0)
        c1 = min(int(math.ceil(px.max() + pad)) + 1, self.width)
        r0 = max(int(math.floor(py.min() - pad)), 0)
        r1 = min(int(math.ceil(py.max() + pad)) + 1, self.height)
        if c0 >= c1 or r0 >= r1:
            return None
        cols, rows = np.meshgrid(np.arange(c0, c1) + 0.5, np.arange(r0, r1) + 0.5)
        return (slice(r0, r1), slice(c0, c1)), cols, rows

    def polygon(self, x: np.ndarray, y: np.ndarray, color: Color) -> None:
        """Fill a convex polygon given by its world-frame vertices."""
        px, py = self.to_px(x, y)
        box = self._box(px, py, 0.0)
        if box is None:
            return
        region, cols, rows = box
        inside = np.ones(cols.shape, dtype=bool)
        sign = np.sign((px[1] - px[0]) * (py[2] - py[0]) - (py[1] - py[0]) * (px[2] - px[0]))
        for i in range(len(px)):
            j = (i + 1) % len(px)
            cross = (px[j] - px[i]) * (rows - py[i]) - (py[j] - py[i]) * (cols - px[i])
            inside &= sign * cross >= 0
        self.frame[region][inside] = color

    def polyline(self, x: np.ndarray, y: np.ndarray, color: Color, width_px: float) -> None:
        """Draw a polyline of the given pixel width (dense point stamping; cheap and robust)."""
        px, py = self.to_px(x, y)
        seg = np.hypot(np.diff(px), np.diff(py))
        n = max(int(seg.sum()), 2)
        s = np.concatenate(([0.0], np.cumsum(seg)))
        grid = np.linspace(0.0, s[-1], n)
        qx, qy = np.interp(grid, s, px), np.interp(grid, s, py)
        half = max(width_px / 2.0, 0.5)
        for d_r in np.arange(-half, half, 1.0) + 0.5:
            for d_c in np.arange(-half, half, 1.0) + 0.5:
                r = np.floor(qy + d_r).astype(int)
                c = np.floor(qx + d_c).astype(int)
                ok = (r >= 0) & (r < self.height) & (c >= 0) & (c < self.width)
                self.frame[r[ok], c[ok]] = color

    def disc(self, x: float, y: float, radius_px: float, color: Color) -> None:
        px, py = self.to_px(np.array([x]), np.array([y]))
        box = self._box(px, py, radius_px)
        if box is None:
            return
        region, cols, rows = box
        inside = (cols - px[0]) ** 2 + (rows - py[0]) ** 2 <= radius_px**2
        self.frame[region][inside] = color


# Colours
GRASS, ASPHALT, LANE, REF, CAR, CAR_VIOLATION, PREVIEW = (
    (112, 160, 90), (70, 70, 76), (235, 235, 235), (250, 200, 40), (40, 110, 220),
    (220, 50, 40), (255, 255, 255),
)


def render_vehicle(
    t: float, y: float, phi: float, reference: str, steer: float, delta_rho: float,
    preview_offsets: np.ndarray, width: int = 600, height: int = 240,
) -> np.ndarray:
    """The car on its road (the reference path, in yellow, and its preview points ahead).

    The view follows the car, 10 m behind to 40 m ahead, at equal scale on both axes. The car is
    drawn red while it violates the |delta_rho| < 0.1 m constraint.
    """
    u = veh.PARAMS.u
    x = u * t
    center = 1.75 if reference == "double_line" else 0.0
    canvas = Canvas(width, height, (x - 10.0, x + 40.0), center, GRASS)
    # The road (3.5 m wide) and the reference line, filled column by column.
    col_x = canvas.x0 + (np.arange(width) + 0.5) / canvas.scale
    ref_row = (canvas.y0 - veh.reference_y(col_x / u, reference)) * canvas.scale
    dist = np.abs(np.arange(height)[:, None] + 0.5 - ref_row[None, :])
    canvas.frame[dist <= 1.75 * canvas.scale] = ASPHALT
    canvas.frame[dist <= 1.0] = REF
    if preview_offsets.size:
        tp = t + preview_offsets
        for xp_, yp_ in zip(u * tp, veh.reference_y(tp, reference), strict=True):
            canvas.disc(xp_, yp_, 3.0, PREVIEW)
    # The car: a 4.5 m x 1.8 m rectangle, plus a short bar showing the steering angle.
    c, s = math.cos(phi), math.sin(phi)
    lx, wy = np.array([-2.25, 2.25, 2.25, -2.25]), np.array([-0.9, -0.9, 0.9, 0.9])
    colour = CAR_VIOLATION if abs(delta_rho) >= veh.CONSTRAINT_LIMIT else CAR
    canvas.polygon(x + c * lx - s * wy, y + s * lx + c * wy, colour)
    fx, fy = x + 1.4 * c, y + 1.4 * s
    sc, ss = math.cos(phi + steer), math.sin(phi + steer)
    half_wheel = np.array([-0.6, 0.6])
    canvas.polyline(fx + half_wheel * sc, fy + half_wheel * ss, LANE, 3.0)
    return canvas.frame


def render_double_integrator(
    x1: float, x2: float, force: float, width: int = 500, height: int = 150
) -> np.ndarray:
    """The particle on its axis ([-3, 3] m shown), an arrow of its velocity and a force bar."""
    canvas = Canvas(width, height, (-3.2, 3.2), 0.0, (245, 245, 245))
    axis = np.array([-3.2, 3.2])
    canvas.polyline(axis, np.zeros(2), (60, 60, 60), 2.0)
    for tick in range(-3, 4):
        canvas.polyline(np.array([tick, tick]), np.array([-0.08, 0.08]), (60, 60, 60), 2.0)
    shown = min(max(x1, -3.1), 3.1)  # pinned to the edge when out of view
    velocity = np.array([shown, shown + 0.3 * x2])
    canvas.polyline(velocity, np.array([0.35, 0.35]), (40, 110, 220), 4.0)
    canvas.polyline(np.array([0.0, 0.6 * force]), np.array([-0.6, -0.6]), (220, 50, 40), 8.0)
    canvas.disc(shown, 0.0, 12.0, (30, 30, 30) if abs(x1) <= 3.1 else (220, 50, 40))
    return canvas.frame
