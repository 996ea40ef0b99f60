"""The simulated world: scene + robot compiled into one MuJoCo model, stepped and rendered headless.

Physics at 1 kHz by default; the offscreen camera renders with the settings that keep a frame in
milliseconds (no shadow map, no multisampling: FINDINGS.md). Ground truth (`pose`) is for the
harness and the metrics only; navigators get `observe()`.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np

from nav.errors import RenderError, SceneError
from nav.types import CameraIntrinsics, Command, Frame, Pose2D
from scenes.spec import SceneSpec
from sim.perturb import Perturbation
from sim.robot import CameraConfig, OdometryConfig, RobotSpec, WheelOdometry, husky_like


class World:
    """One episode's world. Builds from a fresh `SceneSpec` (the spec's MJCF is consumed)."""

    def __init__(self, scene: SceneSpec, robot: RobotSpec | None = None, camera: CameraConfig = CameraConfig(),
                 odometry: OdometryConfig = OdometryConfig(), physics_dt: float = 0.001, seed: int = 0,
                 perturbations: Sequence[Perturbation] = ()) -> None:
        self.scene = scene
        self.perturbations = list(perturbations)
        # one generator per perturbation, spawned from the seed: adding one leaves the others' draws alone
        self._prng = [np.random.default_rng([seed, 1000 + i]) for i in range(len(self.perturbations))]
        self._camera_rng = np.random.default_rng([seed, 999])  # sensor noise
        # sensor noise of renders only observers see: they leave the navigator's noise draws alone
        self._observer_rng = np.random.default_rng([seed, 998])
        self.camera = camera
        self.robot = robot or husky_like(camera)
        ow, oh = scene.offscreen
        if camera.width > ow or camera.height > oh:
            raise RenderError(
                f"camera {camera.width}x{camera.height} is larger than the offscreen buffer {ow}x{oh}: lower "
                f"camera.width/height or build the scene with offscreen=({camera.width}, {camera.height}) "
                f"(MJCF <visual><global offwidth offheight>)")
        root = scene.mjcf
        root.option.timestep = physics_dt
        root.option.integrator = "implicitfast"  # velocity actuators are stiff: integrate them implicitly
        robot_root = self.robot.load()
        attach = root.attach(robot_root)
        free_joint = attach.add("freejoint", name="robot_free")
        s = scene.start
        attach.pos = [s.x, s.y, 0.0]
        attach.euler = [0.0, 0.0, s.yaw]
        for p, rng in zip(self.perturbations, self._prng):
            p.on_build(root, robot_root, rng)
        try:
            self.model = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
        except ValueError as exc:
            raise SceneError(f"scene {scene.name!r} (variant {scene.variant!r}) does not compile with robot "
                             f"{robot_root.model!r}: {exc}") from exc
        self.data = mujoco.MjData(self.model)
        self.physics_dt = physics_dt
        self._floor_ids = {i for i in range(self.model.ngeom)
                           if int(self.model.geom_type[i]) in (int(mujoco.mjtGeom.mjGEOM_PLANE),
                                                               int(mujoco.mjtGeom.mjGEOM_HFIELD))}

        def ident(kind: str, name: str) -> str:
            el = robot_root.find(kind, name)
            if el is None:
                raise SceneError(f"robot MJCF has no {kind} named {name!r}: fix RobotSpec.{kind} names")
            return el.full_identifier

        sp = self.robot
        self._qadr = [self.model.joint(ident("joint", j)).qposadr[0] for j in (sp.left_joint, sp.right_joint)]
        self._act = [self.model.actuator(ident("actuator", a)).id for a in (sp.left_actuator, sp.right_actuator)]
        self._cam = self.model.camera(ident("camera", sp.camera)).id
        self.model.cam_fovy[self._cam] = camera.fovy_deg
        # MuJoCo's clip planes are fractions of the model's extent: state them in metres
        self.model.vis.map.znear = camera.near_m / self.model.stat.extent
        self.model.vis.map.zfar = camera.far_m / self.model.stat.extent
        free = self.model.joint(free_joint.full_identifier)
        self._free_q, self._free_v = free.qposadr[0], free.dofadr[0]
        self.intrinsics = CameraIntrinsics(camera.width, camera.height, math.radians(camera.fovy_deg))
        try:
            self.renderer = mujoco.Renderer(self.model, camera.height, camera.width)
        except Exception as exc:  # GL failures surface as several exception types
            raise RenderError(
                f"cannot create an offscreen OpenGL context (MUJOCO_GL={__import__('os').environ.get('MUJOCO_GL')}): "
                f"{exc}. Install EGL/Mesa (apt-get install libegl1 libgl1-mesa-dri) or set MUJOCO_GL=egl "
                f"before importing sim") from exc
        self.odometry = WheelOdometry(sp.wheel_radius, sp.track_width, odometry, np.random.default_rng(seed))
        self.reset()

    # --- state ---------------------------------------------------------------------------
    def reset(self, pose: Pose2D | None = None) -> None:
        """Put the robot at `pose` (default: the scene's start), at rest, and zero the odometry."""
        mujoco.mj_resetData(self.model, self.data)
        self.teleport(pose or self.scene.start)
        for p, rng in zip(self.perturbations, self._prng):
            p.on_reset(self, rng)
        mujoco.mj_step(self.model, self.data, nstep=50)  # settle on the wheels
        self.data.time = 0.0
        self.odometry.reset(*self._wheel_angles())

    @property
    def t(self) -> float:
        return float(self.data.time)

    def pose(self) -> Pose2D:
        """Ground-truth planar pose of the robot's base (world frame). Harness and metrics only."""
        q = self.data.qpos[self._free_q:self._free_q + 7]
        w, x, y, z = q[3:7]
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        return Pose2D(float(q[0]), float(q[1]), yaw)

    def teleport(self, pose: Pose2D) -> None:
        """Move the robot to `pose` at rest. The odometry is not told (wheel angles are kept)."""
        q = self.data.qpos
        a = self._free_q
        # the robot MJCF puts its base at wheel height: place it on the ground below (x, y)
        q[a:a + 3] = [pose.x, pose.y, self._ground_z(pose.x, pose.y) + 0.002]
        q[a + 3:a + 7] = [math.cos(pose.yaw / 2), 0.0, 0.0, math.sin(pose.yaw / 2)]
        self.data.qvel[self._free_v:self._free_v + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    # --- acting and sensing -------------------------------------------------------------------
    def apply(self, cmd: Command) -> None:
        """Set wheel-velocity targets for a body command (v m/s, omega rad/s)."""
        r, half = self.robot.wheel_radius, self.robot.track_width / 2.0
        lim = self.robot.max_wheel_speed
        self.data.ctrl[self._act[0]] = np.clip((cmd.v - cmd.omega * half) / r, -lim, lim)
        self.data.ctrl[self._act[1]] = np.clip((cmd.v + cmd.omega * half) / r, -lim, lim)

    def advance(self, dt: float) -> None:
        """Step physics for dt seconds, then integrate the wheel encoders."""
        mujoco.mj_step(self.model, self.data, nstep=max(1, round(dt / self.physics_dt)))
        self.odometry.update(*self._wheel_angles())

    def render(self, for_observers: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        """RGB (HxWx3 uint8) and, if the camera has depth on, metric depth (HxW float32, m).
        `for_observers`: a render no navigator sees, its sensor noise from a stream of its own."""
        self.renderer.update_scene(self.data, camera=self._cam)
        rgb = self.camera.expose(self.renderer.render(), self._observer_rng if for_observers else self._camera_rng)
        depth = None
        if self.camera.depth:
            self.renderer.enable_depth_rendering()
            self.renderer.update_scene(self.data, camera=self._cam)
            depth = self.renderer.render().astype(np.float32)
            self.renderer.disable_depth_rendering()
        return rgb, depth

    def observe(self, for_observers: bool = False) -> Frame:
        """What the robot senses now: time, camera image(s), wheel odometry (after the perturbations'
        camera effects). `for_observers`: a frame only observers see (see `render`); its odometry
        increments run from the previous such frame."""
        rgb, depth = self.render(for_observers)
        frame = Frame(self.t, rgb, depth, self.odometry.read())
        for p, rng in zip(self.perturbations, self._prng):
            frame = p.on_observe(frame, rng)
        return frame

    def perturb(self, s: float) -> None:
        """Run the perturbations' per-step hooks at ground-truth progress s (m) along the taught path."""
        for p, rng in zip(self.perturbations, self._prng):
            p.on_step(self, self.t, s, rng)

    def close(self) -> None:
        self.renderer.close()

    def _ground_z(self, x: float, y: float) -> float:
        """Height (m) of the ground under (x, y): a ray cast down through the static world geoms."""
        z = -np.inf
        top, down = np.array([x, y, 50.0]), np.array([0.0, 0.0, -1.0])
        for g in self._floor_ids:  # only planes and height fields: not tables, not the ceiling
            if int(self.model.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_HFIELD):
                dist = mujoco.mj_rayHfield(self.model, self.data, g, top, down)
                if dist >= 0:
                    z = max(z, 50.0 - dist)
            else:
                z = max(z, float(self.data.geom_xpos[g][2]))
        return float(z) if np.isfinite(z) else 0.0

    def _wheel_angles(self) -> tuple[float, float]:
        return float(self.data.qpos[self._qadr[0]]), float(self.data.qpos[self._qadr[1]])
