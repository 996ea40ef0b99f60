"""Training and evaluation views of the place-recognition features, rendered in procedurally varied
rooms (`scenes.rooms.random_room`), and the commands that render them and hand the arrays to
`models/` (`tnr train features`, `tnr eval features`).

Training places lie along each room's route with lateral and yaw jitter, each rendered twice from
the same camera position: the second turned by a known yaw and under other lighting
(`Lights.randomise`). Held-out rooms give a database under the built lighting and dimmed, turned
and hard queries (`render_eval_room`). The views are teleported poses, not a drive, so they are
rendered here directly rather than through `sim.recorder`. `models/` receives only numpy arrays
(`models.training_views.Views`, `HeldOut`) and never imports a simulator.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace

import numpy as np

import sim  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
import mujoco
from models.features import resize
from models.train_features import Args
from models.training_views import HeldOut, Views
from nav.types import CameraIntrinsics, Pose2D
from scenes.rooms import HELDOUT_SEEDS, TRAIN_SEEDS, random_room
from sim.perturb import TORCH_LIGHT, Lighting, Perturbation
from nav.progress import progress_bar
from sim.robot import CameraConfig
from sim.world import World

CAMERA = CameraConfig(width=320, height=240, fovy_deg=45.0)
"""The camera the views are rendered with (raw; `sensor` adds the navigation camera's sensor model)."""
INTRINSICS = CameraIntrinsics(CAMERA.width, CAMERA.height, math.radians(CAMERA.fovy_deg))
"""Its pinhole model, as `World.intrinsics` has it."""


# --- lighting and sensor -------------------------------------------------------------------
SENSOR_INPUT_WIDTH = 160
"""Width (px) the navigation camera renders at; its read noise is stated at that resolution."""
P_DARK, P_VERY_DARK = 0.3, 0.15
"""Share of training renders under the dark regime (one light source left) and the very-dark one
(room lights all but off, the robot's torch on): the lighting of SSM-Nav Table I."""


class _Torch(Perturbation):
    """Mounts the robot torch of `sim.perturb.Lighting` (off until a very-dark render turns it on)."""

    def on_build(self, root, robot_root, rng) -> None:
        Lighting(level="very-dark").mount_torch(robot_root)


def sensor(render_width: int) -> CameraConfig:
    """The navigation camera's sensor model (auto exposure, gain-scaled read noise) for renders
    `render_width` px wide: the noise std is scaled so that after the area resize to the network's
    input it is the camera's (2 x 2 averaging of independent noise halves its std)."""
    nav = CameraConfig(auto_exposure=True)
    return replace(nav, width=render_width, height=render_width * 3 // 4,
                   read_noise=nav.read_noise * render_width / SENSOR_INPUT_WIDTH)


@dataclass
class Lights:
    """The lights of a compiled world as built, to vary and restore at runtime (no recompile)."""

    diffuse: np.ndarray
    ambient: np.ndarray
    active: np.ndarray
    headlight: np.ndarray
    emission: np.ndarray
    torch: int | None  # light id of the robot torch, if mounted

    @classmethod
    def of(cls, world: World) -> Lights:
        m = world.model
        tid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_LIGHT, TORCH_LIGHT)
        active = m.light_active.copy()
        if tid >= 0:
            active[tid] = False  # the torch shines only in very-dark renders
        return cls(m.light_diffuse.copy(), m.light_ambient.copy(), active, m.vis.headlight.ambient.copy(),
                   m.mat_emission.copy(), tid if tid >= 0 else None)

    def apply(self, world: World, scale: np.ndarray | float = 1.0, on: np.ndarray | None = None,
              tint: np.ndarray | None = None, headlight_scale: float = 1.0, emission_scale: float = 1.0,
              torch: float = 0.0) -> None:
        """Lights at `scale` x (per light) their built intensity, `tint` per light and channel, `on`
        mask; lamp panels glowing at `emission_scale`; the torch (if mounted) at intensity `torch` (0: off)."""
        m = world.model
        n = len(self.diffuse)
        k = np.broadcast_to(np.asarray(scale, dtype=float), (n,))[:, None] * (1.0 if tint is None else tint)
        m.light_diffuse[:] = self.diffuse * k
        m.light_ambient[:] = self.ambient * k
        m.light_active[:] = self.active if on is None else (self.active & on)
        m.vis.headlight.ambient[:] = self.headlight * headlight_scale
        m.mat_emission[:] = self.emission * emission_scale
        if self.torch is not None:
            m.light_active[self.torch] = torch > 0
            m.light_diffuse[self.torch] = self.diffuse[self.torch] * torch
            m.light_ambient[self.torch] = 0.0

    def randomise(self, world: World, rng: np.random.Generator) -> str:
        """Training lighting, one of three regimes; returns its name.
        - "bright" (p 0.55): overall x0.3-1.5, each light x0.8-1.25, each off with p 0.25 (one
          stays on), a +-20 % colour tint per light;
        - "dark" (p 0.3): one light source left, at x0.15-0.8, the rest off, lamp panels dark, the
          headlight's ambient x0.05-0.4 (SSM-Nav's dark lab, lit through a doorway);
        - "very-dark" (p 0.15): every light at x0-0.05, ambient x0.02-0.1, the torch on at 0.5-1.0."""
        n = len(self.diffuse)
        room = np.ones(n, bool)
        if self.torch is not None:
            room[self.torch] = False
        lit = np.flatnonzero(room & self.active)
        u = rng.random()
        if u < 1.0 - P_DARK - P_VERY_DARK or len(lit) == 0:
            scale = rng.uniform(0.3, 1.5) * rng.uniform(0.8, 1.25, size=n)
            on = rng.random(n) > 0.25
            if len(lit) and not on[lit].any():
                on[rng.choice(lit)] = True
            self.apply(world, scale, on, 1.0 + rng.uniform(-0.2, 0.2, size=(n, 3)), float(rng.uniform(0.3, 1.5)))
            return "bright"
        if u < 1.0 - P_VERY_DARK:
            on = np.zeros(n, bool)
            on[rng.choice(lit)] = True
            self.apply(world, rng.uniform(0.15, 0.8), on, 1.0 + rng.uniform(-0.2, 0.2, size=(n, 3)),
                       float(rng.uniform(0.05, 0.4)), emission_scale=0.0)
            return "dark"
        self.apply(world, rng.uniform(0.0, 0.05, size=n), None, None, float(rng.uniform(0.02, 0.1)),
                   emission_scale=0.0, torch=float(rng.uniform(0.5, 1.0)))
        return "very-dark"


