"""The arrays the place-recognition features are trained and evaluated on (no rendering here).

`sim.training_views` renders them in procedurally varied rooms and hands them over:
`Views` (training places, each seen twice: the second view turned by a known yaw about the camera
and under other lighting) and `HeldOut` (rooms never trained on: a database and its queries).
`models.train_features` and `models.feature_eval` take these and never see a simulator.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nav.types import CameraIntrinsics

HELD_OUT_KEYS = ("db", "q", "db_xy", "q_xy", "rot", "rot_dyaw", "hard", "dark", "very_dark", "dark_xy")
"""What each held-out room holds: images "db", "q", "rot", "hard", "dark", "very_dark" (P, H, W, 3)
uint8; places "db_xy", "q_xy", "dark_xy" (P, 2) m (world frame); "rot_dyaw" (P,) rad, the yaw of
"rot" against "db" (turned left about the camera)."""


def fx_px(height: int, fovy: float) -> float:
    """Focal length (px) of a pinhole camera `height` px tall with vertical field of view `fovy` (rad)."""
    return height / (2.0 * math.tan(fovy / 2.0))


@dataclass
class Views:
    """Rendered training places: two images each (N, H, W, 3) uint8, where, and the yaw between them."""

    a: np.ndarray
    b: np.ndarray
    xy: np.ndarray  # (N, 2) m, camera position (world frame)
    yaw: np.ndarray  # (N,) rad, of view a
    dyaw: np.ndarray  # (N,) rad, view b = view a turned left by dyaw
    room: np.ndarray  # (N,) int, index into `seeds`
    camera: CameraIntrinsics
    """The camera the views were rendered with (before any resize: the field of view is what counts)."""
    seeds: tuple[int, ...] = ()
    """The rooms' seeds (`scenes.rooms.random_room`), by room index."""


@dataclass
class HeldOut:
    """Held-out rooms (each a dict with the `HELD_OUT_KEYS`), their seeds, the camera they were
    rendered with and the protocol that made them (in words, for the manifest)."""

    rooms: list[dict[str, np.ndarray]]
    seeds: list[int]
    camera: CameraIntrinsics
    protocol: str = ""
