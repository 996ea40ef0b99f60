"""Repeat phase in closed loop: observe -> navigator.step -> apply -> advance, with a per-step log.

The harness (not the navigator) uses ground truth to know when the laps are done and to log the
pose for the metrics; the navigator sees only frames (image, odometry, time). Observers (e.g. the
DSL diagnoser) see each frame after the navigator has decided, or frames of their own camera at
their own rate (`RepeatConfig.observe_hz`), and never steer: a run with and without them drives
the same trajectory. A navigator lost too long can be stopped or handed to a safety driver
(`give_up_s`, `takeover_m`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from collections.abc import Mapping
from typing import Any

import numpy as np

from nav.errors import ConfigError
from nav.types import Command, Navigator, Observer
from scenes.route import Route, RouteProgress
from nav.progress import progress_bar
from sim.teleop import PursuitConfig, PurePursuit
from sim.world import World


@dataclass(frozen=True)
class RepeatConfig:
    """Laps to repeat, the navigator's decision rate (Hz; SSM-Nav decides at ~4 Hz, ~250 ms) and a
    timeout as a multiple of the nominal time at `nominal_speed`."""

    laps: int = 3
    control_hz: float = 5.0
    nominal_speed: float = 0.35
    timeout_factor: float = 3.0
    observe_hz: float | None = None
    """Rate (Hz) at which observers, if any, are shown frames of their own (the world's observer
    camera: `World(observer_camera=...)`), between the navigator's decisions; None (default): they
    see the navigator's own frames, one per decision."""
    give_up_s: float | None = None
    """Stop the run early (not completed: `EpisodeLog.gave_up`) once the navigator has reported
    itself not localised (telemetry "localised" false) for this long (s), or, with `takeover_m`,
    hand the robot to a safety driver; None (default): run on to the timeout."""
    takeover_m: float | None = None
    """With `give_up_s`: instead of stopping, a safety driver (pure pursuit on ground truth, as the
    teach's teleoperator, with `takeover_pursuit`) drives the robot back to the taught path and
    this far (m) along it from the nearest point, then hands it back to the navigator, which has
    seen no frame meanwhile (its next frame's odometry increments span the takeover). Each
    takeover is logged (`EpisodeLog.takeovers`); observers go on watching. None (default): stop."""
    takeover_pursuit: PursuitConfig = field(default_factory=PursuitConfig)
    """The safety driver's pure pursuit."""

    def __post_init__(self) -> None:
        if not (isinstance(self.laps, int) and not isinstance(self.laps, bool) and self.laps >= 1):
            raise ConfigError(f"laps = {self.laps!r} is invalid: repeat at least one lap (an integer >= 1)")
        for name in ("control_hz", "nominal_speed", "timeout_factor"):
            _check_positive(name, getattr(self, name))
        for name in ("observe_hz", "give_up_s", "takeover_m"):
            if getattr(self, name) is not None:
                _check_positive(name, getattr(self, name), " (or leave it out)")


