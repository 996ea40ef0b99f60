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
from nav.types import CameraIntrinsics, Command, Frame, Odometry, Pose2D
from scenes.spec import SceneSpec
from sim.perturb import Perturbation
from sim.robot import CameraConfig, OdometryConfig, RobotSpec, WheelOdometry, husky_like


class World:
    """One episode's world. Builds from a fresh `SceneSpec` (the spec's MJCF is consumed)."""

    def __init__(self, scene: SceneSpec, robot: RobotSpec | None = None, camera: CameraConfig = CameraConfig(),
                 odometry: OdometryConfig = OdometryConfig(), physics_dt: float = 0.001, seed: int = 0,
                 perturbations: Sequence[Perturbation] = (), observer_camera: CameraConfig | None = None) -> None:
        """`observer_camera`: the camera settings of the frames only observers see (`observe(
        for_observers=True)`), rendered from the same camera body by a renderer of their own, e.g.
        the DSL networks' 320 x 240 raw frames with depth beside a navigator's 160 x 120; None
        (default): observers' frames are rendered with `camera`."""
        self.scene = scene
        self.perturbations = list(perturbations)
        # one generator per perturbation, spawned from the seed: adding one leaves the others' draws alone
        self._prng = [np.random.default_rng([seed, 1000 + i]) for i in range(len(self.perturbations))]
        self._camera_rng = np.random.default_rng([seed, 999])  # sensor noise
        # sensor noise of renders only observers see: they leave the navigator's noise draws alone
        self._observer_rng = np.random.default_rng([seed, 998])
        # and their perturbations' camera effects draw from streams of their own, for the same reason
        self._observer_prng = [np.random.default_rng([seed, 2000 + i]) for i in range(len(self.perturbations))]
        self.camera = camera
        self.observer_camera = observer_camera or camera
        self.robot = robot or husky_like(camera)
        ow, oh = scene.offscreen
        for name, cam in (("camera", camera), ("observer_camera", self.observer_camera)):
            if cam.width > ow or cam.height > oh:
                raise RenderError(
                    f"{name} {cam.width}x{cam.height} is larger than the offscreen buffer {ow}x{oh}: lower "
                    f"{name}.width/height or build the scene with offscreen=({cam.width}, {cam.height}) "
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
                have = sorted(e.name for e in robot_root.find_all(kind) if e.name)
                fields = {"joint": "left_joints / right_joints", "actuator": "left_actuators / right_actuators",
                          "camera": "camera"}[kind]
                raise SceneError(f"robot MJCF {robot_root.model!r} has no {kind} named {name!r} (its {kind}s: "
                                 f"{', '.join(have) or 'none'}): fix the name in the scenario's [robot] {fields} "
                                 f"(RobotSpec's {kind} names)")
            return el.full_identifier

        sp = self.robot
        # per side, every wheel joint (their mean angle is the side's) and every velocity actuator
        self._qadr = [[self.model.joint(ident("joint", j)).qposadr[0] for j in sp.joints(side)]
                      for side in ("left", "right")]
        self._act = [[self.model.actuator(ident("actuator", a)).id for a in sp.actuators(side)]
                     for side in ("left", "right")]
        self._cam = self.model.camera(ident("camera", sp.camera or "tnr_camera")).id
        self.model.cam_fovy[self._cam] = camera.fovy_deg
        if observer_camera is not None and observer_camera.fovy_deg != camera.fovy_deg:
            raise RenderError(f"observer_camera.fovy_deg = {observer_camera.fovy_deg} differs from camera.fovy_deg = "
                              f"{camera.fovy_deg}: both render from the robot's one camera; give them the same "
                              f"field of view")
        # MuJoCo's clip planes are fractions of the model's extent: state them in metres
        self.model.vis.map.znear = camera.near_m / self.model.stat.extent
        self.model.vis.map.zfar = camera.far_m / self.model.stat.extent
        free = self.model.joint(free_joint.full_identifier)
        self._free_q, self._free_v = free.qposadr[0], free.dofadr[0]
        self._ground_offset = self._lowest_contact_below_origin(int(free.bodyid[0]))
        self.intrinsics = CameraIntrinsics(camera.width, camera.height, math.radians(camera.fovy_deg))
        oc = self.observer_camera
        self.observer_intrinsics = CameraIntrinsics(oc.width, oc.height, math.radians(oc.fovy_deg))
        try:
            self.renderer = mujoco.Renderer(self.model, camera.height, camera.width)
            self._observer_renderer = (None if observer_camera is None
                                       else mujoco.Renderer(self.model, oc.height, oc.width))
        except Exception as exc:  # GL failures surface as several exception types
            raise RenderError(
                f"cannot create an offscreen OpenGL context (MUJOCO_GL={__import__('os').environ.get('MUJOCO_GL')}): "
                f"{exc}. Install EGL/Mesa (apt-get install libegl1 libgl1-mesa-dri) or set MUJOCO_GL=egl "
                f"before importing sim") from exc
        self.odometry = WheelOdometry(sp.wheel_radius, sp.track_width, odometry, np.random.default_rng(seed))
        self._observer_odo = (0.0, 0.0)  # (distance, heading) at the previous observers' frame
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
        self._observer_odo = (0.0, 0.0)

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
        # set the robot on the ground below (x, y) by its lowest collision geom (its wheels), 2 mm up
        q[a:a + 3] = [pose.x, pose.y, self._ground_z(pose.x, pose.y) + self._ground_offset + 0.002]
        q[a + 3:a + 7] = [math.cos(pose.yaw / 2), 0.0, 0.0, math.sin(pose.yaw / 2)]
        self.data.qvel[self._free_v:self._free_v + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    # --- acting and sensing -------------------------------------------------------------------
    def apply(self, cmd: Command) -> None:
        """Set wheel-velocity targets for a body command (v m/s, omega rad/s)."""
        r, half = self.robot.wheel_radius, self.robot.track_width / 2.0
        lim = self.robot.max_wheel_speed
        self.set_wheel_speeds(np.clip((cmd.v - cmd.omega * half) / r, -lim, lim),
                              np.clip((cmd.v + cmd.omega * half) / r, -lim, lim))

    def set_wheel_speeds(self, left: float, right: float) -> None:
        """Set the sides' wheel-speed targets (rad/s): every actuator of a side gets its side's
        (`apply` calls it; calibration in `tnr robot check` calls it directly)."""
        self.data.ctrl[self._act[0]] = left
        self.data.ctrl[self._act[1]] = right

    def advance(self, dt: float) -> None:
        """Step physics for dt seconds, then integrate the wheel encoders."""
        mujoco.mj_step(self.model, self.data, nstep=max(1, round(dt / self.physics_dt)))
        self.odometry.update(*self._wheel_angles())

    def render(self, for_observers: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        """RGB (HxWx3 uint8) and, if the camera has depth on, metric depth (HxW float32, m).
        `for_observers`: a render no navigator sees, with the observer camera's settings and its
        sensor noise from a stream of its own."""
        camera = self.observer_camera if for_observers else self.camera
        renderer = (self._observer_renderer or self.renderer) if for_observers else self.renderer
        renderer.update_scene(self.data, camera=self._cam)
        rgb = camera.expose(renderer.render(), self._observer_rng if for_observers else self._camera_rng)
        depth = None
        if camera.depth:
            renderer.enable_depth_rendering()
            renderer.update_scene(self.data, camera=self._cam)
            depth = renderer.render().astype(np.float32)
            renderer.disable_depth_rendering()
        return rgb, depth

    def observe(self, for_observers: bool = False) -> Frame:
        """What the robot senses now: time, camera image(s), wheel odometry (after the perturbations'
        camera effects). `for_observers`: a frame only observers see (see `render`); its odometry
        increments run from the previous such frame and leave the navigator's alone, and the
        perturbations' camera effects on it draw from streams of their own."""
        rgb, depth = self.render(for_observers)
        if for_observers:
            o = self.odometry
            d0, h0 = self._observer_odo
            odo = Odometry(o.distance, o.heading, o.distance - d0, o.heading - h0)
            self._observer_odo = (o.distance, o.heading)
        else:
            odo = self.odometry.read()
        frame = Frame(self.t, rgb, depth, odo)
        for p, rng in zip(self.perturbations, self._observer_prng if for_observers else self._prng):
            frame = p.on_observe(frame, rng)
        return frame

    def perturb(self, s: float) -> None:
        """Run the perturbations' per-step hooks at ground-truth progress s (m) along the taught path."""
        for p, rng in zip(self.perturbations, self._prng):
            p.on_step(self, self.t, s, rng)

    def close(self) -> None:
        self.renderer.close()
        if self._observer_renderer is not None:
            self._observer_renderer.close()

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
        return float(np.mean(self.data.qpos[self._qadr[0]])), float(np.mean(self.data.qpos[self._qadr[1]]))

    def _lowest_contact_below_origin(self, body: int) -> float:
        """How far (m) the robot's lowest collision geom lies below its attachment origin at rest:
        what it is lifted by to stand on the ground (0 for a robot whose origin is on the ground;
        negative for one whose wheels hang above its origin: it is lowered)."""
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)
        origin_z = float(d.xpos[body][2])
        lowest = np.inf
        for g in range(m.ngeom):
            if int(m.body_rootid[m.geom_bodyid[g]]) != body or not (m.geom_contype[g] or m.geom_conaffinity[g]):
                continue
            R = d.geom_xmat[g].reshape(3, 3)
            centre, half = m.geom_aabb[g][:3], m.geom_aabb[g][3:]
            lowest = min(lowest, float(d.geom_xpos[g][2] + R[2] @ centre - np.abs(R[2]) @ half))
        # to 0.1 mm: a robot built on the ground (ours: 7e-18 m) is left exactly where it was
        return round(origin_z - lowest, 4) if np.isfinite(lowest) else 0.0
