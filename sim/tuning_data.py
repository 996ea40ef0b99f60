"""The tuning agent's sequences: EuRoC- and TUM-VI-like drives and hand-held walks, recorded with
ground-truth camera poses, a training split and a held-out test split (Mamba-DQN Sec. 4.1).

Each `TuningSequence` is recorded by `sim.recorder` (robot drives) or by `record_handheld` (a
free camera body moved along a smooth random 6-DoF path: a person walking the route with the
camera in hand, bobbing, swaying and looking around) with `CAMERA` at `RATE_HZ`. Recordings are
deterministic (seeded) and cached by a digest of everything that made them
(`tnr record tuning` writes them all; `load` records one on demand).

The split follows the paper, which trains on two sequences of each dataset (EuRoC MH05 and V101,
TUM-VI Corridor4 and Room1) and tests on the rest: here one training sequence from each of four
groups (a textured room, a corridor, outdoors, hand-held) and eleven test sequences
(`SEQUENCES`).

Camera: 320 x 240, 45 deg vertical field of view, metric depth, 10 Hz. ORB-SLAM3's feature budget
per pixel gives 213 features there (`nav.orb.features_for`). Departure: EuRoC's cameras are
752 x 480 at 20 Hz; at 640 x 480 the VO costs ~3x as much a frame (`nav.vo`'s table: 9.5 against
3.7 ms) and the tuning agent runs the VO over every window it tries, so this machine (2 cores)
would spend hours per training run. The resolution and rate are fields of the recorder's config.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Literal

import mujoco
import numpy as np

import scenes
from nav.errors import ConfigError
from nav.progress import progress_bar
from nav.types import Pose2D
from scenes.rooms import HELDOUT_SEEDS, random_room
from scenes.spec import SceneSpec
from sim.perturb import CellShift, Lighting, LightingChange, Perturbation
from sim.recorder import RecordConfig, Sequence, _describe, _plain, record
from sim.robot import CameraConfig
from sim.teleop import PursuitConfig
from sim.world import World

RATE_HZ = 10.0
CAMERA = CameraConfig(width=320, height=240, fovy_deg=45.0, depth=True)
"""The tuning sequences' camera (see the module docstring for why 320 x 240)."""
DEFAULT_CACHE = Path("results/tuning/sequences")


@dataclass(frozen=True)
class TuningSequence:
    """One sequence to record. `scene` is a scene name (`scenes.build`) or "room" (a procedural
    room, `variant` its seed); the robot starts `start_m` along the scene's route and drives it with
    pure pursuit at `speed` (m/s) and at most `omega_max` (rad/s), or, `handheld`, a camera walks it."""

    name: str
    split: Literal["train", "test"]
    analogue: str
    """The EuRoC / TUM-VI difficulty it stands for."""
    scene: str
    variant: str = "default"
    perturbations: tuple[Perturbation, ...] = ()
    handheld: bool = False
    speed: float = 0.5
    omega_max: float = 0.8
    lookahead: float = 0.5
    start_m: float = 0.0
    frames: int = 300
    seed: int = 0

    def __post_init__(self) -> None:
        if self.split not in ("train", "test"):
            raise ConfigError(f"TuningSequence {self.name!r}: split must be 'train' or 'test', got {self.split!r}")
        if not (isinstance(self.frames, int) and self.frames >= 2):
            raise ConfigError(f"TuningSequence {self.name!r}: frames must be an integer >= 2, got {self.frames!r}")

    def record_config(self) -> RecordConfig:
        pursuit = PursuitConfig(lookahead=self.lookahead, speed=self.speed, omega_max=self.omega_max,
                                min_speed=0.1)
        return RecordConfig(rate_hz=RATE_HZ, camera=CAMERA, pursuit=pursuit, max_frames=self.frames,
                            timeout_s=self.frames / RATE_HZ + 60.0, seed=self.seed)

    def build_scene(self) -> SceneSpec:
        offscreen = (max(640, CAMERA.width), max(480, CAMERA.height))
        if self.scene == "room":
            return random_room(int(self.variant), offscreen=offscreen)
        return scenes.build(self.scene, self.variant, offscreen=offscreen)

    def digest(self) -> str:
        """Identity of the recording (the scene as built, the spec, the recorder's config): its cache
        file's name, so an edited scene or spec is never served from an old recording."""
        return _digest(self)