def _rot(yaw: float) -> np.ndarray:
    return np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])


def camera_offset(world: World) -> np.ndarray:
    """The camera's planar position in the robot's base frame (m): teleporting the base turns the
    camera about the base, which also moves it; views b are made by turning about the camera."""
    world.teleport(Pose2D(0.0, 0.0, 0.0))
    return world.data.cam_xpos[world._cam][:2].copy()


# --- data -----------------------------------------------------------------------------------
def render_room(seed: int, n: int, args: Args, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """`n` places along the route of room `seed`: stratified arc length, lateral and yaw jitter;
    each render under `Lights.randomise` lighting, through the navigation camera's sensor model."""
    world = World(random_room(seed), camera=CAMERA, perturbations=(_Torch(),))
    lights = Lights.of(world)
    camera = sensor(CAMERA.width)
    route = world.scene.route
    offset = camera_offset(world)
    s = (np.arange(n) + rng.random(n)) / n * route.length
    out: dict[str, list] = {"a": [], "b": [], "xy": [], "yaw": [], "dyaw": []}
    for si in s:
        xy = route.point_at(si)
        h = route.heading_at(si)
        normal = np.array([-math.sin(h), math.cos(h)])
        xy = xy + normal * rng.uniform(-args.lateral_m, args.lateral_m)
        yaw = h + math.radians(rng.uniform(-args.yaw_jitter_deg, args.yaw_jitter_deg))
        dyaw = math.radians(rng.uniform(-args.max_dyaw_deg, args.max_dyaw_deg))
        cam = xy + _rot(yaw) @ offset
        for key, y in (("a", yaw), ("b", yaw + dyaw)):
            lights.randomise(world, rng)
            base = cam - _rot(y) @ offset  # turn about the camera, not the base: a pure rotation
            world.teleport(Pose2D(float(base[0]), float(base[1]), float(y)))
            out[key].append(resize(camera.expose(world.render()[0], rng), args.input_size))
        out["xy"].append(cam)
        out["yaw"].append(yaw)
        out["dyaw"].append(dyaw)
    world.close()
    return {k: np.asarray(v) for k, v in out.items()}


def training_seeds(args: Args) -> list[int]:
    """The training rooms' seeds: `args.rooms` consecutive seeds from TRAIN_SEEDS, offset by `args.seed`."""
    return [TRAIN_SEEDS[0] + args.seed * args.rooms + i for i in range(args.rooms)]


def render_training_set(args: Args, show_progress: bool = True) -> Views:
    """`args.views_per_room` places in each training room (`training_seeds`), room by room, each room
    on its own generator seeded by (args.seed, room seed)."""
    seeds = training_seeds(args)
    parts = []
    with progress_bar(show_progress) as bar:
        task = bar.add_task("render training rooms", total=len(seeds))
        for seed in seeds:
            parts.append(render_room(seed, args.views_per_room, args, np.random.default_rng([args.seed, seed])))
            bar.advance(task)
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    room = np.repeat(np.arange(len(seeds)), args.views_per_room)
    return Views(cat["a"], cat["b"], cat["xy"], cat["yaw"], cat["dyaw"], room, INTRINSICS, tuple(seeds))


# --- held-out views ---------------------------------------------------------------------------
def render_eval_room(seed: int, args: Args) -> dict[str, np.ndarray]:
    """Database along the route every eval_spacing_m (built lighting) and a query at each place
    (lateral +-0.15 m, yaw +-3 deg, every light dimmed to 0.4) - the lab test's protocol - plus,
    per place, the database view turned about the camera by U(-8, 8) deg and dimmed (stage II), and
    a hard query (lateral +-0.5 m, yaw +-10 deg, random lighting as in training, through the
    camera's sensor model; its place is the route point it was displaced from), and queries as the
    lab's dark and very-dark repeats see them (lateral +-0.15 m, yaw +-3 deg, through the camera's
    auto exposure and noise): "dark", one light source left at x0.3, and "very_dark", every light
    at x0.02 with the robot's torch on."""
    rng = np.random.default_rng([seed, 1])
    world = World(random_room(seed), camera=CAMERA, perturbations=(_Torch(),))
    lights = Lights.of(world)
    camera = sensor(CAMERA.width)
    n_lights = len(lights.diffuse)
    lit = [i for i in range(n_lights) if lights.active[i]]
    route = world.scene.route
    offset = camera_offset(world)
    s = np.arange(0.0, route.length, args.eval_spacing_m)
    out: dict[str, list] = {"db": [], "q": [], "db_xy": [], "q_xy": [], "rot": [], "rot_dyaw": [], "hard": [],
                            "dark": [], "very_dark": [], "dark_xy": []}
    for si in s:
        xy, h = route.point_at(si), route.heading_at(si)
        lights.apply(world)
        world.teleport(Pose2D(float(xy[0]), float(xy[1]), h))
        out["db"].append(world.render()[0])
        out["db_xy"].append(xy)
        xq = xy + np.array([-math.sin(h), math.cos(h)]) * rng.uniform(-0.15, 0.15)
        lights.apply(world, 0.4)
        world.teleport(Pose2D(float(xq[0]), float(xq[1]), h + math.radians(rng.uniform(-3, 3))))
        out["q"].append(world.render()[0])
        out["q_xy"].append(xq)
        # stage II: the database view turned about the camera by a known yaw, dimmed
        dyaw = math.radians(rng.uniform(-8.0, 8.0))
        cam = xy + _rot(h) @ offset
        base = cam - _rot(h + dyaw) @ offset
        world.teleport(Pose2D(float(base[0]), float(base[1]), h + dyaw))
        out["rot"].append(world.render()[0])
        out["rot_dyaw"].append(dyaw)
        # hard: displaced up to 0.5 m sideways and 10 deg, training-style random lighting
        xh = xy + np.array([-math.sin(h), math.cos(h)]) * rng.uniform(-0.5, 0.5)
        lights.randomise(world, rng)
        world.teleport(Pose2D(float(xh[0]), float(xh[1]), h + math.radians(rng.uniform(-10, 10))))
        out["hard"].append(camera.expose(world.render()[0], rng))
        # the lab's dark and very-dark repeats: one pose, two lightings, the camera's sensor model
        xd = xy + np.array([-math.sin(h), math.cos(h)]) * rng.uniform(-0.15, 0.15)
        world.teleport(Pose2D(float(xd[0]), float(xd[1]), h + math.radians(rng.uniform(-3, 3))))
        one = np.zeros(n_lights, bool)
        one[lit[int(rng.integers(len(lit)))]] = True
        lights.apply(world, 0.3, one, headlight_scale=0.3, emission_scale=0.0)
        out["dark"].append(camera.expose(world.render()[0], rng))
        lights.apply(world, 0.02, None, headlight_scale=0.05, emission_scale=0.0, torch=0.8)
        out["very_dark"].append(camera.expose(world.render()[0], rng))
        out["dark_xy"].append(xd)
    world.close()
    return {k: np.asarray(v) for k, v in out.items()}


def render_held_out(args: Args, rooms: int | None = None) -> HeldOut:
    """The first `rooms` (default `args.eval_rooms`) held-out rooms (HELDOUT_SEEDS), by `render_eval_room`."""
    seeds = [HELDOUT_SEEDS[0] + i for i in range(args.eval_rooms if rooms is None else rooms)]
    return HeldOut([render_eval_room(s, args) for s in seeds], seeds, INTRINSICS,
                   " ".join(render_eval_room.__doc__.split()))


# --- commands ---------------------------------------------------------------------------------
def train_features(argv: list[str]) -> int:
    """`tnr train features [...]`: render the training and held-out rooms, then train the shipped
    features on the arrays (`models.train_features.run`), which writes the weights and manifest."""
    import torch

    from models import train_features as tf
    from models.feature_eval import benchmark, print_benchmark

    args = tf.parse(argv)
    torch.set_num_threads(2)
    t_start = time.perf_counter()
    bench = benchmark(repeats=10 if not args.bench else 20)
    print_benchmark(bench)
    if args.bench:
        return 0
    t = time.perf_counter()
    views = render_training_set(args)
    t_render = time.perf_counter() - t
    held_out = render_held_out(args)
    with progress_bar() as bar:
        task = None

        def progress(done: int, total: int, text: str) -> None:
            nonlocal task
            if task is None:
                task = bar.add_task("train", total=total)
            bar.update(task, completed=done, description=text)

        tf.run(args, views, held_out, bench=bench, camera=asdict(CAMERA), render_seconds=t_render,
               command=" ".join(["tnr train features", *argv]), t_start=t_start, progress=progress)
    return 0


def eval_features(argv: list[str]) -> int:
    """`tnr eval features [--weights FILE] [--eval-rooms N]`: the held-out evaluation of `tnr train
    features` (same rooms, same protocol) for a weight file, e.g. an earlier commit's, printed as JSON."""
    import argparse
    import json

    import torch

    from models.feature_eval import held_out_eval
    from models.features import WEIGHTS_DIR, load_checkpoint, read_manifest

    d = Args()
    p = argparse.ArgumentParser(prog="tnr eval features", description=eval_features.__doc__.splitlines()[0])
    p.add_argument("--weights", type=str, default=str(WEIGHTS_DIR / read_manifest()["file"]))
    p.add_argument("--eval-rooms", type=int, default=d.eval_rooms)
    a = p.parse_args(argv)
    torch.set_num_threads(2)
    ext = load_checkpoint(a.weights, d.input_size, d.pooling)
    held_out = render_held_out(d, a.eval_rooms)
    print(json.dumps(held_out_eval(ext.net, held_out, d.input_size, (d.pooling,)), indent=2))
    return 0
