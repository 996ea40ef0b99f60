"""ORB visual odometry with metric scale from a depth camera: the front end the Mamba-DQN agent
tunes (paper 001: ORB scale factor, pyramid levels, nearest-neighbour ratio), and a VO the DSL
diagnoser can take in place of DeepVO.

Each frame (RGB + metric depth): ORB features (nav.orb) -> 2-NN ratio-test matches against the
previous frame -> the previous frame's matched keypoints lifted to 3-D with its depth (pinhole,
OpenCV camera axes: x right, y down, z forward) -> PnP with RANSAC against this frame's keypoints
(OpenCV solvePnPRansac, EPnP inside, then refined on the inliers) -> the camera's motion
T_prev_cur (4 x 4, the current camera's pose in the previous camera's frame) and the robot's
planar increment (dx, dy, dyaw) in the previous base frame. A frame that cannot be tracked
(too few features, matches with depth, or PnP inliers) is reported (`VOResult.ok` False with a
reason), never raised: the caller decides (the DSL observer records it as a VO fault).

Resolution (measured on 150 frames of the lab loop at 10 Hz and 0.35 m/s, 34 mm steps, with the
ORB-SLAM3 budget per pixel; `tests/sim/test_orb_vo.py` checks 640 x 480):
    | camera  | features | matches | inliers | dx rms  | dy rms  | yaw rms  | ms/frame |
    | 160x120 | 48       | 42      | 37      | 48 mm   | 92 mm   | 1.55 deg | 1.6      |
    | 320x240 | 213      | 180     | 146     | 17 mm   | 35 mm   | 0.50 deg | 3.7      |
    | 640x480 | 851      | 695     | 545     | 3.6 mm  | 9.1 mm  | 0.11 deg | 9.5      |
160 x 120 (the navigators' camera) leaves ORB almost nothing; 640 x 480, near EuRoC's 752 x 480,
is the VO's camera.

Defaults are ORB-SLAM3's where it has one (scale 1.2, 8 levels, FAST threshold 20, the feature
budget per pixel of its EuRoC setting: `nav.orb.features_for`); its frame-to-frame tracking
(TrackWithMotionModel) matches with ratio 0.9. Departures: frame-to-frame only (no map, no
keyframes, no bundle adjustment), and metric scale from depth (ORB-SLAM3 RGB-D mode does the
same; its monocular mode cannot).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from nav.errors import ConfigError
from nav.orb import ORBSettings, PointFeatures, check_orb_fields, detect, features_for, ratio_matches
from nav.types import CameraIntrinsics, Frame

# OpenCV camera axes -> robot base axes (camera looking along the base's +x, level):
# base x = camera z, base y = -camera x, base z = -camera y
_CAM_TO_BASE = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class ORBVOConfig:
    """The ORB VO's settings. The three the tuning agent acts on: `scale_factor`, `n_levels`, `ratio`."""

    scale_factor: float = 1.2
    """ORB pyramid scale between levels (ORB-SLAM3 ORBextractor.scaleFactor 1.2)."""
    n_levels: int = 8
    """ORB pyramid levels (ORB-SLAM3 ORBextractor.nLevels 8)."""
    ratio: float = 0.9
    """Nearest-neighbour ratio of the matcher (ORB-SLAM3's frame-to-frame tracking: 0.9)."""
    n_features: int | None = None
    """ORB features per frame; None: ORB-SLAM3's 1000 at 752 x 480 scaled by pixel count
    (`nav.orb.features_for`: 851 at 640 x 480, 213 at 320 x 240). Fixed while the agent tunes."""
    fast_threshold: int = 20
    """FAST corner threshold (ORB-SLAM3 iniThFAST 20)."""
    edge_threshold: int = 19
    """Border (px) without keypoints (ORB-SLAM3's extractor: EDGE_THRESHOLD 19)."""
    patch_size: int = 31
    """Descriptor patch (px; ORB-SLAM3 PATCH_SIZE 31)."""
    min_inliers: int = 12
    """PnP inliers below this: tracking lost for the frame."""
    ransac_px: float = 2.0
    """RANSAC reprojection threshold, px (at the image's resolution)."""
    ransac_iterations: int = 200
    """RANSAC iterations (seeded by OpenCV's own fixed RNG: the same frames give the same answer)."""
    max_step_m: float = 1.0
    """A frame-to-frame camera translation above this (m) is not believed: tracking lost for the
    frame ("implausible_motion"; a PnP on a few wrong matches can put the camera kilometres away)."""
    max_turn_deg: float = 45.0
    """Likewise for a frame-to-frame rotation above this (deg)."""
    depth_range_m: tuple[float, float] = (0.1, 40.0)
    """Depths (m) trusted for lifting a keypoint to 3-D; outside it (sky, far plane) a match is dropped."""
    mount_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """The camera's position in the robot's base frame (m): the planar increment is the base's, not
    the camera's (the testbed's robot: (0.45, 0.0, 0.55)). The camera is taken to look along the
    base's +x, level."""

    def __post_init__(self) -> None:
        check_orb_fields("ORBVOConfig", {k: v for k, v in self.__dict__.items() if v is not None})
        if not (isinstance(self.ratio, (int, float)) and 0.0 < self.ratio <= 1.0):
            raise ConfigError(f"ORBVOConfig.ratio = {self.ratio!r} is invalid: it must be in (0, 1] (ORB-SLAM3: 0.9)")
        for name, lo in (("min_inliers", 4), ("ransac_iterations", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ConfigError(f"ORBVOConfig.{name} = {v!r} is invalid: it must be an integer >= {lo}")
        for name, unit in (("ransac_px", "px"), ("max_step_m", "m"), ("max_turn_deg", "deg")):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"ORBVOConfig.{name} = {v!r} is invalid: it must be > 0 {unit}")
        lo, hi = self.depth_range_m
        if not (0 <= lo < hi):
            raise ConfigError(f"ORBVOConfig.depth_range_m = {self.depth_range_m!r} is invalid: give (near, far) m, "
                              "0 <= near < far")

    def orb(self, width: int, height: int) -> ORBSettings:
        """The ORB detector for a width x height image."""
        n = self.n_features if self.n_features is not None else features_for(width, height)
        return ORBSettings(n, self.scale_factor, self.n_levels, self.edge_threshold, self.patch_size,
                           self.fast_threshold)


@dataclass
class VOResult:
    """One frame's output. ok False: not tracked (`reason`); the motion fields are then None."""

    ok: bool
    reason: str
    T_prev_cur: np.ndarray | None = None
    """(4, 4) the current camera's pose in the previous camera's frame (OpenCV axes, m)."""
    increment: np.ndarray | None = None
    """(3,) the base's planar motion (dx, dy m, dyaw rad) in the previous base frame."""
    n_features: int = 0
    n_matches: int = 0
    n_with_depth: int = 0
    n_inliers: int = 0

    def tracking(self) -> dict[str, float]:
        """The tracking statistics as plain numbers (the tuning agent's observation)."""
        return {"ok": float(self.ok), "n_features": float(self.n_features), "n_matches": float(self.n_matches),
                "n_with_depth": float(self.n_with_depth), "n_inliers": float(self.n_inliers),
                "inlier_ratio": self.n_inliers / self.n_with_depth if self.n_with_depth else 0.0}


def camera_matrix(intrinsics: CameraIntrinsics) -> np.ndarray:
    """Pinhole K (3 x 3) with square pixels and the principal point at the image centre."""
    f = intrinsics.fx
    return np.array([[f, 0.0, (intrinsics.width - 1) / 2.0], [0.0, f, (intrinsics.height - 1) / 2.0],
                     [0.0, 0.0, 1.0]])


def planar_increment(T_prev_cur: np.ndarray, mount_xyz: np.ndarray) -> np.ndarray:
    """The base's (dx, dy, dyaw) from the camera's motion T_prev_cur (OpenCV axes), for a level,
    forward-looking camera at `mount_xyz` in the base frame."""
    R = _CAM_TO_BASE @ T_prev_cur[:3, :3] @ _CAM_TO_BASE.T
    t = _CAM_TO_BASE @ T_prev_cur[:3, 3]
    m = np.asarray(mount_xyz, dtype=float)
    t_base = t + m - R @ m  # M T M^-1 with M the mount's translation
    return np.array([t_base[0], t_base[1], math.atan2(R[1, 0], R[0, 0])])


class ORBVO:
    """Frame-to-frame ORB VO with depth. `step(image, depth)` -> VOResult; `__call__(frame)` ->
    the increment or None (the DSL observer's VisualOdometry: None at the first frame and on a
    frame that was not tracked; `last` holds the full result)."""

    def __init__(self, intrinsics: CameraIntrinsics, config: ORBVOConfig = ORBVOConfig()) -> None:
        self.intrinsics, self.config = intrinsics, config
        self.K = camera_matrix(intrinsics)
        self._orb = config.orb(intrinsics.width, intrinsics.height).make()
        self._matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
        self._prev: tuple[PointFeatures, np.ndarray] | None = None
        self._prev_image: np.ndarray | None = None
        self.last: VOResult | None = None

    def reset(self) -> None:
        """Forget the previous frame (the next one starts a new track)."""
        self._prev, self._prev_image, self.last = None, None, None

    def configure(self, config: ORBVOConfig) -> None:
        """New settings from the next frame on (the tuning agent's action); the track is kept, the
        previous frame's features are detected again with the new detector."""
        self.config = config
        self._orb = config.orb(self.intrinsics.width, self.intrinsics.height).make()
        if self._prev is not None and self._prev_image is not None:
            self._prev = (detect(self._orb, self._prev_image), self._prev[1])

    def _check(self, image: np.ndarray, depth: np.ndarray | None) -> np.ndarray:
        w, h = self.intrinsics.width, self.intrinsics.height
        if image.ndim not in (2, 3) or image.shape[:2] != (h, w) or image.dtype != np.uint8:
            raise ConfigError(f"ORB VO: frame of shape {image.shape} {image.dtype}, but the camera is {w} x {h} "
                              "uint8: build the VO with this camera's intrinsics")
        if depth is None or depth.shape != (h, w):
            raise ConfigError(f"ORB VO needs metric depth of shape ({h}, {w}) with each frame, got "
                              f"{None if depth is None else depth.shape}: turn the camera's depth on "
                              "(CameraConfig(depth=True))")
        return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)

    def step(self, image: np.ndarray, depth: np.ndarray | None) -> VOResult:
        """Track this frame against the previous one."""
        gray = self._check(np.asarray(image), None if depth is None else np.asarray(depth))
        feats = detect(self._orb, gray)
        prev, self._prev, self._prev_image = self._prev, (feats, np.asarray(depth, dtype=np.float32)), gray
        if prev is None:
            self.last = VOResult(False, "first_frame", n_features=len(feats))
            return self.last
        self.last = self._track(prev[0], prev[1], feats)
        return self.last

    def _track(self, key: PointFeatures, key_depth: np.ndarray, cur: PointFeatures) -> VOResult:
        c = self.config
        if len(key) < c.min_inliers or len(cur) < c.min_inliers:
            return VOResult(False, "too_few_features", n_features=len(cur))
        return pose_from_matches(key, key_depth, cur, ratio_matches(key, cur, c.ratio, self._matcher), c, self.K)

    def __call__(self, frame: Frame) -> np.ndarray | None:
        r = self.step(frame.image, frame.depth)
        return r.increment if r.ok else None


