"""Repeat phase in closed loop: observe -> navigator.step -> apply -> advance, with a per-step log.

The harness (not the navigator) uses ground truth to know when the laps are done and to log the
pose for the metrics; the navigator sees only frames (image, odometry, time). Observers (e.g. the
DSL diagnoser) see each frame after the navigator has decided and never steer: a run with and
without them drives the same trajectory.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from collections.abc import Mapping
from typing import Any

import numpy as np

from nav.types import Command, Navigator, Observer
from scenes.route import Route, RouteProgress
from nav.progress import progress_bar
from sim.world import World


@dataclass(frozen=True)
class RepeatConfig:
    """Laps to repeat, the navigator's decision rate (Hz; SSM-Nav decides at ~4 Hz, ~250 ms) and a
    timeout as a multiple of the nominal time at `nominal_speed`."""

    laps: int = 3
    control_hz: float = 5.0
    nominal_speed: float = 0.35
    timeout_factor: float = 3.0


@dataclass
class EpisodeLog:
    """Per-step record of a repeat: ground truth, the navigator's telemetry and command, timings."""

    t: list[float] = field(default_factory=list)
    gt: list[tuple[float, float, float]] = field(default_factory=list)
    progress: list[float] = field(default_factory=list)  # ground-truth arc length along the taught path, unwrapped
    cmd: list[tuple[float, float]] = field(default_factory=list)
    telemetry: list[dict[str, Any]] = field(default_factory=list)
    step_ms: list[float] = field(default_factory=list)
    timed_out: bool = False
    final_progress: float = 0.0  # progress when the loop stopped (after the last logged step)
    observed: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    """Per observer (by name), its telemetry at every step."""
    observer_outputs: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Per observer, what its `finish()` returned."""
    observer_ms: list[float] = field(default_factory=list)
    """Wall time (ms) of all observers at each step (not in step_ms)."""

    def arrays(self) -> dict[str, np.ndarray]:
        """The log as arrays (for npz artifacts and metrics)."""
        tel = self.telemetry
        out = {"t": np.asarray(self.t), "gt": np.asarray(self.gt), "progress": np.asarray(self.progress),
               "cmd": np.asarray(self.cmd), "step_ms": np.asarray(self.step_ms)}
        for key in ("estimate_m", "keyframe", "offset_px", "match_score", "localised", "resets"):
            out[key] = np.asarray([d.get(key, np.nan) for d in tel], dtype=float)
        return out


def repeat(world: World, navigator: Navigator, taught_path: Route, config: RepeatConfig = RepeatConfig(),
           show_progress: bool = True, observers: Mapping[str, Observer] | None = None) -> EpisodeLog:
    """Run the navigator from the world's current pose until `config.laps` laps of the taught path
    are covered (by ground truth) or the timeout passes. Each of `observers` (by name) sees every
    frame the navigator saw, after its command was applied."""
    observers = dict(observers or {})
    log = EpisodeLog(observed={name: [] for name in observers})
    dt = 1.0 / config.control_hz
    goal = config.laps * taught_path.length if taught_path.closed else taught_path.length - 0.05
    timeout = config.timeout_factor * goal / config.nominal_speed
    p0 = world.pose()
    tracker = RouteProgress(taught_path, (p0.x, p0.y))
    with progress_bar(show_progress) as bar:
        task = bar.add_task("repeat", total=goal)
        while True:
            pose = world.pose()
            prog = tracker.update((pose.x, pose.y))
            log.final_progress = prog
            if prog >= goal:
                break
            if world.t >= timeout:
                log.timed_out = True
                break
            world.perturb(prog)
            pose = world.pose()  # a perturbation may have moved the robot
            prog = tracker.update((pose.x, pose.y))
            t0 = time.perf_counter()
            frame = world.observe()
            cmd = navigator.step(frame)
            world.apply(cmd)
            world.advance(dt)
            log.step_ms.append((time.perf_counter() - t0) * 1e3)
            log.t.append(frame.t)
            log.gt.append((pose.x, pose.y, pose.yaw))
            log.progress.append(prog)
            log.cmd.append((cmd.v, cmd.omega))
            log.telemetry.append(navigator.telemetry())
            if observers:
                log.observer_ms.append(observe_all(observers, frame, log.observed))
            bar.update(task, completed=max(0.0, min(goal, prog)))
    world.apply(Command(0.0, 0.0))
    log.observer_outputs = {name: obs.finish() for name, obs in observers.items()}
    return log


def observe_all(observers: Mapping[str, Observer], frame, logs: dict[str, list[dict[str, Any]]]) -> float:
    """Show `frame` to every observer and log its telemetry; returns their wall time (ms)."""
    t0 = time.perf_counter()
    for name, obs in observers.items():
        obs.observe(frame)
        logs[name].append(obs.telemetry())
    return (time.perf_counter() - t0) * 1e3