@lru_cache(maxsize=None)
def _digest(seq: TuningSequence) -> str:
    """TuningSequence.digest, once per process (building the district takes seconds)."""
    spec = seq.build_scene()
    h = hashlib.sha256(spec.mjcf.to_xml_string().encode())
    for name, data in sorted(spec.mjcf.get_assets().items()):
        h.update(name.encode())
        h.update(data)
    body = {k: v for k, v in seq.__dict__.items() if k not in ("perturbations", "split", "analogue")}
    body["perturbations"] = [_describe(p) for p in seq.perturbations]
    body["config"] = _plain(seq.record_config().__dict__)
    body["version"] = HANDHELD_VERSION if seq.handheld else 1
    h.update(json.dumps(_plain(body), sort_keys=True).encode())
    return h.hexdigest()[:12]


HANDHELD_VERSION = 2
"""Bumped when the hand-held recorder changes (2: the camera's offset in its body was read stale)."""
_DARK_LAB = (Lighting(level="dark"),)
_ROOM_A, _ROOM_B, _ROOM_C = (str(s) for s in (HELDOUT_SEEDS[7], HELDOUT_SEEDS[11], HELDOUT_SEEDS[23]))

SEQUENCES: tuple[TuningSequence, ...] = (
    # training split: one per group (the paper: two per dataset)
    TuningSequence("hall-train", "train", "EuRoC MH01-02: a richly textured hall", "room", _ROOM_A, seed=1),
    TuningSequence("corridor-train", "train", "TUM-VI corridor4: repetitive doors", "corridor", "repetitive",
                   speed=0.6, seed=2),
    TuningSequence("district-train", "train", "outdoors, training domain", "district", "train-1", speed=1.0,
                   lookahead=1.5, start_m=200.0, seed=3),
    TuningSequence("handheld-train", "train", "TUM-VI room1: hand-held, 6-DoF", "room", _ROOM_B, handheld=True,
                   speed=0.6, seed=4),
    # held-out test split
    TuningSequence("hall-test", "test", "EuRoC MH01-03: a richly textured hall", "room", _ROOM_C, seed=5),
    TuningSequence("lab", "test", "EuRoC V101: a furnished room", "lab", speed=0.5, seed=6),
    TuningSequence("corridor-sparse", "test", "TUM-VI corridor1-3: feature-sparse walls", "corridor", "plain",
                   speed=0.6, seed=7),
    TuningSequence("corridor-repetitive", "test", "TUM-VI corridor5: repetitive doors, faster", "corridor",
                   "repetitive", speed=0.9, start_m=2.0, seed=8),
    TuningSequence("dim-room", "test", "EuRoC V103 / MH04-05: a dim room", "lab", perturbations=_DARK_LAB,
                   start_m=10.0, seed=9),
    TuningSequence("very-dark", "test", "MH05's dark end: a very dark room, a torch", "lab",
                   perturbations=(Lighting(level="very-dark"),), start_m=20.0, seed=10),
    TuningSequence("fast-turns", "test", "EuRoC V102-103: fast turns", "lab", speed=0.8, omega_max=2.5,
                   lookahead=0.4, start_m=3.0, seed=11),
    TuningSequence("lights-change", "test", "lighting changing mid-sequence", "lab",
                   perturbations=(LightingChange(at_s=10.0, duration_s=8.0, factor=0.12),), start_m=15.0,
                   seed=12),
    TuningSequence("district-shifted", "test", "outdoors, shifted cells (dusk, then autumn leaves)", "district",
                   "test-1", perturbations=(CellShift(cells=("cell22",), dusk=0.8, seed=14),
                                            CellShift(cells=("cell13",), ground="leaves", foliage="autumn",
                                                      seed=12)),
                   speed=1.0, lookahead=1.5, start_m=285.0, seed=13),
    TuningSequence("handheld-lab", "test", "TUM-VI room2-6: hand-held, 6-DoF", "lab", handheld=True, speed=0.7,
                   seed=15),
    TuningSequence("handheld-dim", "test", "TUM-VI room: hand-held in a dim room", "lab",
                   perturbations=_DARK_LAB, handheld=True, speed=0.6, start_m=17.0, seed=16),
)
"""The 15 sequences: 4 training, 11 test; 3 hand-held (one training). 300 frames (30 s) each."""


def by_name(name: str) -> TuningSequence:
    for s in SEQUENCES:
        if s.name == name:
            return s
    raise ConfigError(f"no tuning sequence {name!r}: choose one of {', '.join(s.name for s in SEQUENCES)}")