def pose_from_matches(key: PointFeatures, key_depth: np.ndarray, cur: PointFeatures, pairs: np.ndarray,
                      config: ORBVOConfig, K: np.ndarray) -> VOResult:
    """The current camera's motion from (key feature, current feature) index `pairs`: the key
    frame's matched keypoints lifted to 3-D with its depth, PnP with RANSAC against the current
    keypoints, refined on the inliers. Tracking failures come back as a VOResult with ok False."""
    c = config
    out = VOResult(False, "", n_features=len(cur))
    if len(key) < c.min_inliers or len(cur) < c.min_inliers:
        out.reason = "too_few_features"
        return out
    out.n_matches = len(pairs)
    if len(pairs) < c.min_inliers:
        out.reason = "too_few_matches"
        return out
    uv = key.xy[pairs[:, 0]].astype(np.float64)
    iu = np.clip(np.round(uv[:, 0]).astype(int), 0, key_depth.shape[1] - 1)
    iv = np.clip(np.round(uv[:, 1]).astype(int), 0, key_depth.shape[0] - 1)
    z = key_depth[iv, iu].astype(np.float64)
    lo, hi = c.depth_range_m
    good = np.isfinite(z) & (z > lo) & (z < hi)
    out.n_with_depth = int(good.sum())
    if out.n_with_depth < c.min_inliers:
        out.reason = "too_few_matches_with_depth"
        return out
    pts3 = np.column_stack([(uv[good, 0] - K[0, 2]) * z[good] / K[0, 0],
                            (uv[good, 1] - K[1, 2]) * z[good] / K[1, 1], z[good]])
    pts2 = cur.xy[pairs[good, 1]].astype(np.float64)
    ok, rvec, tvec, inliers = cv2.solvePnPRansac(pts3, pts2, K, None, iterationsCount=c.ransac_iterations,
                                                 reprojectionError=c.ransac_px, confidence=0.999,
                                                 flags=cv2.SOLVEPNP_EPNP)
    n_in = 0 if inliers is None else len(inliers)
    out.n_inliers = n_in
    if not ok or n_in < c.min_inliers:
        out.reason = "too_few_inliers"
        return out
    idx = inliers.reshape(-1)
    rvec, tvec = cv2.solvePnPRefineLM(pts3[idx], pts2[idx], K, None, rvec, tvec)
    R, _ = cv2.Rodrigues(rvec)
    T = np.eye(4)  # X_cur = R X_prev + t  ->  the current camera in the previous frame: [R^T, -R^T t]
    T[:3, :3] = R.T
    T[:3, 3] = -R.T @ tvec.reshape(3)
    if not np.all(np.isfinite(T)):
        out.reason = "non_finite_pose"
        return out
    turn = math.degrees(math.acos(max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0))))
    if float(np.linalg.norm(T[:3, 3])) > c.max_step_m or turn > c.max_turn_deg:
        out.reason = "implausible_motion"
        return out
    out.ok, out.reason, out.T_prev_cur = True, "ok", T
    out.increment = planar_increment(T, np.asarray(c.mount_xyz))
    return out


