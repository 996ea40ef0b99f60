"""Routes as polylines: arc length, interpolation and projection of a point onto the path.

Pure numpy. Used for teach routes given as waypoints and for the recorded (taught) path that
lateral error is measured against.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


_CHUNK = 256  # query points projected at a time


@dataclass(frozen=True)
class Route:
    """A planar polyline in the world frame (metres). `closed` joins the last point to the first."""

    points: np.ndarray  # (K, 2)
    closed: bool

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ValueError(f"route points must be (K>=2, 2), got {pts.shape}")
        object.__setattr__(self, "points", pts)

    @property
    def vertices(self) -> np.ndarray:
        """Polyline vertices including the closing vertex for a closed route."""
        return np.vstack([self.points, self.points[:1]]) if self.closed else self.points

    @property
    def cumulative(self) -> np.ndarray:
        """Arc length (m) at each vertex of `vertices`."""
        seg = np.linalg.norm(np.diff(self.vertices, axis=0), axis=1)
        return np.concatenate([[0.0], np.cumsum(seg)])

    @property
    def length(self) -> float:
        return float(self.cumulative[-1])

    def digest(self) -> str:
        """A short identity of the route (its points to the millimetre, and whether it is closed):
        a teach map records it, so it is not repeated on another route."""
        import hashlib

        data = np.round(self.points, 3).astype("<f8").tobytes() + bytes([self.closed])
        return hashlib.sha256(data).hexdigest()[:16]

    def point_at(self, s: float | np.ndarray) -> np.ndarray:
        """Point(s) at arc length s (wrapped modulo the length for a closed route, clipped otherwise)."""
        s = np.asarray(s, dtype=float)
        s = np.mod(s, self.length) if self.closed else np.clip(s, 0.0, self.length)
        cum, v = self.cumulative, self.vertices
        return np.stack([np.interp(s, cum, v[:, 0]), np.interp(s, cum, v[:, 1])], axis=-1)

    def heading_at(self, s: float) -> float:
        """Direction of travel (rad) of the segment containing arc length s."""
        cum, v = self.cumulative, self.vertices
        s = float(np.mod(s, self.length)) if self.closed else float(np.clip(s, 0.0, self.length))
        i = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(v) - 2))
        d = v[i + 1] - v[i]
        return float(np.arctan2(d[1], d[0]))

    def offset(self, left_m: float) -> Route:
        """The same route `left_m` m to the left of the direction of travel (negative: right):
        each vertex moved along the bisector of its two segments' normals, scaled so that both
        segments stay `left_m` away (a mitred corner); the ends of an open route move along their
        segment's normal."""
        v = self.points
        n = len(v)
        d = np.diff(self.vertices, axis=0)
        normals = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
        if self.closed:
            before, after = normals[np.arange(n) - 1], normals[np.arange(n)]
        else:
            before = np.vstack([normals[:1], normals])
            after = np.vstack([normals, normals[-1:]])
        bis = before + after
        cos_half = np.maximum(np.sum(bis / np.maximum(np.linalg.norm(bis, axis=1, keepdims=True), 1e-12) * after,
                                     axis=1), 0.2)  # at most 5x the offset at a hairpin
        bis = bis / np.maximum(np.linalg.norm(bis, axis=1, keepdims=True), 1e-12) / cos_half[:, None]
        return Route(v + left_m * bis, self.closed)

    def project(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closest point on the polyline for each query point.

        Returns (s, signed lateral distance): s the arc length of the foot point (m), the distance
        positive to the left of the direction of travel. Works for (2,) or (P, 2) input.
        """
        q = np.atleast_2d(np.asarray(xy, dtype=float))
        v = self.vertices
        a, ab = v[:-1], np.diff(v, axis=0)
        len2 = np.maximum((ab ** 2).sum(1), 1e-12)
        s, lateral = np.empty(len(q)), np.empty(len(q))
        # points x segments at a time would be ~100 MB for a teach run against its own path: chunk
        for lo in range(0, len(q), _CHUNK):
            c = q[lo:lo + _CHUNK]
            t = np.clip(((c[:, None, :] - a[None]) * ab[None]).sum(-1) / len2[None], 0.0, 1.0)
            foot = a[None] + t[..., None] * ab[None]
            d2 = ((c[:, None, :] - foot) ** 2).sum(-1)
            k = np.argmin(d2, axis=1)
            rows = np.arange(len(c))
            s[lo:lo + len(c)] = self.cumulative[k] + t[rows, k] * np.sqrt(len2[k])
            rel = c - foot[rows, k]
            cross = ab[k, 0] * rel[:, 1] - ab[k, 1] * rel[:, 0]
            lateral[lo:lo + len(c)] = np.sign(cross) * np.sqrt(d2[rows, k])
        if np.ndim(xy) == 1:
            return s[:1], lateral[:1]
        return s, lateral

    def project_near(self, xy, s_ref: float, window: float) -> float:
        """Arc length (m) of the closest point to `xy` among the parts of the route within
        `window` m of arc of `s_ref` (circularly on a closed route): where the route crosses or
        passes near itself, the branch being driven, not the nearest one."""
        q = np.asarray(xy, dtype=float).reshape(2)
        v, cum = self.vertices, self.cumulative
        n = len(cum) - 1  # segments

        def segments(lo: float, hi: float) -> np.ndarray:  # those overlapping [lo, hi] (within [0, L])
            i0 = max(0, int(np.searchsorted(cum, lo, side="right")) - 1)
            i1 = min(n, int(np.searchsorted(cum, hi, side="left")))
            return np.arange(i0, max(i1, i0 + 1))

        if self.closed:
            L = self.length
            ref = float(np.mod(s_ref, L))
            if window >= L / 2:
                near = np.arange(n)
            else:
                parts = [segments(max(0.0, ref - window), min(L, ref + window))]
                if ref - window < 0:
                    parts.append(segments(L + ref - window, L))
                if ref + window > L:
                    parts.append(segments(0.0, ref + window - L))
                near = np.unique(np.concatenate(parts))
        else:
            near = segments(s_ref - window, s_ref + window)
        a, ab = v[near], v[near + 1] - v[near]
        len2 = np.maximum((ab ** 2).sum(1), 1e-12)
        t = np.clip(((q - a) * ab).sum(1) / len2, 0.0, 1.0)
        d2 = ((q - (a + t[:, None] * ab)) ** 2).sum(1)
        j = int(np.argmin(d2))
        return float(cum[near[j]] + t[j] * np.sqrt(len2[j]))


class RouteProgress:
    """Unwrapped progress (m) along a route from successive positions, robust to a loop's seam:
    it keeps counting up lap after lap (and down when driving backwards). Each position is
    projected onto the part of the route within `window_m` m of arc of the previous one, so where
    a route crosses itself (a figure-eight) or doubles back near itself the progress stays on the
    branch being driven; a move of more than `jump_m` m between two positions (a teleport, a
    kidnap) is projected onto the whole route instead. Defaults 3 m and 1 m: a robot at 1 m/s
    updated at 5 Hz moves 0.2 m between positions."""

    def __init__(self, route: Route, xy, value: float = 0.0, window_m: float = 3.0, jump_m: float = 1.0) -> None:
        """Start at position `xy` (m) with progress `value` (m; default 0)."""
        self.route, self.window_m, self.jump_m = route, float(window_m), float(jump_m)
        self._xy = np.asarray(xy, dtype=float).reshape(2)
        self._s = float(route.project(self._xy)[0][0])
        self.value = float(value)

    def update(self, xy) -> float:
        """Advance with a new position (m); returns the progress since the first position."""
        xy = np.asarray(xy, dtype=float).reshape(2)
        if np.linalg.norm(xy - self._xy) > self.jump_m:
            s = float(self.route.project(xy)[0][0])
        else:
            s = self.route.project_near(xy, self._s, self.window_m)
        self._xy = xy
        ds = s - self._s
        if self.route.closed:
            L = self.route.length
            ds = (ds + L / 2) % L - L / 2
        self._s = s
        self.value += ds
        return self.value
