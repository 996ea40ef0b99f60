"""One trial end to end: teach (or load a teach map), repeat N laps with SSM-Nav, metrics, artifacts.

`run_trial` is what `make demo`, `tnr repeat` and the benchmarks call. Artifacts are written
atomically into `out_dir` only after the trial finished, so a failing trial never clobbers the
results of an earlier one.
"""
from __future__ import annotations

import json
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import scenes
from nav.atomic import atomic_write
from nav.bearnav import BearNavConfig
from nav.errors import TeachMapError
from nav.ssm_nav import SSMNavConfig
from nav.teachmap import TeachMap
from nav.types import Observer
from sim import metrics, report
from sim.closed_loop import EpisodeLog, RepeatConfig, repeat
from sim.navigators import make_navigator
from sim.perturb import Perturbation
from sim.robot import CameraConfig
from sim.teach import TeachConfig, TeachResult, taught_on, taught_path, teach
from sim.robot_check import RobotConfig
from sim.user_route import RouteConfig, apply_route
from sim.world import World


@dataclass(frozen=True)
class TrialConfig:
    """A teach-and-repeat trial: scene, camera, teach and repeat settings, navigator, seed."""

    scene: str = "lab"
    variant: str = "default"
    camera: CameraConfig = field(default_factory=lambda: CameraConfig(width=160, height=120, fovy_deg=45.0,
                                                                      auto_exposure=True))
    teach: TeachConfig = field(default_factory=TeachConfig)
    repeat: RepeatConfig = field(default_factory=RepeatConfig)
    nav: SSMNavConfig = field(default_factory=SSMNavConfig)
    bearnav: BearNavConfig = field(default_factory=BearNavConfig)
    navigator: str = "ssm-nav"
    """Which navigator repeats the route: a key of `sim.navigators.NAVIGATORS`."""
    teach_conditions: tuple[Perturbation, ...] = ()
    """Perturbations during the teach run (e.g. the lighting it was taught in)."""
    repeat_conditions: tuple[Perturbation, ...] = ()
    """Perturbations during the repeat run (lighting, domain shift, pushes, kidnaps, ...)."""
    seed: int = 0
    route: RouteConfig | None = None
    """The user's own route on the scene (`[route]` in a scenario: sim.user_route); None (default):
    the scene variant's route."""
    robot: RobotConfig | None = None
    """The user's own robot (`[robot]` in a scenario: sim.robot_check); None (default): the
    Husky-sized robot (sim.robot.husky_like)."""


def trial_scene(config: TrialConfig, offscreen: tuple[int, int] = (640, 480), check: bool = True):
    """The trial's scene as built: its variant, with the user's route when it has one (checked
    against the scene unless `check` is False)."""
    spec = scenes.build(config.scene, config.variant, offscreen=offscreen)
    return spec if config.route is None else apply_route(spec, config.route, check=check)


def default_extractor(config: TrialConfig):
    """The shipped feature extractor, set up for the trial's camera resolution."""
    from models.features import load_default

    return load_default(image_size=(config.camera.width, config.camera.height))


def make_world(config: TrialConfig, seed_offset: int = 0, conditions: tuple[Perturbation, ...] = ()) -> World:
    """A fresh world for the trial's scene and camera, under the given perturbations."""
    # the route was checked by run_trial (or the scenario's loading): not again for each world
    spec = trial_scene(config, offscreen=(max(640, config.camera.width), max(480, config.camera.height)),
                       check=False)
    robot = None if config.robot is None else config.robot.spec()
    return World(spec, robot=robot, camera=config.camera, seed=config.seed + seed_offset, perturbations=conditions)


def run_teach(config: TrialConfig, extractor, show_progress: bool = True,
              observers: Mapping[str, Observer] | None = None) -> TeachResult:
    """Teach in a fresh world under the teach conditions; `observers` watch the teach drive."""
    world = make_world(config, conditions=config.teach_conditions)
    try:
        t0 = time.perf_counter()
        result = teach(world, extractor, config.teach, show_progress, observers)
        result.wall_s = time.perf_counter() - t0
        return result
    finally:
        world.close()