def split(which: Literal["train", "test"]) -> list[TuningSequence]:
    return [s for s in SEQUENCES if s.split == which]


def cache_path(spec: TuningSequence, cache: Path = DEFAULT_CACHE) -> Path:
    return Path(cache) / f"{spec.name}-{spec.digest()}.npz"


def load(spec: TuningSequence | str, cache: Path | None = DEFAULT_CACHE, show_progress: bool = False) -> Sequence:
    """The sequence's recording: from the cache when it is there, else recorded (and cached)."""
    spec = by_name(spec) if isinstance(spec, str) else spec
    path = None if cache is None else cache_path(spec, cache)
    if path is not None and path.is_file():
        return Sequence.load(path)
    seq = record_sequence(spec, show_progress)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        seq.save(path)
    return seq


def record_sequence(spec: TuningSequence, show_progress: bool = False) -> Sequence:
    """Record `spec` (robot drive or hand-held walk)."""
    config = spec.record_config()
    world = World(spec.build_scene(), camera=CAMERA, seed=spec.seed, perturbations=spec.perturbations)
    try:
        route = world.scene.route
        if spec.handheld:
            return record_handheld(world, config, spec.speed, spec.start_m, spec.seed, show_progress)
        if spec.start_m:
            p = route.point_at(spec.start_m)
            world.reset(Pose2D(float(p[0]), float(p[1]), route.heading_at(spec.start_m)))
        return record(world, config, show_progress=show_progress)
    finally:
        world.close()


# --- the hand-held camera ----------------------------------------------------------------------
@dataclass(frozen=True)
class HandheldPath:
    """A person walking the route with a camera in hand: along the route at `speed` (m/s, +-30 %
    drift), the camera swaying up to `sway_m` to either side, at `height_m` +- `bob_m`, turned up to
    `look_rad` left or right of the walking direction, pitched up to `pitch_rad` and rolled up to
    `roll_rad`; every wobble a sum of three sinusoids of random phase, periods 2-12 s."""

    speed: float = 0.6
    sway_m: float = 0.3
    height_m: float = 1.35
    bob_m: float = 0.15
    look_rad: float = 0.7
    pitch_rad: float = 0.25
    roll_rad: float = 0.15

    def sample(self, route, start_m: float, t: np.ndarray,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(positions (N, 3) m, camera-to-world rotations (N, 3, 3), MuJoCo camera axes, and the
        distance walked along the route (N,) m) at times t."""
        def wobble() -> np.ndarray:
            periods = rng.uniform(2.0, 12.0, 3)
            phases = rng.uniform(0, 2 * np.pi, 3)
            w = sum(np.sin(2 * np.pi * t / p + f) for p, f in zip(periods, phases)) / 3.0
            return w / max(np.abs(w).max(), 1e-9)

        speed = self.speed * (1.0 + 0.3 * wobble())
        walked = np.concatenate([[0.0], np.cumsum(speed[:-1] * np.diff(t))])
        s = start_m + walked
        if route.closed:
            s = np.mod(s, route.length)
        elif s[-1] > route.length - 0.5:
            raise ConfigError(f"a hand-held walk of {s[-1] - start_m:.1f} m from {start_m} m runs off the end of the "
                              f"{route.length:.1f} m open route: start earlier or record fewer frames")
        xy = route.point_at(s)
        ahead = route.point_at(np.mod(s + 0.5, route.length) if route.closed else np.minimum(s + 0.5, route.length))
        heading = np.unwrap(np.arctan2(ahead[:, 1] - xy[:, 1], ahead[:, 0] - xy[:, 0]))
        left = np.stack([-np.sin(heading), np.cos(heading)], axis=1)
        xy = xy + self.sway_m * wobble()[:, None] * left
        z = self.height_m + self.bob_m * wobble()
        yaw = heading + self.look_rad * wobble()
        pitch, roll = self.pitch_rad * wobble(), self.roll_rad * wobble()
        R = np.stack([_camera_rotation(a, b, c) for a, b, c in zip(yaw, pitch, roll)])
        return np.column_stack([xy, z]), R, walked


# a level camera looking along world +x, in MuJoCo's camera axes (x right, y up, looking along -z)
_LEVEL = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def _camera_rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """Camera-to-world rotation: turned by yaw about world z, pitched up by `pitch` about the
    camera's right axis, rolled by `roll` about its optical axis."""
    cz, sz = math.cos(yaw), math.sin(yaw)
    Rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    cp, sp = math.cos(pitch), math.sin(pitch)
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
    cr, sr = math.cos(roll), math.sin(roll)
    Rr = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])
    return Rz @ _LEVEL @ Rx @ Rr


