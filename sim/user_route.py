"""The user's own route on any scene: the `[route]` table of a scenario (issue 9, item 3).

    [route]
    waypoints = [[-5.5, -4.0], [-5.5, -1.0], [5.5, -4.0], [5.5, -1.0]]   # x, y (m), world frame
    closed = true          # a loop (the last waypoint joins the first); false: an open route
    corner_radius = 1.0    # round each corner with an arc of this radius (m); 0: sharp corners
    clearance_m = 0.35     # the robot's half-width plus a margin: how far the route keeps from obstacles

The robot starts at the first waypoint facing the second (with rounded corners: where the first
waypoint's arc ends). The route replaces the scene's
own and is checked against the scene as built, before anything runs: every waypoint on the
scene's floor, no segment through an obstacle, and every segment `clearance_m` clear of them
(rays cast along the segment and at that distance either side of it, 0.25 m and 0.5 m above the
ground); an error names the offending waypoint or segment and what it hits. Visual-only geoms
(posters, lamps: no collision) and the ground itself are not obstacles.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from nav.errors import ConfigError
from nav.types import Pose2D
from scenes.route import Route
from scenes.spec import SceneSpec

RAY_HEIGHTS_M = (0.25, 0.5)
"""Heights above the ground of the obstacle rays: the robot's chassis and its camera."""