def run_repeat(config: TrialConfig, extractor, teach_map: TeachMap, show_progress: bool = True,
               observers: Mapping[str, Observer] | None = None) -> tuple[EpisodeLog, dict[str, Any], float, World]:
    """Repeat with the configured navigator (and `observers` watching); returns the log, the metrics
    summary, wall seconds and the world."""
    world = make_world(config, seed_offset=1, conditions=config.repeat_conditions)
    if teach_map.intrinsics != world.intrinsics:
        raise TeachMapError(f"teach map camera {teach_map.intrinsics} differs from the trial camera "
                            f"{world.intrinsics}: re-teach, or set the camera to the map's")
    nav = make_navigator(config, extractor, world)
    nav.start(teach_map)
    path, odo_to_path = taught_path(teach_map)
    t0 = time.perf_counter()
    log = repeat(world, nav, path, config.repeat, show_progress, observers)
    wall = time.perf_counter() - t0
    a = log.arrays()
    laps = metrics.lap_metrics(path, a["gt"][:, :2], a["progress"], config.repeat.laps if path.closed else 1,
                               final_progress=log.final_progress)
    along = metrics.along_route_errors(a["progress"], a["estimate_m"], odo_to_path, path.length, path.closed)
    summary = metrics.summarise(laps, along)
    summary["timed_out"] = log.timed_out
    decisions = [d["latency_ms"]["total"] for d in log.telemetry if "latency_ms" in d]
    summary["decision_ms_median"] = float(np.median(decisions)) if decisions else float("nan")
    if log.telemetry and "candidates" in log.telemetry[0]:
        top1 = np.array([d["candidates"][0] for d in log.telemetry], dtype=int)
        top1_s = np.interp(teach_map.s[top1], *odo_to_path)
        summary["stage1_recall_at_1"] = metrics.recall_at_1(top1_s, a["progress"], path.length, path.closed)
    return log, summary, wall, world


def run_trial(config: TrialConfig, extractor, out_dir: str | Path, teach_map_path: str | Path | None = None,
              show_progress: bool = True) -> dict[str, Any]:
    """Teach (or load `teach_map_path`), repeat, and write summary.json, trajectory.png, log.npz and
    teach_map.npz into `out_dir`. Returns the summary."""
    out = Path(out_dir)
    t_start = time.perf_counter()
    spec = trial_scene(config)  # a bad [route] fails now, before the teach run
    for p in config.teach_conditions + config.repeat_conditions:
        p.check(spec)  # a wrong region or cell name fails now, not after the teach run
    if teach_map_path is not None:
        teach_map = TeachMap.load(teach_map_path, extractor=extractor.identity, taught_on=taught_on(spec))
        teach_wall = 0.0
    else:
        result = run_teach(config, extractor, show_progress)
        teach_map, teach_wall = result.teach_map, result.wall_s
    log, summary, wall, world = run_repeat(config, extractor, teach_map, show_progress)
    world.close()
    path, _ = taught_path(teach_map)
    a = log.arrays()
    summary.update({
        "scene": config.scene, "variant": config.variant, "navigator": config.navigator, "seed": config.seed,
        "route_length_m": path.length, "keyframes": len(teach_map), "teach_map_mb": teach_map.nbytes / 1e6,
        "sim_s": float(a["t"][-1]) if len(a["t"]) else 0.0, "repeat_wall_s": wall, "teach_wall_s": teach_wall,
        "real_time_factor": (float(a["t"][-1]) / wall) if len(a["t"]) and wall > 0 else float("nan"),
        "total_wall_s": time.perf_counter() - t_start, "config": _jsonable(asdict(config)),
        "extractor": extractor.identity,
    })
    out.mkdir(parents=True, exist_ok=True)
    report.trajectory_plot(out / "trajectory.png", path, a["gt"][:, :2], a["progress"],
                           metrics.lateral_errors(path, a["gt"][:, :2]),
                           f"{config.scene}: teach vs {config.navigator} repeat ({config.repeat.laps} laps)",
                           obstacles=world.scene.footprints)
    atomic_write(out / "log.npz", lambda f: np.savez_compressed(f, **a))
    if teach_map_path is None:
        teach_map.save(out / "teach_map.npz")
    write_json(out / "summary.json", summary)
    return summary


def write_json(path: Path, data: dict) -> None:
    """Write JSON atomically (temp file + rename)."""
    atomic_write(path, lambda f: f.write(json.dumps(data, indent=2).encode()))


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    return obj
