"""ORB point features, shared by the Bear-Nav baseline (nav/bearnav.py) and the ORB visual odometry
(nav/vo.py): the detector's settings, detection, and 2-nearest-neighbour matching with the ratio
test. OpenCV's ORB (oriented FAST + rotated BRIEF, 32-byte descriptors, Hamming distance)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from nav.errors import ConfigError

ORB_SLAM3_FEATURES = 1000
"""ORB-SLAM3's ORBextractor.nFeatures for EuRoC's 752 x 480 cameras."""
ORB_SLAM3_PIXELS = 752 * 480


def features_for(width: int, height: int) -> int:
    """ORB-SLAM3's feature budget scaled to an image by its pixel count (1000 at EuRoC's 752 x 480:
    851 at 640 x 480, 213 at 320 x 240), so the features per pixel stay those ORB-SLAM3 was tuned at."""
    return max(50, int(round(ORB_SLAM3_FEATURES * width * height / ORB_SLAM3_PIXELS)))


def check_orb_fields(owner: str, values: dict[str, Any]) -> None:
    """ConfigError naming `owner`.field for an invalid ORB setting among n_features, scale_factor,
    n_levels, edge_threshold, patch_size, fast_threshold (those present in `values`)."""
    for name, minimum in (("n_features", 1), ("n_levels", 1), ("edge_threshold", 0), ("patch_size", 2),
                          ("fast_threshold", 0)):
        if name in values:
            v = values[name]
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < minimum:
                raise ConfigError(f"{owner}.{name} = {v!r} is invalid: it must be an integer >= {minimum}")
    if "scale_factor" in values:
        v = values["scale_factor"]
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 1.0):
            raise ConfigError(f"{owner}.scale_factor = {v!r} is invalid: it must be > 1 (ORB-SLAM3: 1.2)")


@dataclass(frozen=True)
class ORBSettings:
    """An ORB detector. Defaults: OpenCV's (500 features, scale 1.2, 8 levels, border and patch
    31 px, FAST threshold 20), which are also ORB-SLAM3's scale, levels and initial FAST threshold."""

    n_features: int = 500
    """Keypoints per image (the strongest by FAST score after the pyramid)."""
    scale_factor: float = 1.2
    """Pyramid scale between levels."""
    n_levels: int = 8
    """Pyramid levels."""
    edge_threshold: int = 31
    """Border (px) where no keypoints are detected (keep >= patch_size)."""
    patch_size: int = 31
    """Descriptor patch (px)."""
    fast_threshold: int = 20
    """FAST corner threshold (grey levels)."""

    def __post_init__(self) -> None:
        check_orb_fields("ORBSettings", self.__dict__)

    def make(self) -> cv2.ORB:
        """The OpenCV ORB detector and descriptor these settings describe."""
        return cv2.ORB_create(nfeatures=int(self.n_features), scaleFactor=float(self.scale_factor),
                              nlevels=int(self.n_levels), edgeThreshold=int(self.edge_threshold),
                              patchSize=int(self.patch_size), fastThreshold=int(self.fast_threshold))


@dataclass(frozen=True)
class PointFeatures:
    """Keypoints of one image: positions (P, 2) float32 px (x right, y down) and ORB descriptors (P, 32) uint8."""

    xy: np.ndarray
    descriptors: np.ndarray

    def __len__(self) -> int:
        return len(self.xy)


def detect(orb: cv2.ORB, gray: np.ndarray) -> PointFeatures:
    """ORB keypoints and descriptors of a grayscale uint8 image."""
    kps, des = orb.detectAndCompute(gray, None)
    if des is None or not kps:
        return PointFeatures(np.zeros((0, 2), np.float32), np.zeros((0, 32), np.uint8))
    return PointFeatures(np.array([k.pt for k in kps], dtype=np.float32), des)


def nearest_two(key: PointFeatures, query: PointFeatures,
                matcher: cv2.DescriptorMatcher | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each key feature, its nearest query feature (index) and the Hamming distances to the
    nearest and the second nearest (P,) each; key features without two neighbours are left out
    (index -1). The ratio test of any ratio is then a comparison (`ratio_pairs`)."""
    if len(key) == 0 or len(query) < 2:
        return np.full(len(key), -1), np.zeros(len(key)), np.zeros(len(key))
    matcher = matcher if matcher is not None else cv2.BFMatcher(cv2.NORM_HAMMING)
    knn = matcher.knnMatch(key.descriptors, query.descriptors, k=2)
    idx, d1, d2 = np.full(len(key), -1), np.zeros(len(key)), np.zeros(len(key))
    for m in knn:
        if len(m) == 2:
            i = m[0].queryIdx
            idx[i], d1[i], d2[i] = m[0].trainIdx, m[0].distance, m[1].distance
    return idx, d1, d2


def ratio_pairs(nearest: tuple[np.ndarray, np.ndarray, np.ndarray], ratio: float) -> np.ndarray:
    """(Q, 2) index pairs (key, query) of `nearest_two`'s answer that pass Lowe's test at `ratio`."""
    idx, d1, d2 = nearest
    keep = (idx >= 0) & (d1 < ratio * d2)
    return np.column_stack([np.flatnonzero(keep), idx[keep]]).astype(int).reshape(-1, 2)


def ratio_matches(key: PointFeatures, query: PointFeatures, ratio: float,
                  matcher: cv2.DescriptorMatcher | None = None) -> np.ndarray:
    """(Q, 2) index pairs (key feature, query feature) whose nearest query descriptor (Hamming) is
    closer than `ratio` x the second nearest (Lowe's test; ORB-SLAM3's mfNNratio). Each key feature
    looks for its match in the query (as stroll_bearnav's knnMatch(map, current))."""
    return ratio_pairs(nearest_two(key, query, matcher), ratio)