@dataclass(frozen=True)
class RouteConfig:
    """A route given as waypoints (see the module docstring). Defaults: closed, sharp corners,
    0.35 m clearance (half the Husky-sized robot's 0.67 m width, rounded up)."""

    waypoints: tuple[tuple[float, float], ...] = ()
    closed: bool = True
    corner_radius: float = 0.0
    clearance_m: float = 0.35

    def __post_init__(self) -> None:
        pts = self.waypoints
        need = 3 if self.closed else 2
        if len(pts) < need:
            raise ConfigError(f"route.waypoints has {len(pts)} points: a {'closed' if self.closed else 'open'} "
                              f"route needs at least {need} ([[x, y], ...], metres)")
        for i, p in enumerate(pts):
            if len(p) != 2 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in p):
                raise ConfigError(f"route.waypoints[{i}] = {p!r}: give [x, y], two finite numbers (m)")
        n = len(pts)
        for i in range(n if self.closed else n - 1):
            a, b = np.asarray(pts[i], float), np.asarray(pts[(i + 1) % n], float)
            if np.linalg.norm(b - a) < 0.05:
                raise ConfigError(f"route.waypoints[{i}] and [{(i + 1) % n}] are {np.linalg.norm(b - a):.3f} m apart: "
                                  f"remove one (consecutive waypoints at least 0.05 m apart)")
        for name in ("corner_radius", "clearance_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"route.{name} = {v!r} is invalid: it must be a finite number >= 0 (m)")

    def route(self) -> Route:
        """The route: the waypoints, each corner rounded by `corner_radius` (arcs sampled every
        0.1 m; a radius too large for a corner's segments is reduced to fit)."""
        pts = np.asarray(self.waypoints, dtype=float)
        if self.corner_radius <= 0:
            return Route(pts, self.closed)
        n = len(pts)
        arcs = [[pts[i]] if not self.closed and i in (0, n - 1) else
                _fillet(pts[i - 1], pts[i], pts[(i + 1) % n], self.corner_radius) for i in range(n)]
        if self.closed:  # begin just past the first waypoint's arc, facing the second waypoint
            arcs = [arcs[0][-1:]] + arcs[1:] + [arcs[0][:-1]]
        return Route(np.asarray([p for arc in arcs for p in arc]), self.closed)


def _fillet(prev: np.ndarray, p: np.ndarray, nxt: np.ndarray, radius: float) -> list[np.ndarray]:
    """The corner at `p` replaced by an arc tangent to both segments."""
    u1, u2 = p - prev, nxt - p
    l1, l2 = np.linalg.norm(u1), np.linalg.norm(u2)
    u1, u2 = u1 / l1, u2 / l2
    turn = math.atan2(u1[0] * u2[1] - u1[1] * u2[0], float(u1 @ u2))  # signed, left positive
    if abs(turn) < 1e-3 or abs(abs(turn) - math.pi) < 1e-3:
        return [p]
    d = min(radius * math.tan(abs(turn) / 2), 0.45 * min(l1, l2))  # tangent length, fitted to the segments
    r = d / math.tan(abs(turn) / 2)
    side = 1.0 if turn > 0 else -1.0
    normal = side * np.array([-u1[1], u1[0]])  # towards the arc's centre
    start = p - u1 * d
    centre = start + normal * r
    a0 = math.atan2(start[1] - centre[1], start[0] - centre[0])
    k = max(2, int(math.ceil(r * abs(turn) / 0.1)) + 1)
    angles = a0 + side * np.linspace(0.0, abs(turn), k)
    return [centre + r * np.array([math.cos(a), math.sin(a)]) for a in angles]


def apply_route(spec: SceneSpec, config: RouteConfig, source: str = "scenario", check: bool = True) -> SceneSpec:
    """Make `config` the scene's route, the robot starting at its start facing along it, after
    checking it against the scene (see the module docstring) unless `check` is False (it was
    checked already). Returns `spec`, changed in place."""
    if check:
        check_route(spec, config, source)
    route = config.route()
    spec.route = route
    x, y = route.point_at(0.0)
    spec.start = Pose2D(float(x), float(y), float(route.heading_at(0.0)))
    return spec


def check_route(spec: SceneSpec, config: RouteConfig, source: str = "scenario") -> None:
    """ConfigError naming the waypoint or segment that leaves the floor, or runs into or within
    `clearance_m` of an obstacle of the scene as built."""
    model = mujoco.MjModel.from_xml_string(spec.mjcf.to_xml_string(), spec.mjcf.get_assets())
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    ground = {i for i in range(model.ngeom) if int(model.geom_type[i]) in (int(mujoco.mjtGeom.mjGEOM_PLANE),
                                                                           int(mujoco.mjtGeom.mjGEOM_HFIELD))}
    solid = np.array([(model.geom_contype[i] or model.geom_conaffinity[i]) and i not in ground
                      for i in range(model.ngeom)])
    pts = np.asarray(config.waypoints, dtype=float)
    where = f"{source}: route"
    for i, p in enumerate(pts):
        if _ground_z(model, data, ground, p) is None:
            raise ConfigError(f"{where}.waypoints[{i}] = ({p[0]:g}, {p[1]:g}) is off the scene's floor "
                              f"({spec.name!r}): move it inside the scene")
    n = len(pts)
    for i in range(n if config.closed else n - 1):
        j = (i + 1) % n
        a, b = pts[i], pts[j]
        length = float(np.linalg.norm(b - a))
        u = (b - a) / length
        normal = np.array([-u[1], u[0]])
        for lateral in (0.0, -config.clearance_m, config.clearance_m):
            for h in RAY_HEIGHTS_M:
                start = a + lateral * normal
                z = _ground_z(model, data, ground, start)
                hit = _first_solid(model, data, solid, np.array([*start, (z or 0.0) + h]), np.array([*u, 0.0]),
                                   length)
                if hit is not None:
                    geom, dist = hit
                    at = start + dist * u
                    what = "passes through" if lateral == 0.0 else f"passes within {config.clearance_m:g} m of"
                    raise ConfigError(
                        f"{where}: the segment from waypoints[{i}] ({a[0]:g}, {a[1]:g}) to [{j}] ({b[0]:g}, {b[1]:g}) "
                        f"{what} geom {model.geom(geom).name or geom!r} at ({at[0]:.2f}, {at[1]:.2f}): move the "
                        f"waypoints clear of it (route.clearance_m = {config.clearance_m:g})")


def _ground_z(model, data, ground: set[int], xy: np.ndarray) -> float | None:
    """Height of the floor under (x, y), or None where no floor geom is (a plane's size bounds it)."""
    top, down = np.array([xy[0], xy[1], 50.0]), np.array([0.0, 0.0, -1.0])
    best = None
    for g in ground:
        if int(model.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_HFIELD):
            dist = mujoco.mj_rayHfield(model, data, g, top, down)
            z = 50.0 - dist if dist >= 0 else None
        else:
            local = data.geom_xmat[g].reshape(3, 3).T @ (np.array([xy[0], xy[1], 0.0]) - data.geom_xpos[g])
            size = model.geom_size[g]
            inside = (size[0] <= 0 or abs(local[0]) <= size[0]) and (size[1] <= 0 or abs(local[1]) <= size[1])
            z = float(data.geom_xpos[g][2]) if inside else None
        if z is not None:
            best = z if best is None else max(best, z)
    return best


def _first_solid(model, data, solid: np.ndarray, origin: np.ndarray, direction: np.ndarray,
                 length: float) -> tuple[int, float] | None:
    """The first solid geom a ray meets within `length` m, and its distance; visual-only geoms and
    the ground are passed through."""
    geomid = np.zeros(1, dtype=np.int32)
    travelled = 0.0
    for _ in range(64):
        dist = mujoco.mj_ray(model, data, origin + travelled * direction, direction, None, 1, -1, geomid)
        if dist < 0 or travelled + dist > length:
            return None
        if solid[geomid[0]]:
            return int(geomid[0]), travelled + dist
        travelled += dist + 1e-4
    return None
