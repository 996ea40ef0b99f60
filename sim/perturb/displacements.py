"""Displacements of the robot: a sideways push mid-repeat, an off-path start, a kidnap (SSM-Nav Figs. 7-8)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from nav.errors import ConfigError
from nav.types import Pose2D

from sim.perturb.base import Perturbation, _left, _number, _once, _rearm, _require, register

if TYPE_CHECKING:  # pragma: no cover
    from sim.world import World


# --- displacements (SSM-Nav Sec. IV-A-3..5, Figs. 7-8) --------------------------------------------

@register("sideways-push")
@dataclass(frozen=True)
class SidewaysPush(Perturbation):
    """A sudden lateral displacement (SSM-Nav Fig. 7, up to 0.8 m): once, when the ground-truth
    progress first reaches `at_m`, the robot is moved `distance_m` sideways, heading kept. The
    navigator is not told (the odometry does not see it)."""

    at_m: float = 12.0
    """Progress along the taught path (m) at which the push happens."""
    distance_m: float = 0.8
    """Sideways displacement (m): positive to the left of the robot's heading, negative to the right."""

    def __post_init__(self) -> None:
        _require(_number(self.at_m) and self.at_m >= 0.0, self, "at_m", self.at_m, "must be a distance >= 0 m")
        _require(_number(self.distance_m) and abs(self.distance_m) <= 3.0, self, "distance_m", self.distance_m,
                 "must be in [-3, 3] m (SSM-Nav pushes up to 0.8 m)")

    def on_reset(self, world, rng) -> None:
        _rearm(world, self)

    def on_step(self, world, t, s, rng) -> None:
        if s >= self.at_m and _once(world, self):
            p = world.pose()
            world.teleport(Pose2D(*_left(p, 0.0, self.distance_m), p.yaw))


@register("start-pose")
@dataclass(frozen=True)
class StartPose(Perturbation):
    """The repeat starts off the path (SSM-Nav Fig. 7, "starting location"): offsets relative to the
    scene's route at arc length `s_m`, in the route's frame there (along = direction of travel,
    lateral = to its left). Replaces the start pose at every reset."""

    lateral_m: float = 0.0
    """Offset to the left of the route (m; negative = right)."""
    along_m: float = 0.0
    """Offset along the direction of travel (m; negative = behind)."""
    heading_rad: float = 0.0
    """Heading relative to the route's direction (rad, counter-clockwise)."""
    s_m: float = 0.0
    """Arc length along the route (m) of the reference point."""

    def __post_init__(self) -> None:
        for f in ("lateral_m", "along_m", "heading_rad", "s_m"):
            v = getattr(self, f)
            _require(_number(v), self, f, v, "must be a finite number")
        for f in ("lateral_m", "along_m"):
            _require(abs(getattr(self, f)) <= 5.0, self, f, getattr(self, f), "must be within 5 m of the route")

    def pose(self, route) -> Pose2D:
        """The start pose (world frame) for `route` (a scenes.route.Route)."""
        x, y = route.point_at(self.s_m)
        ref = Pose2D(float(x), float(y), route.heading_at(self.s_m))
        return Pose2D(*_left(ref, self.along_m, self.lateral_m), ref.yaw + self.heading_rad)

    def on_reset(self, world, rng) -> None:
        world.teleport(self.pose(world.scene.route))


@register("kidnap")
@dataclass(frozen=True)
class Kidnap(Perturbation):
    """Robot kidnapping (SSM-Nav Fig. 8): once, at time `at_s` or at progress `at_m`, the robot is
    moved to the pose (x, y, yaw), or, with `random`, to a pose drawn from the world's generator on
    free floor near the route. The navigator is not told (the odometry keeps counting)."""

    at_s: float | None = None
    """Simulated time (s) of the kidnap; set this or `at_m`."""
    at_m: float | None = None
    """Progress along the taught path (m) of the kidnap; set this or `at_s`."""
    x: float | None = None
    """Target x (m, world frame); required unless `random`."""
    y: float | None = None
    """Target y (m, world frame); required unless `random`."""
    yaw: float | None = None
    """Target heading (rad); required unless `random`."""
    random: bool = False
    """Draw the target: a uniform position in the scene's regions within `max_route_distance_m` of
    the route and free of obstacles (contact check), a uniform heading."""
    max_route_distance_m: float = 1.0
    """For `random`: how far from the route (m) the robot may land."""

    def __post_init__(self) -> None:
        _require((self.at_s is None) != (self.at_m is None), self, "at_s", (self.at_s, self.at_m),
                 "or at_m (exactly one) must be set: when the kidnap happens (s or m)")
        when = self.at_s if self.at_m is None else self.at_m
        _require(_number(when) and when >= 0.0, self, "at_s" if self.at_m is None else "at_m", when, "must be >= 0")
        _require(isinstance(self.random, bool), self, "random", self.random, "must be true or false")
        if not self.random:
            for f in ("x", "y", "yaw"):
                v = getattr(self, f)
                _require(_number(v), self, f, v, "must be set (a number) unless random = true")
        _require(_number(self.max_route_distance_m) and self.max_route_distance_m > 0.0, self,
                 "max_route_distance_m", self.max_route_distance_m, "must be > 0 m")

    def on_reset(self, world, rng) -> None:
        _rearm(world, self)

    def on_step(self, world, t, s, rng) -> None:
        due = t >= self.at_s if self.at_m is None else s >= self.at_m
        if due and _once(world, self):
            world.teleport(self._draw(world, rng) if self.random else Pose2D(self.x, self.y, self.yaw))

    def _draw(self, world, rng: np.random.Generator) -> Pose2D:
        route, regions = world.scene.route, world.scene.regions
        if regions:
            r = np.array(list(regions.values()), float)
            lo, hi = r[:, :2].min(axis=0), r[:, 2:].max(axis=0)
        else:
            v = route.vertices
            lo, hi = v.min(axis=0) - self.max_route_distance_m, v.max(axis=0) + self.max_route_distance_m
        here = world.pose()
        for _ in range(500):
            xy = rng.uniform(lo + 0.5, hi - 0.5)  # half a robot's length from the room's bounds
            pose = Pose2D(float(xy[0]), float(xy[1]), float(rng.uniform(-np.pi, np.pi)))
            if abs(route.project(xy)[1][0]) <= self.max_route_distance_m and not robot_collides(world, pose):
                return pose
        world.teleport(here)
        raise ConfigError(f"kidnap.max_route_distance_m found no free pose within {self.max_route_distance_m} m of "
                          f"the route in 500 draws: raise it")


def robot_collides(world: World, pose: Pose2D) -> bool:
    """Whether the robot at `pose` touches a static geom other than a floor plane (it is left there)."""
    world.teleport(pose)
    m, d = world.model, world.data
    robot = m.body_rootid[m.jnt_bodyid[np.flatnonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_FREE)]]
    for c in d.contact[:d.ncon]:
        for a, b in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
            if (m.body_rootid[m.geom_bodyid[a]] in robot and m.geom_bodyid[b] == 0
                    and m.geom_type[b] != mujoco.mjtGeom.mjGEOM_PLANE):
                return True
    return False
