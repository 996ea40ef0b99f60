"""What a navigator sees and returns: frames, odometry, commands, poses.

Units: metres, radians, seconds. Images are HxWx3 uint8 RGB; depth (if any) HxW float32 metres.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np


@dataclass(frozen=True)
class Odometry:
    """Wheel odometry: cumulative distance travelled (m, signed), heading (rad, from the
    wheel angles, unwrapped) and the increments since the previous frame."""

    distance: float
    heading: float
    d_distance: float
    d_heading: float


@dataclass(frozen=True)
class Frame:
    """One observation: time (s), RGB image, optional metric depth, wheel odometry."""

    t: float
    image: np.ndarray
    depth: np.ndarray | None
    odom: Odometry


@dataclass(frozen=True)
class Command:
    """Body velocity command: v forward (m/s), omega counter-clockwise (rad/s)."""

    v: float
    omega: float


@dataclass(frozen=True)
class Pose2D:
    """Planar pose in the world frame: x, y (m), yaw (rad, counter-clockwise from +x)."""

    x: float
    y: float
    yaw: float

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.yaw])


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole camera: image width and height (px) and horizontal / vertical field of view (rad)."""

    width: int
    height: int
    fovy: float

    @property
    def fovx(self) -> float:
        return float(2.0 * np.arctan(np.tan(self.fovy / 2.0) * self.width / self.height))

    @property
    def fx(self) -> float:
        """Focal length in pixels (square pixels)."""
        return float(self.height / (2.0 * np.tan(self.fovy / 2.0)))

    def as_dict(self) -> dict[str, Any]:
        return {"width": self.width, "height": self.height, "fovy": self.fovy}


class Navigator(Protocol):
    """A teach-and-repeat navigator: started on a teach map, it maps frames to commands."""

    def start(self, teach_map: Any) -> None: ...

    def step(self, frame: Frame) -> Command: ...

    def telemetry(self) -> dict[str, Any]: ...


class Observer(Protocol):
    """A passive watcher of a drive (the DSL diagnoser is one): it sees frames, odometry and time
    as a navigator does, never ground truth, and never steers. Runs beside any navigator in
    `sim.closed_loop.repeat` (the navigator's own frames after it decided, or, with
    `RepeatConfig.observe_hz`, frames of its own camera and rate) or beside the teleoperator in
    `sim.teach.teach`."""

    def observe(self, frame: Frame) -> None: ...

    def telemetry(self) -> dict[str, Any]:
        """What it reports about the latest frame (flat, loggable)."""
        ...

    def finish(self) -> dict[str, Any]:
        """Its outputs once the drive is over (e.g. the DSL map)."""
        ...


@dataclass
class Telemetry:
    """What a navigator reports each step (flat, loggable)."""

    estimate_m: float = float("nan")
    keyframe: int = -1
    offset_px: float = float("nan")
    localised: bool = False
    candidates: list[int] = field(default_factory=list)
    scores: list[float] = field(default_factory=list)
