"""Where an object may stand: footprints, their clearance from routes, and overlap with other objects.

Pure geometry in the world frame (metres), shared by the scene builders and the perturbations that
add or move objects. A footprint is an axis-aligned box (x0, y0, z0, x1, y1, z1): the floor-plan
rectangle of an object and the heights it occupies, so a car may stand under a tree's canopy but not
in its trunk. A rotated object is represented by the bounding box of its rotated rectangle, which
is conservative (never closer to a route than the object itself).
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

ROBOT_HALF_WIDTH = 0.335
"""Half the width (m) of the husky_like robot (Clearpath Husky A200: 0.67 m wide)."""
ROUTE_MARGIN = 0.5
"""Free space (m) beyond the robot's half-width that every object keeps from every route."""
ROUTE_CLEARANCE = ROBOT_HALF_WIDTH + ROUTE_MARGIN
"""Least distance (m) from a route's centre line to any solid object: 0.835 m."""


@dataclass(frozen=True)
class Footprint:
    """An axis-aligned box in the world frame (m): floor-plan rectangle and height range."""

    x0: float
    y0: float
    x1: float
    y1: float
    z0: float = 0.0
    z1: float = math.inf

    @property
    def rect(self) -> tuple[float, float, float, float]:
        """The floor-plan rectangle (x0, y0, x1, y1), m."""
        return self.x0, self.y0, self.x1, self.y1

    def grown(self, d: float) -> Footprint:
        """The footprint grown by d m on every horizontal side."""
        return Footprint(self.x0 - d, self.y0 - d, self.x1 + d, self.y1 + d, self.z0, self.z1)


def box_footprint(centre: Sequence[float], half: Sequence[float], yaw: float = 0.0, z0: float = 0.0,
                  z1: float = math.inf) -> Footprint:
    """Footprint of a rectangle of half-sizes `half` (x, y) m centred at `centre` (x, y), rotated by
    `yaw` rad about z: the bounding box of the rotated rectangle."""
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    ex, ey = c * half[0] + s * half[1], s * half[0] + c * half[1]
    return Footprint(centre[0] - ex, centre[1] - ey, centre[0] + ex, centre[1] + ey, z0, z1)


def geom_footprint(kind: str, pos: Sequence[float], size: Sequence[float], rot: np.ndarray | None = None) -> Footprint:
    """Footprint of an MJCF geom ("box", "cylinder", "capsule", "ellipsoid", "sphere") at `pos`
    (x, y, z) m with MJCF `size` and orientation `rot` (3x3, world from geom; None = upright)."""
    r = np.eye(3) if rot is None else np.asarray(rot, float)
    s = [float(v) for v in size]
    if kind in ("box", "ellipsoid"):
        ext = np.abs(r) @ np.array(s[:3])
    elif kind in ("cylinder", "capsule"):
        axis = np.abs(r[:, 2])
        half = s[1] + (s[0] if kind == "capsule" else 0.0)
        ext = axis * half + s[0] * np.sqrt(np.clip(1.0 - axis ** 2, 0.0, 1.0))
    elif kind == "sphere":
        ext = np.full(3, s[0])
    else:
        raise ValueError(f"geom type {kind!r} has no footprint: use box, cylinder, capsule, ellipsoid or sphere")
    p = np.asarray(pos, float)
    lo, hi = (p - ext).tolist(), (p + ext).tolist()
    return Footprint(lo[0], lo[1], hi[0], hi[1], lo[2], hi[2])


def rotation(euler: Sequence[float] | None = None, zaxis: Sequence[float] | None = None) -> np.ndarray:
    """World-from-geom rotation of an MJCF orientation: `euler` (rad, MuJoCo's default intrinsic
    x-y-z sequence) or `zaxis` (the minimal rotation taking +z to it); identity if neither."""
    if zaxis is not None:
        z = np.asarray(zaxis, float) / np.linalg.norm(zaxis)
        v, c = np.cross([0.0, 0.0, 1.0], z), float(z[2])
        if np.linalg.norm(v) < 1e-12:
            return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
        k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        return np.eye(3) + k + k @ k / (1.0 + c)  # Rodrigues for the rotation taking +z to z
    if euler is None:
        return np.eye(3)
    a, b, g = (float(v) for v in euler)
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rz = np.array([[math.cos(g), -math.sin(g), 0], [math.sin(g), math.cos(g), 0], [0, 0, 1]])
    return rx @ ry @ rz


