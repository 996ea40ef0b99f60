"""Sequence recorder: a drive as frames, ground-truth poses and timestamps, in one versioned file.

A driver (default: the teach phase's pure-pursuit teleoperator) drives a world along its route;
every 1/rate_hz s of sim time the recorder keeps what the robot's camera saw (RGB uint8, metric
depth if the camera has it on, after the perturbations' camera effects), the wheel odometry, the
base's planar pose and the camera's 6-DoF pose in the world frame. Feature-training views, DeepVO
and place-classifier data and the tuning agent's sequences come from it; `models/` gets the arrays.

File: one compressed .npz whose `header` entry is JSON (format version, camera, scene, rate,
seed, the recorder config, the perturbations), written atomically. Loading checks the version,
every array's shape and dtype, and the timestamps: a dropped or repeated frame is a SequenceError
naming the file and the frame. Depth is stored as float32: float16 would round depths near 10 m to
a 7.8 mm grid (measured max error 3.9 mm at 8-10.5 m, 0.98 mm at 2-4 m), over the 1 mm budget.
"""
from __future__ import annotations

import json
import math
import zipfile
from collections.abc import Callable, Sequence as Seq
from dataclasses import asdict, dataclass, field, is_dataclass, replace
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

import scenes
from nav.atomic import atomic_write
from nav.errors import ConfigError, SequenceError
from nav.types import CameraIntrinsics, Command, Frame, Odometry, Pose2D
from scenes.route import Route, RouteProgress
from sim.perturb import PERTURBATIONS, Perturbation
from nav.progress import progress_bar
from sim.robot import CameraConfig
from sim.teleop import PurePursuit, PursuitConfig
from sim.world import World

FORMAT_VERSION = 1
TIME_TOLERANCE = 0.01
"""Largest allowed deviation of a frame-to-frame time step from 1/rate_hz, as a fraction of it
(1 ms at 10 Hz). The recorder lands on whole physics steps, so its own steps are exact to ~1e-12 s."""

Driver = Callable[[Pose2D], Command]
"""Maps the robot's ground-truth pose to a wheel command (the pure-pursuit teleoperator is one)."""