def _check_positive(name: str, value: Any, alternative: str = "") -> None:
    """A ConfigError naming `name` unless `value` is a finite number > 0."""
    if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0):
        raise ConfigError(f"{name} = {value!r} is invalid: it must be a finite number > 0{alternative}")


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
    gave_up: bool = False
    """Stopped because the navigator stayed unlocalised for `RepeatConfig.give_up_s`."""
    takeovers: list[dict[str, float]] = field(default_factory=list)
    """Each safety-driver takeover (`RepeatConfig.takeover_m`): time (s) and progress (m) at its
    start and end."""
    driver: list[str] = field(default_factory=list)
    """Who drove each logged step: "navigator" or "safety" (a takeover's steps)."""
    final_progress: float = 0.0  # progress when the loop stopped (after the last logged step)
    observed: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    """Per observer (by name), its telemetry at every step."""
    observer_outputs: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Per observer, what its `finish()` returned."""
    observer_ms: list[float] = field(default_factory=list)
    """Wall time (ms) of all observers at each frame they saw (not in step_ms)."""
    observed_t: list[float] = field(default_factory=list)
    """Time (s) of each frame the observers saw."""
    observed_gt: list[tuple[float, float, float]] = field(default_factory=list)
    """Ground-truth pose (x, y, yaw) at each frame the observers saw, for the metrics."""

    def arrays(self) -> dict[str, np.ndarray]:
        """The log as arrays (for npz artifacts and metrics)."""
        tel = self.telemetry
        out = {"t": np.asarray(self.t), "gt": np.asarray(self.gt), "progress": np.asarray(self.progress),
               "cmd": np.asarray(self.cmd), "step_ms": np.asarray(self.step_ms)}
        for key in ("estimate_m", "keyframe", "offset_px", "match_score", "localised", "resets"):
            out[key] = np.asarray([d.get(key, np.nan) for d in tel], dtype=float)
        out["takeover"] = np.asarray([d == "safety" for d in self.driver], dtype=bool)
        return out


def repeat(world: World, navigator: Navigator, taught_path: Route, config: RepeatConfig = RepeatConfig(),
           show_progress: bool = True, observers: Mapping[str, Observer] | None = None) -> EpisodeLog:
    """Run the navigator from the world's current pose until `config.laps` laps of the taught path
    are covered (by ground truth) or the timeout passes. Each of `observers` (by name) sees every
    frame the navigator saw, after its command was applied, or, with `config.observe_hz`, frames
    of its own at that rate (the first with the navigator's first, the others between its decisions)."""
    observers = dict(observers or {})
    log = EpisodeLog(observed={name: [] for name in observers})
    dt = 1.0 / config.control_hz
    own_rate = bool(observers) and config.observe_hz is not None
    # the observers' own frames are scheduled on the physics clock, in whole physics steps
    obs_every = max(1, round(1.0 / (config.observe_hz * world.physics_dt))) if own_rate else 0
    next_obs = round(world.t / world.physics_dt)
    lost_since: float | None = None
    goal = config.laps * taught_path.length if taught_path.closed else taught_path.length - 0.05
    timeout = config.timeout_factor * goal / config.nominal_speed
    p0 = world.pose()
    tracker = RouteProgress(taught_path, (p0.x, p0.y))
    s0 = float(taught_path.project(np.array([p0.x, p0.y]))[0][0])
    takeover: dict[str, Any] | None = None  # the safety driver's state while it drives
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
            if (takeover is None and config.give_up_s is not None and lost_since is not None
                    and world.t - lost_since >= config.give_up_s):
                if config.takeover_m is None:
                    log.gave_up = True
                    break
                takeover = {"t_start": world.t, "progress_start": prog, "until": prog + config.takeover_m,
                            "pilot": PurePursuit(taught_path, config.takeover_pursuit, start_s=s0 + prog)}
            if takeover is not None and prog >= takeover["until"]:
                log.takeovers.append({"t_start": takeover["t_start"], "progress_start": takeover["progress_start"],
                                      "t_end": world.t, "progress_end": prog})
                takeover, lost_since = None, None
            world.perturb(prog)
            pose = world.pose()  # a perturbation may have moved the robot
            prog = tracker.update((pose.x, pose.y))
            t0 = time.perf_counter()
            t_step = world.t
            if takeover is None:
                frame = world.observe()
                cmd = navigator.step(frame)
            else:  # the navigator sees nothing; observers go on (a frame of theirs, at their rate or this one)
                frame = world.observe(for_observers=True) if observers and not own_rate else None
                cmd = takeover["pilot"].command(pose)
            world.apply(cmd)
            seen = len(log.observer_ms)
            if own_rate:
                next_obs = _advance_observed(world, dt, observers, log, next_obs, obs_every)
            else:
                world.advance(dt)
            log.step_ms.append((time.perf_counter() - t0) * 1e3 - sum(log.observer_ms[seen:]))
            log.t.append(t_step)
            log.gt.append((pose.x, pose.y, pose.yaw))
            log.progress.append(prog)
            log.cmd.append((cmd.v, cmd.omega))
            log.driver.append("navigator" if takeover is None else "safety")
            log.telemetry.append(navigator.telemetry() if takeover is None else {"takeover": True})
            if takeover is None:
                lost = not log.telemetry[-1].get("localised", True)
                lost_since = (lost_since if lost_since is not None else frame.t) if lost else None
            if observers and not own_rate:
                log.observer_ms.append(observe_all(observers, frame, log.observed))
                log.observed_t.append(t_step)
                log.observed_gt.append((pose.x, pose.y, pose.yaw))
            bar.update(task, completed=max(0.0, min(goal, prog)))
    world.apply(Command(0.0, 0.0))
    if takeover is not None:  # the run ended (goal or timeout) with the safety driver at the wheel
        log.takeovers.append({"t_start": takeover["t_start"], "progress_start": takeover["progress_start"],
                              "t_end": world.t, "progress_end": log.final_progress})
    log.observer_outputs = {name: obs.finish() for name, obs in observers.items()}
    return log


def _advance_observed(world: World, dt: float, observers: Mapping[str, Observer], log: EpisodeLog,
                      next_obs: int, every: int) -> int:
    """Advance the world by dt, stopping to show the observers a frame of their own at each physics
    step `next_obs`, `next_obs + every`, ... that falls in it; returns the next one to come. The
    physics is the same as one `world.advance(dt)`: MuJoCo's steps are only split."""
    step = round(world.t / world.physics_dt)
    end = step + max(1, round(dt / world.physics_dt))
    while next_obs < end:
        if next_obs > step:
            world.advance((next_obs - step) * world.physics_dt)
            step = next_obs
        pose = world.pose()
        log.observer_ms.append(observe_all(observers, world.observe(for_observers=True), log.observed))
        log.observed_t.append(world.t)
        log.observed_gt.append((pose.x, pose.y, pose.yaw))
        next_obs += every
    world.advance((end - step) * world.physics_dt)
    return next_obs


def observe_all(observers: Mapping[str, Observer], frame, logs: dict[str, list[dict[str, Any]]]) -> float:
    """Show `frame` to every observer and log its telemetry; returns their wall time (ms)."""
    t0 = time.perf_counter()
    for name, obs in observers.items():
        obs.observe(frame)
        logs[name].append(obs.telemetry())
    return (time.perf_counter() - t0) * 1e3