@dataclass(frozen=True)
class Segments:
    """The straight pieces of some polylines (routes): starts `a` and ends `b`, each (S, 2) m."""

    a: np.ndarray
    b: np.ndarray

    @classmethod
    def of(cls, polylines: Iterable[np.ndarray]) -> Segments:
        """All segments of the polylines (each (K, 2), K >= 2)."""
        pts = [np.asarray(p, float) for p in polylines]
        if not pts:
            return cls(np.zeros((0, 2)), np.zeros((0, 2)))
        return cls(np.vstack([p[:-1] for p in pts]), np.vstack([p[1:] for p in pts]))

    def near(self, rect: Sequence[float], margin: float) -> Segments:
        """The segments whose bounding boxes come within `margin` m of rect (x0, y0, x1, y1): the
        only ones that can be closer than `margin` to anything inside it."""
        lo, hi = np.minimum(self.a, self.b), np.maximum(self.a, self.b)
        keep = ((lo[:, 0] <= rect[2] + margin) & (hi[:, 0] >= rect[0] - margin)
                & (lo[:, 1] <= rect[3] + margin) & (hi[:, 1] >= rect[1] - margin))
        return Segments(self.a[keep], self.b[keep])


def rect_segments_distance(rect: Sequence[float], segs: Segments) -> float:
    """Least distance (m) between the rectangle (x0, y0, x1, y1) and any of the segments: 0 where
    one touches or crosses it, inf for no segments. Exact: two disjoint convex sets are closest at
    a vertex of one of them."""
    if len(segs.a) == 0:
        return math.inf
    x0, y0, x1, y1 = (float(v) for v in rect)
    a, b = segs.a, segs.b
    if _segments_cross_rect(a, b, (x0, y0, x1, y1)).any():
        return 0.0
    ends = np.vstack([a, b])
    dx = np.maximum(np.maximum(x0 - ends[:, 0], ends[:, 0] - x1), 0.0)
    dy = np.maximum(np.maximum(y0 - ends[:, 1], ends[:, 1] - y1), 0.0)
    best = float(np.hypot(dx, dy).min())
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    ab = b - a
    len2 = np.maximum((ab ** 2).sum(1), 1e-12)
    t = np.clip(((corners[:, None, :] - a[None]) * ab[None]).sum(-1) / len2[None], 0.0, 1.0)
    foot = a[None] + t[..., None] * ab[None]
    return min(best, float(np.sqrt(((corners[:, None, :] - foot) ** 2).sum(-1)).min()))


def rect_polyline_distance(rect: Sequence[float], polyline: np.ndarray) -> float:
    """Least distance (m) between the rectangle (x0, y0, x1, y1) and the polyline (K, 2)."""
    return rect_segments_distance(rect, Segments.of([polyline]))


def _segments_cross_rect(a: np.ndarray, b: np.ndarray, rect: tuple[float, float, float, float]) -> np.ndarray:
    """Whether each segment a[i] -> b[i] meets the rectangle (Liang-Barsky clipping)."""
    x0, y0, x1, y1 = rect
    d = b - a
    t_lo, t_hi = np.zeros(len(a)), np.ones(len(a))
    ok = np.ones(len(a), bool)
    for p, q in ((-d[:, 0], a[:, 0] - x0), (d[:, 0], x1 - a[:, 0]), (-d[:, 1], a[:, 1] - y0), (d[:, 1], y1 - a[:, 1])):
        parallel = np.abs(p) < 1e-12
        ok &= ~(parallel & (q < 0))
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(parallel, 0.0, q / np.where(parallel, 1.0, p))
        t_lo = np.where(~parallel & (p < 0), np.maximum(t_lo, r), t_lo)
        t_hi = np.where(~parallel & (p > 0), np.minimum(t_hi, r), t_hi)
    return ok & (t_lo <= t_hi)


def route_distance(fp: Footprint, routes: Segments | Iterable[np.ndarray]) -> float:
    """Least distance (m) from the footprint's rectangle to the routes: polylines (each (K, 2)) or
    their Segments."""
    segs = routes if isinstance(routes, Segments) else Segments.of(routes)
    return rect_segments_distance(fp.rect, segs)


def as_array(fps: Iterable[Footprint]) -> np.ndarray:
    """Footprints as an (N, 6) array of (x0, y0, x1, y1, z0, z1) rows, for `overlapping`."""
    rows = [(f.x0, f.y0, f.x1, f.y1, f.z0, f.z1) for f in fps]
    return np.array(rows, float).reshape(-1, 6)


def overlapping(fp: Footprint, boxes: np.ndarray, gap: float = 0.0) -> np.ndarray:
    """Which rows of `boxes` (as_array) meet `fp` grown by `gap` m horizontally (heights must
    overlap too): a boolean mask."""
    g = fp.grown(gap)
    b = boxes
    return ((g.x0 < b[:, 2]) & (b[:, 0] < g.x1) & (g.y0 < b[:, 3]) & (b[:, 1] < g.y1)
            & (fp.z0 < b[:, 5]) & (b[:, 4] < fp.z1))


