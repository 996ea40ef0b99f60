"""Teach phase: the teleoperator drives the route once while keyframes are recorded into a TeachMap.

A keyframe is taken every `spacing` metres of odometric distance, and also after `turn_deg` of
odometric heading change, so that sharp corners (where the robot advances little and turns much)
are covered by views a few degrees apart.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from nav.errors import TeachMapError
from nav.teachmap import TeachMap
from nav.types import Command, Observer
from scenes.route import Route
from sim.closed_loop import observe_all
from nav.progress import progress_bar
from sim.teleop import PursuitConfig, PurePursuit
from sim.world import World


@dataclass(frozen=True)
class TeachConfig:
    """Keyframe spacing (m; Bear-Nav uses 0.2 m), extra keyframes per `turn_deg` of turning, the
    teleoperator's control rate (Hz) and its pure-pursuit settings."""

    spacing: float = 0.2
    turn_deg: float = 10.0
    control_hz: float = 20.0
    pursuit: PursuitConfig = field(default_factory=PursuitConfig)
    timeout_s: float = 600.0
    observe_hz: float = 5.0
    """Rate (Hz) at which observers, if any, are shown frames during the teach drive (a divisor of
    `control_hz`; their renders draw sensor noise from a stream of their own)."""

    def __post_init__(self) -> None:
        from sim.closed_loop import _check_positive

        for name in ("spacing", "turn_deg", "control_hz", "timeout_s", "observe_hz"):
            _check_positive(name, getattr(self, name))


@dataclass
class TeachResult:
    """The teach map (its ground truth in the map's evaluation extras) and the teach run's wall time."""

    teach_map: TeachMap
    wall_s: float = 0.0
    observed: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    """Per observer, its telemetry at each frame it saw."""
    observed_gt: list[tuple[float, float, float]] = field(default_factory=list)
    """Ground-truth pose (x, y, yaw) at each of those frames, for the metrics."""
    observer_outputs: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def path(self) -> Route:
        """The taught path: the teach run's ground truth, which lateral error refers to."""
        return taught_path(self.teach_map)[0]


def taught_on(scene) -> dict[str, str]:
    """Where a teach map is taught (or repeated): a scene spec's name, variant and route digest."""
    return {"scene": scene.name, "variant": scene.variant, "route": scene.route.digest()}


def taught_path(teach_map: TeachMap) -> tuple[Route, tuple[np.ndarray, np.ndarray]]:
    """The taught path (ground truth of the teach run, from the map's evaluation extras) and the
    mapping from the map's odometric distance to arc length along that path."""
    if "gt_xy" not in teach_map.extras or "odo_s" not in teach_map.extras:
        raise TeachMapError("teach map has no ground-truth extras (gt_xy, odo_s): it cannot be evaluated; "
                            "re-run `tnr teach` in this testbed")
    gt = teach_map.extras["gt_xy"]
    keep = _thin(gt, 0.02)
    path = Route(gt[keep], closed=teach_map.closed)
    # the path is made of these very poses: each one's arc length is its kept vertex's plus the
    # distance from it (< 2 cm), so a route that crosses itself never sends a pose to the other branch
    k = np.searchsorted(keep, np.arange(len(gt)), side="right") - 1
    s = path.cumulative[k] + np.linalg.norm(gt - gt[keep][k], axis=1)
    return path, (teach_map.extras["odo_s"], np.maximum.accumulate(s))


def teach(world: World, extractor, config: TeachConfig = TeachConfig(), show_progress: bool = True,
          observers: Mapping[str, Observer] | None = None) -> TeachResult:
    """Drive the scene's route with the teleoperator and record keyframes with `extractor`'s features.
    `observers` (by name) are shown a frame every 1 / `config.observe_hz` s; they never steer."""
    route = world.scene.route
    observers = dict(observers or {})
    observed: dict[str, list[dict[str, Any]]] = {name: [] for name in observers}
    observed_gt: list[tuple[float, float, float]] = []
    every = max(1, round(config.control_hz / config.observe_hz))
    step = 0
    pilot = PurePursuit(route, config.pursuit)
    dt = 1.0 / config.control_hz
    images, s_list, vel, kf_xy = [], [], [], []
    gt_xy, odo_s = [], []
    last_s, last_h = -math.inf, 0.0
    goal = route.length
    with progress_bar(show_progress) as bar:
        task = bar.add_task("teach", total=goal)
        while world.t < config.timeout_s:
            pose = world.pose()
            cmd = pilot.command(pose)
            odo = world.odometry
            gt_xy.append((pose.x, pose.y))
            odo_s.append(odo.distance)
            done = pilot.progress >= goal - (0.0 if route.closed else 0.05)
            if done:
                break
            if odo.distance - last_s >= config.spacing or abs(odo.heading - last_h) >= math.radians(config.turn_deg):
                rgb, _ = world.render()
                images.append(rgb)
                s_list.append(odo.distance)
                vel.append((cmd.v, cmd.omega))
                kf_xy.append((pose.x, pose.y, pose.yaw))
                last_s, last_h = odo.distance, odo.heading
            if observers and step % every == 0:
                observe_all(observers, world.observe(for_observers=True), observed)
                observed_gt.append((pose.x, pose.y, pose.yaw))
            step += 1
            world.apply(cmd)
            world.advance(dt)
            bar.update(task, completed=min(goal, pilot.progress))
    world.apply(Command(0.0, 0.0))
    globals_, spatials = extractor.batch(images)
    gt = np.asarray(gt_xy)
    L = float(odo_s[-1])
    kf = np.asarray(kf_xy)
    teach_map = TeachMap(
        s=np.asarray(s_list), global_desc=globals_.astype(np.float32), spatial=spatials.astype(np.float16),
        velocities=np.asarray(vel, dtype=np.float32), intrinsics=world.intrinsics, extractor=extractor.identity,
        route_length=L, closed=route.closed,
        extras={"keyframe_pose": kf, "gt_xy": gt, "odo_s": np.asarray(odo_s)},
        images=np.stack([cv2.cvtColor(im, cv2.COLOR_RGB2GRAY) for im in images]), taught_on=taught_on(world.scene))
    return TeachResult(teach_map, observed=observed, observed_gt=observed_gt,
                       observer_outputs={name: obs.finish() for name, obs in observers.items()})


def _thin(xy: np.ndarray, min_step: float) -> np.ndarray:
    """Indices of the points kept when consecutive points closer than `min_step` (m) are dropped,
    keeping the polyline's shape."""
    keep = [0]
    for i in range(1, len(xy)):
        if np.linalg.norm(xy[i] - xy[keep[-1]]) >= min_step:
            keep.append(i)
    return np.asarray(keep)