@dataclass(frozen=True)
class RecordConfig:
    """How a drive is recorded. Defaults: 10 Hz, the navigation camera (320x240, 45 deg, no depth),
    the teleoperator's pure pursuit at its 0.35 m/s cruise speed, commanded at 20 Hz, no frame cap,
    600 s of sim time at most, seed 0."""

    rate_hz: float = 10.0
    """Frames per second of sim time; 1/rate_hz must be a whole number of physics steps."""
    camera: CameraConfig = field(default_factory=CameraConfig)
    """Resolution (px), field of view, depth on/off, sensor model. The world must be built with it."""
    speed: float | None = None
    """Cruise speed (m/s) of the default driver; None keeps `pursuit.speed` (0.35, SSM-Nav)."""
    pursuit: PursuitConfig = field(default_factory=PursuitConfig)
    """The default driver's pure-pursuit settings (look-ahead, turn-rate limit, ...)."""
    control_hz: float = 20.0
    """How often the driver is asked for a command (and the perturbations' hooks run), Hz."""
    max_frames: int | None = None
    """Stop after this many frames (None: at the route's end or the timeout). 320x240 RGB is 0.23 MB a frame."""
    timeout_s: float = 600.0
    """Stop after this much sim time (s) even if the route is not done."""
    seed: int = 0
    """Seed of the world (`make_world`): sensor noise and the perturbations' draws."""

    def __post_init__(self) -> None:
        for name in ("rate_hz", "control_hz", "timeout_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"RecordConfig.{name} must be a positive number, got {v!r}")
        if self.speed is not None and not self.speed > 0:
            raise ConfigError(f"RecordConfig.speed must be positive (m/s) or None, got {self.speed!r}")
        if self.max_frames is not None and not (isinstance(self.max_frames, int) and self.max_frames >= 1):
            raise ConfigError(f"RecordConfig.max_frames must be a whole number >= 1 or None, got {self.max_frames!r}")


@dataclass
class Sequence:
    """A recorded drive of N frames. Poses are in the world frame, metres and radians; the camera's
    orientation `cam_quat` (w, x, y, z) maps camera to world axes in MuJoCo's convention (the camera
    looks along its -z with +y up; OpenCV's camera is this one turned by 180 deg about x)."""

    t: np.ndarray          # (N,) float64 s of sim time, one step of 1/rate_hz apart
    rgb: np.ndarray        # (N, H, W, 3) uint8
    depth: np.ndarray | None  # (N, H, W) float32 m (far-plane values where nothing was hit), or None
    base_pose: np.ndarray  # (N, 3) float64 x, y (m), yaw (rad) of the robot's base
    cam_pos: np.ndarray    # (N, 3) float64 camera position, m
    cam_quat: np.ndarray   # (N, 4) float64 camera orientation, unit quaternion w x y z (w >= 0)
    odom: np.ndarray       # (N, 2) float64 wheel odometry: cumulative distance (m), heading (rad)
    intrinsics: CameraIntrinsics
    scene: str
    variant: str
    route: str
    """The route driven: the scene variant's teach route, named "scene/variant"."""
    rate_hz: float
    seed: int
    config: dict[str, Any] = field(default_factory=dict)
    """The RecordConfig as plain data."""
    perturbations: list[dict[str, Any]] = field(default_factory=list)
    """The world's perturbations as plain data ({"type": name, fields...})."""

    def __post_init__(self) -> None:
        check_arrays(self, "sequence")

    def __len__(self) -> int:
        return len(self.t)

    def frame(self, i: int) -> Frame:
        """Frame i as a navigator would have seen it (odometry increments since frame i - 1)."""
        d = self.odom[i] - self.odom[i - 1] if i > 0 else np.zeros(2)
        depth = None if self.depth is None else self.depth[i]
        return Frame(float(self.t[i]), self.rgb[i], depth,
                     Odometry(float(self.odom[i, 0]), float(self.odom[i, 1]), float(d[0]), float(d[1])))

    def save(self, path: str | Path) -> Path:
        """Write atomically (temp file + rename), compressed: a failed save never leaves half a file."""
        header = {"format_version": FORMAT_VERSION, "intrinsics": self.intrinsics.as_dict(), "scene": self.scene,
                  "variant": self.variant, "route": self.route, "rate_hz": self.rate_hz, "seed": self.seed,
                  "config": self.config, "perturbations": self.perturbations, "frames": len(self)}
        arrays = {n: getattr(self, n) for n in _ARRAYS}
        if self.depth is not None:
            arrays["depth"] = self.depth
        arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
        return atomic_write(path, lambda f: np.savez_compressed(f, **arrays))

    @classmethod
    def load(cls, path: str | Path) -> Sequence:
        """Load and check a sequence file: version, shapes, dtypes and timestamps (SequenceError)."""
        path = Path(path)
        if not path.is_file():
            raise SequenceError(f"no sequence at {path}: record one with sim.recorder.record_route(...).save(path), "
                                f"or pass the right path")
        try:
            with np.load(path, allow_pickle=False) as z:
                header = json.loads(bytes(z["header"]).decode())
                version = header.get("format_version")
                if version != FORMAT_VERSION:
                    raise SequenceError(f"sequence {path} has format_version {version!r}, this code reads "
                                        f"{FORMAT_VERSION}: re-record it with sim.recorder.record_route")
                data = {n: z[n] for n in _ARRAYS}
                depth = z["depth"] if "depth" in z.files else None
        except (zipfile.BadZipFile, OSError, ValueError, KeyError, json.JSONDecodeError, EOFError) as exc:
            raise SequenceError(f"sequence {path} is corrupt or not a sequence file ({exc}): re-record it with "
                                f"sim.recorder.record_route") from exc
        try:
            seq = cls(data["t"], data["rgb"], depth, data["base_pose"], data["cam_pos"], data["cam_quat"],
                      data["odom"], CameraIntrinsics(**header["intrinsics"]), header["scene"], header["variant"],
                      header["route"], float(header["rate_hz"]), int(header["seed"]), header["config"],
                      header["perturbations"])
        except SequenceError as exc:
            raise SequenceError(f"{path}: {exc}") from exc
        except (KeyError, TypeError) as exc:
            raise SequenceError(f"sequence {path} has a header without field {exc}: re-record it with "
                                f"sim.recorder.record_route") from exc
        check_timestamps(seq.t, seq.rate_hz, str(path))
        return seq


_ARRAYS = ("t", "rgb", "base_pose", "cam_pos", "cam_quat", "odom")


def check_arrays(seq: Sequence, source: str) -> None:
    """Raise SequenceError unless every array has N rows of the documented shape and dtype."""
    n, cam = len(seq.t), seq.intrinsics
    h, w = cam.height, cam.width
    want = {"t": ((n,), np.float64), "rgb": ((n, h, w, 3), np.uint8), "base_pose": ((n, 3), np.float64),
            "cam_pos": ((n, 3), np.float64), "cam_quat": ((n, 4), np.float64), "odom": ((n, 2), np.float64)}
    if seq.depth is not None:
        want["depth"] = ((n, h, w), np.float32)
    for name, (shape, dtype) in want.items():
        a = getattr(seq, name)
        if not isinstance(a, np.ndarray) or a.shape != shape or a.dtype != dtype:
            got = (a.shape, a.dtype) if isinstance(a, np.ndarray) else type(a).__name__
            raise SequenceError(f"{source}: field {name!r} must be a {np.dtype(dtype).name} array of shape {shape} "
                                f"(N = {n} frames of a {w}x{h} camera), got {got}: re-record it, or fix the array")
    if n and not np.all(np.isfinite(seq.t)):
        raise SequenceError(f"{source}: field 't' has non-finite times at frames "
                            f"{np.flatnonzero(~np.isfinite(seq.t))[:5].tolist()}: re-record it")


def check_timestamps(t: np.ndarray, rate_hz: float, source: str) -> None:
    """Raise SequenceError at the first frame whose step from the previous one is not 1/rate_hz
    (within TIME_TOLERANCE of the period): a gap means dropped frames, a zero step a repeated one."""
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise SequenceError(f"sequence {source} has rate_hz {rate_hz!r}: it must be positive; re-record it")
    period = 1.0 / rate_hz
    dt = np.diff(t)
    bad = np.flatnonzero(np.abs(dt - period) > TIME_TOLERANCE * period)
    if not bad.size:
        return
    i = int(bad[0]) + 1
    step = float(dt[i - 1])
    if step < 0.5 * period:
        what = f"repeats frame {i - 1} (time step {step:.6f} s): a duplicated frame"
    elif step > 1.5 * period:
        what = f"comes {step:.4f} s after frame {i - 1}: {round(step / period) - 1} frame(s) dropped before it"
    else:
        what = f"comes {step:.4f} s after frame {i - 1}: off the 1/rate_hz grid"
    raise SequenceError(f"sequence {source}: frame {i} (t = {float(t[i]):.4f} s) {what}; expected steps of "
                        f"1/rate_hz = {period:.4f} s (+-{TIME_TOLERANCE:.0%}). Fix: re-record it with "
                        f"sim.recorder.record_route, or keep only consecutive frames (e.g. frames 0..{i - 1})")


# --- recording -----------------------------------------------------------------------------------
def make_world(scene: str = "lab", variant: str = "default", config: RecordConfig = RecordConfig(),
               perturbations: Seq[Perturbation] = ()) -> World:
    """A world for recording: scene `scene` (variant), the recorder's camera, seeded by config.seed."""
    cam = config.camera
    spec = scenes.build(scene, variant, offscreen=(max(640, cam.width), max(480, cam.height)))
    return World(spec, camera=cam, seed=config.seed, perturbations=perturbations)


def record_route(scene: str = "lab", variant: str = "default", config: RecordConfig = RecordConfig(),
                 perturbations: Seq[Perturbation] = (), driver: Driver | None = None,
                 show_progress: bool = False) -> Sequence:
    """Build the world (`make_world`), record one drive of its route (`record`), close it."""
    world = make_world(scene, variant, config, perturbations)
    try:
        return record(world, config, driver, show_progress)
    finally:
        world.close()


def record(world: World, config: RecordConfig = RecordConfig(), driver: Driver | None = None,
           show_progress: bool = False, route: Route | None = None) -> Sequence:
    """Drive `world` from its current pose with `driver` (default: pure pursuit along `route`) and
    record a frame every 1/rate_hz s of sim time, from the first instant on, until `route` is done
    (one lap of a loop), `max_frames` are kept or `timeout_s` has passed. `route` defaults to the
    scene's (another one, e.g. the scene's reversed or offset, is driven from the world's pose: put
    the robot at its start first). The world must have been built with config.camera (config.seed
    is recorded as its seed: `make_world`)."""
    if world.camera != config.camera:
        raise ConfigError(f"the world's camera {world.camera} is not the recorder's camera {config.camera}: build "
                          f"the world with camera=config.camera (sim.recorder.make_world does)")
    route = world.scene.route if route is None else route
    if driver is None:
        pursuit = config.pursuit if config.speed is None else replace(config.pursuit, speed=config.speed)
        driver = PurePursuit(route, pursuit).command
    n_rec = _whole_steps(1.0 / config.rate_hz, world.physics_dt, "rate_hz")
    n_ctl = _whole_steps(1.0 / config.control_hz, world.physics_dt, "control_hz")
    start = world.pose()
    tracker = RouteProgress(route, (start.x, start.y))
    goal = route.length - (0.0 if route.closed else 0.05)
    t0, i, cmd = world.t, 0, Command(0.0, 0.0)
    rows: list[tuple] = []
    with progress_bar(show_progress) as bar:
        task = bar.add_task("record", total=goal)
        while True:
            if i % n_ctl == 0:
                pose = world.pose()
                prog = tracker.update((pose.x, pose.y))
                if prog >= goal or world.t - t0 >= config.timeout_s:
                    break
                world.perturb(prog)
                pose = world.pose()  # a perturbation may have moved the robot
                tracker.update((pose.x, pose.y))
                cmd = driver(pose)
                bar.update(task, completed=max(0.0, min(goal, prog)))
            if i % n_rec == 0:
                rows.append(_snapshot(world))
                if config.max_frames is not None and len(rows) >= config.max_frames:
                    break
            if i % n_ctl == 0:
                world.apply(cmd)
            step = min(n_ctl - i % n_ctl, n_rec - i % n_rec)
            world.advance(step * world.physics_dt)
            i += step
    world.apply(Command(0.0, 0.0))
    if not rows:
        raise ConfigError(f"the drive ended before its first frame (route done or timeout_s={config.timeout_s} "
                          f"passed at the start): check the world's start pose and RecordConfig.timeout_s")
    cols = list(zip(*rows))
    return Sequence(
        t=np.asarray(cols[0], np.float64), rgb=np.stack(cols[1]),
        depth=None if cols[2][0] is None else np.stack(cols[2]).astype(np.float32, copy=False),
        base_pose=np.asarray(cols[3], np.float64), cam_pos=np.asarray(cols[4], np.float64),
        cam_quat=np.asarray(cols[5], np.float64), odom=np.asarray(cols[6], np.float64),
        intrinsics=world.intrinsics, scene=world.scene.name, variant=world.scene.variant,
        route=f"{world.scene.name}/{world.scene.variant}", rate_hz=float(config.rate_hz), seed=config.seed,
        config=_plain(asdict(config)), perturbations=[_describe(p) for p in world.perturbations])


def _snapshot(world: World) -> tuple:
    """(t, rgb, depth, base pose, camera position, camera quaternion, odometry) of the world now."""
    m, d = world.model, world.data
    # after mj_step the body and camera poses are those before the last integration (one physics
    # step old); recompute them, so that image, camera pose and base pose share the same instant
    mujoco.mj_kinematics(m, d)
    mujoco.mj_camlight(m, d)
    frame = world.observe()
    pose = world.pose()
    cam = world._cam
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, d.cam_xmat[cam])
    if quat[0] < 0:
        quat = -quat
    return (frame.t, frame.image, frame.depth, (pose.x, pose.y, pose.yaw), d.cam_xpos[cam].copy(), quat,
            (frame.odom.distance, frame.odom.heading))


def _whole_steps(period: float, physics_dt: float, name: str) -> int:
    n = round(period / physics_dt)
    if n < 1 or abs(n * physics_dt - period) > 1e-9 * period:
        raise ConfigError(f"RecordConfig.{name}: 1/{name} = {period:.6g} s is not a whole number of physics steps "
                          f"({physics_dt} s): choose a rate that divides {1.0 / physics_dt:.0f} Hz (e.g. 10, 20, 25, 50)")
    return n


def _plain(data: Any) -> Any:
    """JSON-able data as the header holds it (tuples as lists; anything else JSON lacks as its repr).
    Not `sim.scenario.to_data`: importing it pulls in the trial machinery and matplotlib (~1 s)."""
    return json.loads(json.dumps(data, default=repr))


def _describe(p: Perturbation) -> dict[str, Any]:
    """A perturbation as {"type": its scenario-file name (or class name), its fields...}."""
    name = next((n for n, c in PERTURBATIONS.items() if type(p) is c), type(p).__name__)
    body = asdict(p) if is_dataclass(p) else {"repr": repr(p)}
    return _plain({"type": name, **body})