def overlaps(fp: Footprint, others: Iterable[Footprint] | np.ndarray, gap: float = 0.0) -> bool:
    """Whether `fp`, grown by `gap` m horizontally, meets any of `others` (Footprints or an
    as_array array; heights must overlap too)."""
    boxes = others if isinstance(others, np.ndarray) else as_array(others)
    return bool(overlapping(fp, boxes, gap).any())


def is_free(fp: Footprint, obstacles: Iterable[Footprint] | np.ndarray, routes: Segments | Iterable[np.ndarray],
            clearance: float = ROUTE_CLEARANCE, gap: float = 0.3,
            within: tuple[float, float, float, float] | None = None) -> bool:
    """True when `fp` lies inside `within` (x0, y0, x1, y1) if given, keeps `clearance` m from every
    route (polylines or Segments) and `gap` m from every obstacle (Footprints or an as_array array)."""
    if within is not None and not (within[0] <= fp.x0 and fp.x1 <= within[2] and within[1] <= fp.y0
                                   and fp.y1 <= within[3]):
        return False
    return route_distance(fp, routes) >= clearance and not overlaps(fp, obstacles, gap)


def nearest_direction(xy: np.ndarray, segs: Segments) -> np.ndarray:
    """Heading (rad) of the segment nearest each point of `xy` (N, 2): how an object parked beside
    a road is turned."""
    p = np.asarray(xy, float)[:, None, :]
    a, ab = segs.a[None], (segs.b - segs.a)[None]
    t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab ** 2).sum(-1), 1e-12), 0.0, 1.0)
    k = np.argmin(np.linalg.norm(a + t[..., None] * ab - p, axis=-1), axis=1)
    d = segs.b[k] - segs.a[k]
    return np.arctan2(d[:, 1], d[:, 0])


def find_spot(rng: np.random.Generator, within: Sequence[float], half: tuple[float, float], height: float,
              obstacles: np.ndarray, routes: Segments, clearance: float = ROUTE_CLEARANCE, band: float = math.inf,
              gap: float = 0.5, movable: np.ndarray | None = None, away_from: Sequence[float] | None = None,
              min_move: float = 4.0, along: Segments | None = None,
              tries: int = 600) -> tuple[tuple[float, float], float, list[int]] | None:
    """A free spot for a rectangle of half sizes `half` (along, across) m and `height` m, turned
    parallel to the nearest segment of `along` (default: the routes): ((x, y), yaw, indices of the
    `movable` obstacles it needs cleared), or None when none of `tries` uniform random points of
    `within` (x0, y0, x1, y1) works. Free means inside `within`, `gap` m from every obstacle row
    (as_array) not marked `movable`, between `clearance` and `clearance + band` m from the routes,
    and at least `min_move` m from `away_from` if given."""
    x0, y0, x1, y1 = within
    xy = np.column_stack([rng.uniform(x0, x1, tries), rng.uniform(y0, y1, tries)])
    along = routes if along is None else along
    yaw = nearest_direction(xy, along) if len(along.a) else np.zeros(tries)
    c, s = np.abs(np.cos(yaw)), np.abs(np.sin(yaw))
    ext = np.column_stack([c * half[0] + s * half[1], s * half[0] + c * half[1]])
    lo, hi = xy - ext, xy + ext
    ok = (lo[:, 0] >= x0) & (lo[:, 1] >= y0) & (hi[:, 0] <= x1) & (hi[:, 1] <= y1)
    if away_from is not None:
        ok &= np.hypot(*(xy - np.asarray(away_from, float)).T) >= min_move
    b = obstacles
    hit = ((lo[:, None, 0] - gap < b[None, :, 2]) & (b[None, :, 0] < hi[:, None, 0] + gap)
           & (lo[:, None, 1] - gap < b[None, :, 3]) & (b[None, :, 1] < hi[:, None, 1] + gap)
           & (b[None, :, 4] < height) & (0.0 < b[None, :, 5]))
    fixed = ~movable if movable is not None else np.ones(len(b), bool)
    ok &= ~(hit & fixed[None]).any(axis=1)
    for i in np.flatnonzero(ok):
        fp = Footprint(lo[i, 0], lo[i, 1], hi[i, 0], hi[i, 1], 0.0, height)
        if clearance <= route_distance(fp, routes) <= clearance + band:
            return (float(xy[i, 0]), float(xy[i, 1])), float(yaw[i]), [int(j) for j in np.flatnonzero(hit[i])]
    return None
