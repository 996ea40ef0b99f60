"""The simulated robot: a small spec any MJCF differential-drive robot can fill, our Husky-sized
default, and wheel-encoder odometry with configurable noise and slip."""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from dm_control import mjcf

from nav.errors import ConfigError
from nav.types import Odometry


@dataclass(frozen=True)
class CameraConfig:
    """Forward camera: resolution (px), vertical field of view (deg), depth on or off, and the
    sensor model: auto exposure (gain towards a target brightness) with gain-scaled read noise."""

    width: int = 320
    height: int = 240
    fovy_deg: float = 45.0  # ~58 deg horizontal at 4:3, close to a RealSense D435 colour stream
    depth: bool = False
    auto_exposure: bool = False
    """Gain a dim image up towards `ae_target` mean brightness (never below gain 1), as a robot
    camera's auto exposure does (the D435's colour stream runs it by default). Off: raw renders."""
    ae_target: float = 110.0
    """Mean image brightness (0-255) auto exposure aims at."""
    ae_max_gain: float = 8.0
    """Largest gain auto exposure may apply."""
    read_noise: float = 1.0
    """Sensor noise std (0-255 units) at gain 1 when auto exposure is on; it grows with the gain."""
    near_m: float = 0.05
    """Near clip plane (m). MuJoCo states its clip planes as fractions of the model's extent, so the
    World converts: with MuJoCo's own setting the near plane lay 2.7 m ahead on the campus (the
    ground up to 2.8 m ahead was never drawn) and 0.5 m in the lab."""
    far_m: float = 500.0
    """Far clip plane (m); the district's far corners are ~250 m away."""

    def __post_init__(self) -> None:
        if self.width < 16 or self.height < 16:
            raise ConfigError(f"camera width/height must be >= 16 px, got {self.width}x{self.height}")
        if not 10.0 <= self.fovy_deg <= 150.0:
            raise ConfigError(f"camera fovy_deg must be in [10, 150], got {self.fovy_deg}")
        if not (0.0 < self.near_m < self.far_m):
            raise ConfigError(f"camera near_m and far_m must satisfy 0 < near_m < far_m (m), got {self.near_m}, "
                              f"{self.far_m}")
        if not (0.0 < self.ae_target < 255.0 and self.ae_max_gain >= 1.0 and self.read_noise >= 0.0):
            raise ConfigError("camera ae_target must be in (0, 255), ae_max_gain >= 1 and read_noise >= 0, got "
                              f"{self.ae_target}, {self.ae_max_gain}, {self.read_noise}")

    def expose(self, rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The sensor's image of a rendered frame: auto-exposure gain and read noise (if enabled)."""
        if not self.auto_exposure:
            return rgb.copy()
        gain = float(np.clip(self.ae_target / max(float(rgb.mean()), 1e-3), 1.0, self.ae_max_gain))
        out = rgb.astype(np.float32) * gain
        if self.read_noise > 0:
            out += rng.standard_normal(out.shape, dtype=np.float32) * np.float32(self.read_noise * gain)
        return np.clip(out + 0.5, 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class RobotSpec:
    """How the simulator drives and reads a differential-drive (or skid-steer) robot given as MJCF.

    The names are those inside the robot's own MJCF (before it is attached to a scene). Each side
    may have several wheels (skid steer): give a tuple of joints and of velocity actuators per side;
    every actuator of a side gets the same wheel-speed target and the odometry reads the mean wheel
    angle of the side. Wheel radius and track width (m) convert (v, omega) to wheel speeds and wheel
    angles to odometry (for skid steer, the *effective* track: `tnr robot check` calibrates it).

    An ordinary third-party file is taken as it is (`prepare`): its `<option>` is dropped (the
    world's physics settings rule), a free joint of its root body is removed (the world attaches
    the robot with its own), its lights are removed (the scene lights the world), and each World
    gets a fresh copy. `camera` None: a camera named "tnr_camera" is added to the root body at
    `camera_pos` (m, in the root body's frame), looking along its +x, pitched down by
    `camera_pitch_deg`.
    """

    mjcf_model: mjcf.RootElement | Path
    left_joint: str | tuple[str, ...]
    right_joint: str | tuple[str, ...]
    left_actuator: str | tuple[str, ...]
    right_actuator: str | tuple[str, ...]
    camera: str | None
    wheel_radius: float
    track_width: float
    max_wheel_speed: float = 12.0  # rad/s
    camera_pos: tuple[float, float, float] = (0.3, 0.0, 0.3)
    camera_pitch_deg: float = 0.0

    def joints(self, side: str) -> tuple[str, ...]:
        """The wheel joints of "left" or "right"."""
        j = self.left_joint if side == "left" else self.right_joint
        return (j,) if isinstance(j, str) else tuple(j)

    def actuators(self, side: str) -> tuple[str, ...]:
        """The velocity actuators of "left" or "right"."""
        a = self.left_actuator if side == "left" else self.right_actuator
        return (a,) if isinstance(a, str) else tuple(a)

    def load(self) -> mjcf.RootElement:
        """A fresh copy of the robot's MJCF root (parsed from file if a path was given), prepared
        for attaching (see the class docstring)."""
        if isinstance(self.mjcf_model, mjcf.RootElement):
            root = copy.deepcopy(self.mjcf_model)  # the original is never attached: any number of Worlds
        else:
            path = Path(self.mjcf_model)
            if not path.is_file():
                raise ConfigError(f"robot MJCF {path} does not exist: pass a path to an MJCF file")
            try:
                root = mjcf.from_path(str(path))
            except Exception as exc:  # dm_control raises ValueError, KeyError, lxml errors...
                raise ConfigError(f"robot MJCF {path} cannot be read: {exc}") from None
        prepare(root, self)
        return root


def prepare(root: mjcf.RootElement, spec: RobotSpec | None = None) -> list[str]:
    """Make a third-party robot MJCF attachable, in place; returns what was changed, in words."""
    notes = []
    attrs = [k for k, v in root.option.get_attributes().items() if v is not None]
    if attrs:
        for k in attrs:
            root.option.set_attributes(**{k: None})
        notes.append(f"dropped its <option> ({', '.join(attrs)}): the world's physics settings apply")
    for child in root.option.all_children():  # <flag>: a singleton, cleared the same way
        flags = [k for k, v in child.get_attributes().items() if v is not None]
        for k in flags:
            child.set_attributes(**{k: None})
        if flags:
            notes.append(f"dropped its <option><{child.tag}> ({', '.join(flags)})")
    for body in root.worldbody.get_children("body"):
        free = body.get_children("freejoint")
        for j in ([free] if free is not None else []) + [j for j in body.get_children("joint") if j.type == "free"]:
            notes.append(f"removed the free joint {j.name or '(unnamed)'!r} of body {body.name!r}: the world attaches "
                         f"the robot with its own")
            j.remove()
    for light in root.find_all("light"):
        notes.append(f"removed the light {light.name or '(unnamed)'!r}: the scene lights the world")
        light.remove()
    if spec is not None and spec.camera is None:
        bodies = root.worldbody.get_children("body")
        if not bodies:
            raise ConfigError("robot MJCF has no body in its worldbody: nothing to mount a camera on")
        p = math.radians(spec.camera_pitch_deg)
        # MuJoCo cameras look along their -z with +y up: xyaxes (0,-1,0),(sin p,0,cos p) looks along +x, p down
        bodies[0].add("camera", name="tnr_camera", pos=list(spec.camera_pos),
                      xyaxes=[0, -1, 0, math.sin(p), 0, math.cos(p)])
        notes.append(f"added a camera 'tnr_camera' to body {bodies[0].name!r} at {tuple(spec.camera_pos)}, pitched "
                     f"{spec.camera_pitch_deg:g} deg down")
    return notes


CAMERA_MOUNT = (0.45, 0.0, 0.55)
"""The testbed robot's camera in its base frame, the base on the ground (m): 0.45 m ahead of the
axle, 0.55 m up (nav.vo.ORBVOConfig.mount_xyz)."""


def husky_like(camera: CameraConfig = CameraConfig()) -> RobotSpec:
    """A robot of the Clearpath Husky A200's size (SSM-Nav Sec. IV-C): 0.99 x 0.67 m, 50 kg,
    wheel radius 0.165 m, track 0.555 m; two driven wheels on hinges with velocity actuators and
    two frictionless sprung casters; a forward camera 0.55 m above the ground."""
    r, track = 0.165, 0.555
    root = mjcf.RootElement(model="husky_like")
    root.compiler.angle = "radian"
    base = root.worldbody.add("body", name="base", pos=[0, 0, r])
    base.add("geom", name="chassis", type="box", size=[0.495, 0.25, 0.09], pos=[0, 0, 0.06], mass=45.0,
             rgba=[0.85, 0.7, 0.1, 1])
    base.add("geom", name="deck", type="box", size=[0.3, 0.2, 0.04], pos=[0, 0, 0.19], mass=2.0,
             rgba=[0.15, 0.15, 0.15, 1])
    # casters: frictionless (condim 1) spheres on soft vertical springs, so that the driven wheels
    # carry nearly all the weight (full traction) on flat and on uneven ground, and the casters
    # only catch pitching
    for x in (0.38, -0.38):
        end = "f" if x > 0 else "b"
        caster = base.add("body", name=f"caster_{end}_mount", pos=[x, 0, -r + 0.055])
        caster.add("joint", name=f"caster_{end}_spring", type="slide", axis=[0, 0, 1], stiffness=4000.0,
                   damping=200.0, range=[-0.04, 0.04], limited=True, springref=0.0)
        # priority 1: the contact takes the caster's condim 1 (frictionless), not the floor's 3
        caster.add("geom", name=f"caster_{end}", type="sphere", size=[0.055], condim=1, priority=1, mass=0.5,
                   rgba=[0.2, 0.2, 0.2, 1])
    for side, y in (("left", track / 2), ("right", -track / 2)):
        wheel = base.add("body", name=f"{side}_wheel", pos=[0, y, 0])
        wheel.add("joint", name=f"{side}_wheel_joint", type="hinge", axis=[0, 1, 0], damping=0.05)
        # contact through a sphere: one contact point in the wheel's mid-plane, as in the ideal
        # differential drive (a cylinder's rim contacts skid against each other in turns)
        wheel.add("geom", name=f"{side}_tyre", type="sphere", size=[r], mass=2.0, friction=[1.2, 0.01, 0.001],
                  condim=3, group=3, rgba=[0.1, 0.1, 0.1, 0])
        wheel.add("geom", name=f"{side}_tyre_visual", type="cylinder", size=[r, 0.05], euler=[math.pi / 2, 0, 0],
                  contype=0, conaffinity=0, mass=0.0, rgba=[0.1, 0.1, 0.1, 1])
        root.actuator.add("velocity", name=f"{side}_motor", joint=f"{side}_wheel_joint", kv=80.0,
                          forcerange=[-120, 120], forcelimited=True)
    # MuJoCo cameras look along their -z with +y up: xyaxes (0,-1,0),(0,0,1) looks along body +x.
    base.add("camera", name="front", pos=[CAMERA_MOUNT[0], CAMERA_MOUNT[1], CAMERA_MOUNT[2] - r], xyaxes=[0, -1, 0, 0, 0, 1], fovy=camera.fovy_deg)
    return RobotSpec(root, "left_wheel_joint", "right_wheel_joint", "left_motor", "right_motor", "front", r, track)



@dataclass(frozen=True)
class OdometryConfig:
    """Wheel-encoder errors: per-wheel scale error (fraction), white noise on each wheel's travel
    (m per sqrt(m) travelled) and slip (fraction of travel lost, drawn per step in [0, slip])."""

    scale_left: float = 0.0
    scale_right: float = 0.0
    noise: float = 0.0
    slip: float = 0.0


@dataclass
class WheelOdometry:
    """Integrates wheel angles into distance and heading, with the configured errors applied."""

    radius: float
    track: float
    config: OdometryConfig = field(default_factory=OdometryConfig)
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))
    distance: float = 0.0
    heading: float = 0.0
    _last: tuple[float, float] | None = None
    _since: tuple[float, float] = (0.0, 0.0)

    def reset(self, left_angle: float, right_angle: float) -> None:
        self._last = (left_angle, right_angle)
        self.distance = self.heading = 0.0
        self._since = (0.0, 0.0)

    def update(self, left_angle: float, right_angle: float) -> None:
        """Accumulate the wheels' travel since the previous call (angles in rad)."""
        assert self._last is not None, "reset() first"
        dl = (left_angle - self._last[0]) * self.radius
        dr = (right_angle - self._last[1]) * self.radius
        self._last = (left_angle, right_angle)
        c = self.config
        dl *= 1.0 + c.scale_left
        dr *= 1.0 + c.scale_right
        if c.noise > 0:
            dl += self.rng.normal(0.0, c.noise * math.sqrt(abs(dl)))
            dr += self.rng.normal(0.0, c.noise * math.sqrt(abs(dr)))
        if c.slip > 0:
            dl *= 1.0 - self.rng.uniform(0.0, c.slip)
            dr *= 1.0 - self.rng.uniform(0.0, c.slip)
        dd, dh = (dl + dr) / 2.0, (dr - dl) / self.track
        self.distance += dd
        self.heading += dh
        self._since = (self._since[0] + dd, self._since[1] + dh)

    def read(self) -> Odometry:
        """The odometry now, with increments since the previous read."""
        odo = Odometry(self.distance, self.heading, self._since[0], self._since[1])
        self._since = (0.0, 0.0)
        return odo