def record_handheld(world: World, config: RecordConfig, speed: float = 0.6, start_m: float = 0.0, seed: int = 0,
                    show_progress: bool = False, path: HandheldPath | None = None) -> Sequence:
    """Walk `world`'s route with a hand-held camera (`HandheldPath`, seeded by `seed`) and record a
    frame every 1/rate_hz s, `config.max_frames` of them. The camera is the world's, its body
    moved kinematically (physics is not stepped; the robot's own geoms are hidden). The Sequence's
    base_pose is the camera's planar pose and its odometry is zero (no wheels)."""
    if config.max_frames is None:
        raise ConfigError("record_handheld needs RecordConfig.max_frames: a walk has no end of its own")
    m, d = world.model, world.data
    free_q = world._free_q
    root_body = m.body(m.cam_bodyid[world._cam]).rootid
    robot_geoms = np.flatnonzero(m.body_rootid[m.geom_bodyid] == root_body)
    m.geom_rgba[robot_geoms, 3] = 0.0  # the hand: not in view
    # the camera's pose in the free body's frame
    d.qpos[free_q:free_q + 7] = [0, 0, 0, 1, 0, 0, 0]
    mujoco.mj_kinematics(m, d)
    mujoco.mj_camlight(m, d)  # camera poses are computed here, not in mj_kinematics
    R_fc, p_fc = d.cam_xmat[world._cam].reshape(3, 3).copy(), d.cam_xpos[world._cam].copy()
    n = config.max_frames
    t = np.arange(n) / config.rate_hz
    path = path or HandheldPath(speed=speed)
    pos, rot, walked = path.sample(world.scene.route, start_m, t, np.random.default_rng([seed, 77]))
    rows = []
    with progress_bar(show_progress) as bar:
        task = bar.add_task("hand-held", total=n)
        for i in range(n):
            R_wf = rot[i] @ R_fc.T
            p_wf = pos[i] - R_wf @ p_fc
            q = np.empty(4)
            mujoco.mju_mat2Quat(q, R_wf.reshape(-1))
            d.qpos[free_q:free_q + 3], d.qpos[free_q + 3:free_q + 7] = p_wf, q
            d.qvel[:] = 0.0
            d.time = float(t[i])
            mujoco.mj_forward(m, d)
            world.perturb(float(walked[i]))  # the perturbations' progress: the distance walked
            frame = world.observe()
            quat = np.empty(4)
            mujoco.mju_mat2Quat(quat, d.cam_xmat[world._cam])
            if quat[0] < 0:
                quat = -quat
            cam_p = d.cam_xpos[world._cam].copy()
            fwd = -d.cam_xmat[world._cam].reshape(3, 3)[:, 2]
            rows.append((frame.t, frame.image, frame.depth, (cam_p[0], cam_p[1], math.atan2(fwd[1], fwd[0])), cam_p,
                         quat))
            bar.update(task, completed=i + 1)
    cols = list(zip(*rows))
    return Sequence(
        t=np.asarray(cols[0], np.float64), rgb=np.stack(cols[1]),
        depth=np.stack(cols[2]).astype(np.float32, copy=False), base_pose=np.asarray(cols[3], np.float64),
        cam_pos=np.asarray(cols[4], np.float64), cam_quat=np.asarray(cols[5], np.float64),
        odom=np.zeros((n, 2)), intrinsics=world.intrinsics, scene=world.scene.name, variant=world.scene.variant,
        route=f"{world.scene.name}/{world.scene.variant}", rate_hz=float(config.rate_hz), seed=seed,
        config={**_plain(config.__dict__), "handheld": _plain(path.__dict__), "start_m": start_m},
        perturbations=[_describe(p) for p in world.perturbations])


def record_all(cache: Path = DEFAULT_CACHE, names: list[str] | None = None, show_progress: bool = True) -> list[Path]:
    """Record (or find cached) every sequence of SEQUENCES (or those named): `tnr record tuning`."""
    out = []
    for spec in SEQUENCES:
        if names and spec.name not in names:
            continue
        load(spec, cache, show_progress)
        out.append(cache_path(spec, cache))
    return out

