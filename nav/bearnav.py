"""Bear-Nav (Krajník et al., IROS 2018; SSM-Nav's baseline [5]): navigation without localisation.

SSM-Nav Sec. II: "heading during navigation is corrected using the horizontal offset of matched
features, but recorded velocities are also repeated". Each step, as in stroll_bearnav's
navigator.cpp and mapPreprocessor.cpp:
  position along the path = odometric distance since the start (no visual localisation; laps wrap)
  -> the keyframe closest in distance, and the taught velocities of the last keyframe passed
  -> ORB features of the frame matched to the keyframe's (2-NN + ratio test)
  -> histogram of horizontal displacements -> offset (peak bin, refined by the mean around it)
  -> omega = taught omega + gain * (-offset), v = taught v (x the speed gain, 1 by default).

Units: pixels in the navigator's own image (`TeachMap.intrinsics`), metres, rad/s. The
stroll_bearnav pixel constants (bin width, vertical gate, steering gain) refer to its camera and are
scaled to ours (`BearNavConfig`). Sign (as in nav.vpr): offset = x_query - x_keyframe > 0 means
the scene sits right of where it was taught, i.e. the robot points left of the taught heading, so
the correction turns right (negative omega).

Departures from stroll_bearnav, each for a reason:
- ORB features (OpenCV defaults) instead of its AGAST + BRIEF: the testbed's point-feature front end.
- Bins are centred on 0 px (floor rounding); navigator.cpp's C integer division makes the zero bin
  39 px wide and the others 20 px.
- Displacements keep sub-pixel keypoint positions (navigator.cpp rounds them to integers).
- No map "rating"/remapping (its default plasticity is off; all features weigh 1, as at start).
- Laps wrap at the teach run's odometric length (navigator.cpp restarts at the overshoot past its
  last path element); an open route is driven to that length, then the robot stops.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from nav.errors import ConfigError, TeachMapError
from nav.offset import histogram_peak
from nav.orb import ORBSettings, PointFeatures, check_orb_fields, detect, ratio_matches
from nav.teachmap import TeachMap
from nav.types import CameraIntrinsics, Command, Frame

_TURNING = 0.001
"""rad/s: navigator.cpp uses no speed gain while the taught angular speed exceeds this."""


@dataclass(frozen=True)
class BearNavConfig(ORBSettings):
    """Bear-Nav parameters; defaults are stroll_bearnav's (cfg/navigator.cfg, featureExtraction.cfg,
    src/navigator.cpp) and OpenCV's ORB defaults (the ORB fields, from `nav.orb.ORBSettings`:
    500 keypoints, which is also stroll_bearnav's featureExtraction.cfg targetKeypoints, scale
    1.2, 8 levels, border and patch 31 px, FAST threshold 20). Pixel constants are at the
    reference camera (`reference_width_px`, `reference_hfov_deg`) and scaled to the navigator's
    camera."""

    ratio: float = 0.7
    """Ratio test: keep a keyframe feature's best match if its Hamming distance is below ratio x
    the second best (navigator.cfg matchingRatio 0.7)."""
    n_bins: int = 41
    """Horizontal-displacement histogram bins, odd so that one is centred on 0 (navigator.cpp numBins 41)."""
    bin_width_px_ref: float = 20.0
    """Bin width at the reference camera, px (navigator.cpp granularity 20); scaled by image width
    (ours / reference_width_px), so the histogram spans the same fraction of the image: 5 px at 160 px."""
    max_dy_px_ref: float = 50.0
    """Largest vertical displacement of a voting match at the reference camera, px (navigator.cfg
    maxVerticalDifference 50); scaled by image width like the bins (square pixels)."""
    min_good_features: int = 3
    """Fewer votes than this around the peak and the offset is taken as 0 (navigator.cfg minGoodFeatures 3)."""
    pixel_turn_gain_ref: float = 0.001
    """Steering gain at the reference camera, rad/s per px of offset (navigator.cfg pixelTurnGain
    0.001). Scaled by the ratio of focal lengths (reference fx / ours), which keeps the gain per
    radian of bearing the same: 0.55 rad/s per rad at the defaults."""
    speed_gain_matches: float = 20.0
    """Speed gain = votes around the peak / this, clamped to [speed_gain_min, speed_gain_max]
    (navigator.cpp velocityGain = countReal / 20)."""
    speed_gain_min: float = 1.0
    """Lower clamp of the speed gain (navigator.cfg adaptiveSpeedMin 1.0)."""
    speed_gain_max: float = 1.0
    """Upper clamp of the speed gain (navigator.cfg adaptiveSpeedMax 1.0): with both clamps at 1 the
    taught speed is replayed unchanged, as stroll_bearnav does by default."""
    reference_width_px: int = 640
    """Image width the pixel constants were tuned at. stroll_bearnav publishes no camera model (it
    needs no calibration); a 640 px-wide VGA camera is assumed."""
    reference_hfov_deg: float = 60.0
    """Horizontal field of view of the reference camera, deg (assumed: a typical VGA webcam); with
    the width it fixes the reference focal length (554 px) that scales the steering gain."""

    def __post_init__(self) -> None:
        check_orb_fields("BearNavConfig", self.__dict__)
        for name, minimum in (("n_bins", 1), ("min_good_features", 0), ("reference_width_px", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
                raise ConfigError(f"BearNavConfig.{name} = {value!r} is invalid: it must be an integer >= {minimum}")
        if self.n_bins % 2 == 0:
            raise ConfigError(f"BearNavConfig.n_bins = {self.n_bins} is invalid: it must be odd so that one bin "
                              f"is centred on 0 px (stroll_bearnav: 41)")
        self._check("ratio", 0.0 < self.ratio <= 1.0, "must be in (0, 1] (stroll_bearnav: 0.7)")
        self._check("bin_width_px_ref", self.bin_width_px_ref > 0.0, "must be > 0 px (stroll_bearnav: 20)")
        self._check("max_dy_px_ref", self.max_dy_px_ref >= 0.0, "must be >= 0 px (stroll_bearnav: 50)")
        self._check("pixel_turn_gain_ref", self.pixel_turn_gain_ref >= 0.0, "must be >= 0 rad/s per px")
        self._check("speed_gain_matches", self.speed_gain_matches > 0.0, "must be > 0 (stroll_bearnav: 20)")
        self._check("speed_gain_min", self.speed_gain_min >= 0.0, "must be >= 0")
        self._check("speed_gain_max", self.speed_gain_max >= self.speed_gain_min,
                    f"must be >= speed_gain_min = {self.speed_gain_min}")
        self._check("reference_hfov_deg", 0.0 < self.reference_hfov_deg < 180.0, "must be in (0, 180) deg")

    def _check(self, name: str, ok: bool, rule: str) -> None:
        if not ok:
            raise ConfigError(f"BearNavConfig.{name} = {getattr(self, name)!r} is invalid: it {rule}")

    @property
    def reference_fx_px(self) -> float:
        """Focal length of the reference camera, px."""
        return self.reference_width_px / (2.0 * math.tan(math.radians(self.reference_hfov_deg) / 2.0))

    def scaled(self, intrinsics: CameraIntrinsics) -> tuple[float, float, float]:
        """(bin width px, vertical gate px, steering gain rad/s per px) for a camera with these intrinsics."""
        width_ratio = intrinsics.width / self.reference_width_px
        return (self.bin_width_px_ref * width_ratio, self.max_dy_px_ref * width_ratio,
                self.pixel_turn_gain_ref * self.reference_fx_px / intrinsics.fx)

    def make_orb(self) -> cv2.ORB:
        """The ORB detector and descriptor these settings describe (nav.orb)."""
        return self.make()


@dataclass(frozen=True)
class FeatureOffset:
    """The horizontal offset between a frame and a keyframe from matched point features."""

    offset_px: float
    """x_query - x_keyframe at the histogram peak, px, refined by the mean of the votes in the peak
    bin and its two neighbours; 0.0 when nothing voted."""
    n_matches: int
    """Matches that passed the ratio test."""
    n_votes: int
    """Matches in the peak bin and its neighbours (navigator.cpp countReal): the correct ones."""


def feature_offset(key: PointFeatures, query: PointFeatures, pairs: np.ndarray, n_bins: int,
                   bin_px: float, max_dy_px: float) -> FeatureOffset:
    """Horizontal offset from matched features: each pair with |dy| <= max_dy_px votes for its
    dx = x_query - x_keyframe in `n_bins` bins of `bin_px` centred on 0; the peak bin, refined
    by the mean dx of the votes in it and its two neighbours, is the offset (navigator.cpp)."""
    pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)
    d = query.xy[pairs[:, 1]].astype(float) - key.xy[pairs[:, 0]].astype(float)
    dx, dy = d[:, 0], d[:, 1]
    col = np.floor(dx / bin_px + 0.5).astype(int) + n_bins // 2
    keep = (np.abs(dy) <= max_dy_px) & (col >= 0) & (col < n_bins)
    col = np.clip(col, 0, n_bins - 1)
    peak = histogram_peak(np.zeros_like(col)[:, None], col[:, None], keep[:, None], dx[:, None], 1, n_bins)
    return FeatureOffset(float(peak.mean[0]), len(pairs), int(peak.window_votes[0]))


class BearNav:
    """The Bear-Nav navigator: replays the taught velocities by odometric distance and corrects the
    heading from the horizontal offset of ORB matches with the keyframe at that distance."""

    def __init__(self, config: BearNavConfig = BearNavConfig()) -> None:
        self.config = config
        self._tel: dict[str, Any] = {}

    def start(self, teach_map: TeachMap) -> None:
        """Detect ORB features on every keyframe image (only keypoints and descriptors are kept) and
        zero the distance along the path."""
        if teach_map.images is None:
            raise TeachMapError("teach map has no keyframe images (field 'images'), which Bear-Nav matches "
                                "ORB features against: re-run `tnr teach` with this testbed")
        if len(teach_map) == 0:
            raise TeachMapError("teach map has no keyframes: re-run `tnr teach`")
        self.map = teach_map
        self._orb = self.config.make_orb()
        self._matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
        self._keys = [detect(self._orb, np.ascontiguousarray(im)) for im in teach_map.images]
        self._bin_px, self._max_dy_px, self._gain = self.config.scaled(teach_map.intrinsics)
        self._origin: float | None = None

    def step(self, frame: Frame) -> Command:
        """One decision: distance -> keyframe and taught velocities -> ORB offset -> (v, omega)."""
        c, m = self.config, self.map
        t0 = time.perf_counter()
        h, w = frame.image.shape[:2]
        if (w, h) != (m.intrinsics.width, m.intrinsics.height):
            raise TeachMapError(f"frame is {w}x{h} px but the teach map's camera is "
                                f"{m.intrinsics.width}x{m.intrinsics.height}: re-teach with this camera")
        # Bear-Nav: position along the path from odometry only, zeroed at the start of the repeat.
        if self._origin is None:
            self._origin = frame.odom.distance
        travelled = frame.odom.distance - self._origin
        s = travelled % m.route_length if m.closed else travelled
        key = self.map.nearest_keyframe(s)                                   # mapPreprocessor: closest map
        element = int(np.clip(np.searchsorted(m.s, s, side="right") - 1, 0, len(m) - 1))  # last passed
        gray = cv2.cvtColor(frame.image, cv2.COLOR_RGB2GRAY)
        query = detect(self._orb, gray)
        t_feat = (time.perf_counter() - t0) * 1e3
        pairs = ratio_matches(self._keys[key], query, c.ratio, self._matcher)
        found = feature_offset(self._keys[key], query, pairs, c.n_bins, self._bin_px, self._max_dy_px)
        offset_px = found.offset_px if found.n_votes >= c.min_good_features else 0.0
        t_match = (time.perf_counter() - t0) * 1e3 - t_feat
        v_taught, omega_taught = (float(x) for x in m.velocities[element])
        # navigator.cpp: velocityGain = clamp(countReal / 20), but 1 while the taught path turns.
        gain = float(np.clip(found.n_votes / c.speed_gain_matches, c.speed_gain_min, c.speed_gain_max))
        if abs(omega_taught) > _TURNING:
            gain = 1.0
        # Bear-Nav: replay the taught velocities and correct the heading by the offset.
        v = v_taught * gain
        omega = omega_taught * gain + self._gain * (-offset_px)
        if not m.closed and travelled >= m.route_length:
            v = omega = 0.0  # the open route is done (navigator.cpp: COMPLETED)
        total = (time.perf_counter() - t0) * 1e3
        self._tel = {"latency_ms": {"features": t_feat, "matching": t_match, "total": total},
                     "estimate_m": float(s), "keyframe": key, "path_element": element,
                     "offset_px": float(offset_px), "n_matches": found.n_matches, "n_votes": found.n_votes,
                     "n_keypoints": len(query), "speed_gain": gain, "localised": True, "v": v, "omega": omega}
        return Command(v, omega)

    def telemetry(self) -> dict[str, Any]:
        """The last step's record: estimate_m (odometric distance along the path, m), keyframe,
        offset_px, n_matches, n_votes, localised (always True: Bear-Nav does not localise), latency_ms."""
        return dict(self._tel)