@dataclass(frozen=True)
class ActionGrid:
    """The tuning agent's action space (Mamba-DQN Sec. 3.5.2; the grid of its public code, paper
    001's README): ORB scale factor 1.10-1.39 in steps of 0.01 (30), pyramid levels 2-8 (7),
    nearest-neighbour ratio 0.60-0.89 in steps of 0.01 (30): 6300 actions. Index order: scale
    slowest, ratio fastest, `index = (i_scale * 7 + i_levels) * 30 + i_ratio`."""

    scales: tuple[float, ...] = tuple(round(1.10 + 0.01 * i, 2) for i in range(30))
    levels: tuple[int, ...] = tuple(range(2, 9))
    ratios: tuple[float, ...] = tuple(round(0.60 + 0.01 * i, 2) for i in range(30))

    @property
    def sizes(self) -> tuple[int, int, int]:
        return len(self.scales), len(self.levels), len(self.ratios)

    @property
    def n(self) -> int:
        a, b, c = self.sizes
        return a * b * c

    def check(self, action: int) -> int:
        integer = isinstance(action, (int, np.integer)) and not isinstance(action, (bool, np.bool_))
        if not integer or not 0 <= action < self.n:
            raise ConfigError(f"action {action!r} is outside the action space: an integer in [0, {self.n}) "
                              f"({' x '.join(map(str, self.sizes))} grid of scale, levels, ratio)")
        return int(action)

    def split(self, action: int) -> tuple[int, int, int]:
        """(i_scale, i_levels, i_ratio) of an action index."""
        a = self.check(action)
        _, nl, nr = self.sizes
        return a // (nl * nr), (a // nr) % nl, a % nr

    def join(self, i_scale: int, i_levels: int, i_ratio: int) -> int:
        _, nl, nr = self.sizes
        return (int(i_scale) * nl + int(i_levels)) * nr + int(i_ratio)

    def params(self, action: int) -> tuple[float, int, float]:
        """(scale factor, levels, ratio) of an action index."""
        i, j, k = self.split(action)
        return self.scales[i], self.levels[j], self.ratios[k]

    def index(self, scale: float, levels: int, ratio: float) -> int:
        """The action nearest to (scale, levels, ratio)."""
        pick = lambda values, v: int(np.argmin(np.abs(np.asarray(values, float) - v)))  # noqa: E731
        return self.join(pick(self.scales, scale), pick(self.levels, levels), pick(self.ratios, ratio))

    def config(self, action: int, base: ORBVOConfig = ORBVOConfig()) -> ORBVOConfig:
        """`base` with the action's three parameters."""
        s, lv, r = self.params(action)
        return replace(base, scale_factor=s, n_levels=lv, ratio=r)


ACTIONS = ActionGrid()
DEFAULT_ACTION = ACTIONS.index(1.2, 8, 0.89)
"""The fixed defaults on the grid: ORB-SLAM3's scale 1.2 and 8 levels, ratio 0.89 (the grid's top;
the VO's own default is 0.9, off the grid), as the public code's default action."""
