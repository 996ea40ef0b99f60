"""The teach map: what SSM-Nav stores along a taught route (SSM-Nav Sec. III, Fig. 1).

Per keyframe: distance along the route from wheel odometry (m), the CNN's global descriptor
(stage I) and spatial feature map (stage II), the taught velocities. Per map: the camera
intrinsics, the extractor's identity (name + weights sha256), route length, closed or open, and a
format version. One file: an .npz whose `header` entry is JSON. Loading checks version, shapes,
extractor and camera, and names the mismatch.
"""
from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nav.atomic import atomic_write
from nav.errors import TeachMapError
from nav.types import CameraIntrinsics

FORMAT_VERSION = 1
_ARRAYS = ("s", "global_desc", "spatial", "velocities")


@dataclass
class TeachMap:
    """Keyframes of one taught route. `extras` holds evaluation-only arrays (e.g. ground truth) that
    navigators never read; they travel in the same file so a map and its truth cannot drift apart."""

    s: np.ndarray            # (K,) odometric distance along the route, m, increasing
    global_desc: np.ndarray  # (K, D) float32, L2-normalised
    spatial: np.ndarray      # (K, C, h, w) float16 (halved storage; matched in float32)
    velocities: np.ndarray   # (K, 2) taught (v m/s, omega rad/s)
    intrinsics: CameraIntrinsics
    extractor: dict[str, Any]
    route_length: float
    closed: bool
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    images: np.ndarray | None = None  # (K, H, W) uint8 grayscale keyframes, for point-feature navigators (Bear-Nav)
    taught_on: dict[str, str] = field(default_factory=dict)
    """Where it was taught: {"scene", "variant", "route" (scenes.route.Route.digest)}; `load` refuses
    a map taught elsewhere when told where it will be repeated."""

    def __post_init__(self) -> None:
        k = len(self.s)
        if self.images is not None and len(self.images) != k:
            raise TeachMapError(f"teach map field 'images' has {len(self.images)} rows, s has {k}")
        for name in _ARRAYS[1:]:
            if len(getattr(self, name)) != k:
                raise TeachMapError(f"teach map field {name!r} has {len(getattr(self, name))} rows, s has {k}")
        if k and np.any(np.diff(self.s) < 0):
            raise TeachMapError("teach map field 's' must be non-decreasing (distance along the route)")
        for name in _ARRAYS:
            bad = ~np.isfinite(np.asarray(getattr(self, name)))
            if bad.any():
                rows = np.flatnonzero(bad.reshape(len(bad), -1).any(axis=1)) if k else []
                raise TeachMapError(f"teach map field {name!r} holds NaN or infinite values (keyframes "
                                    f"{', '.join(map(str, rows[:5]))}{', ...' if len(rows) > 5 else ''}): the map is "
                                    f"damaged or was made by a faulty extractor; re-teach")

    def __len__(self) -> int:
        return len(self.s)

    def nearest_keyframe(self, s: float) -> int:
        """Index of the keyframe closest to distance s (m) along the route (circularly on a loop)."""
        L = self.route_length
        d = np.abs((self.s - s + L / 2) % L - L / 2) if self.closed else np.abs(self.s - s)
        return int(np.argmin(d))

    @property
    def nbytes(self) -> int:
        return sum(getattr(self, n).nbytes for n in _ARRAYS) + (0 if self.images is None else self.images.nbytes)

    def save(self, path: str | Path) -> Path:
        """Write atomically (temp file + rename): a failed save never leaves a half-written map."""
        header = {"format_version": FORMAT_VERSION, "intrinsics": self.intrinsics.as_dict(),
                  "extractor": self.extractor, "route_length": self.route_length, "closed": self.closed,
                  "extras": sorted(self.extras), "taught_on": self.taught_on}
        arrays = {n: getattr(self, n) for n in _ARRAYS}
        arrays.update({f"extra_{k}": v for k, v in self.extras.items()})
        if self.images is not None:
            arrays["images"] = self.images
        arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
        return atomic_write(path, lambda f: np.savez_compressed(f, **arrays))

    @classmethod
    def load(cls, path: str | Path, extractor: dict[str, Any] | None = None,
             intrinsics: CameraIntrinsics | None = None, taught_on: dict[str, str] | None = None) -> "TeachMap":
        """Load and check a map. Passing the extractor identity / camera intrinsics / the place
        (`taught_on`: scene, variant, route digest) in use makes a map made with another network,
        camera or route an error instead of silent nonsense."""
        path = Path(path)
        if not path.is_file():
            raise TeachMapError(f"no teach map at {path}: run `tnr teach` to make one, or pass the right path")
        try:
            with np.load(path, allow_pickle=False) as z:
                header = json.loads(bytes(z["header"]).decode())
                data = {n: z[n] for n in _ARRAYS}
                extras = {k[len("extra_"):]: z[k] for k in z.files if k.startswith("extra_")}
                images = z["images"] if "images" in z.files else None
        except (zipfile.BadZipFile, OSError, ValueError, KeyError, json.JSONDecodeError, EOFError,
                UnicodeDecodeError) as exc:
            raise TeachMapError(f"{path} is not a teach map this testbed can read (damaged, or another kind of file: "
                                f"{type(exc).__name__}): make one with `tnr teach`, or pass the right file") from None
        version = header.get("format_version")
        if version != FORMAT_VERSION:
            raise TeachMapError(f"teach map {path} has format_version {version}, this code reads {FORMAT_VERSION}: "
                                f"re-run `tnr teach`")
        cam = CameraIntrinsics(**header["intrinsics"])
        if extractor is not None:
            for key in ("name", "sha256"):
                if header["extractor"].get(key) != extractor.get(key):
                    raise TeachMapError(
                        f"teach map {path} was made with extractor {key}={header['extractor'].get(key)!r}, "
                        f"but the extractor in use has {key}={extractor.get(key)!r}: re-teach with this extractor "
                        f"or load the weights the map was made with")
        if taught_on is not None:
            recorded = header.get("taught_on") or {}
            for key in ("scene", "variant", "route"):
                if recorded.get(key) != taught_on.get(key):
                    raise TeachMapError(
                        f"teach map {path} was taught on {key} {recorded.get(key)!r}, but this run repeats "
                        f"{key} {taught_on.get(key)!r}"
                        + (" (the map records no place: it predates the check)" if not recorded else "")
                        + ": teach this scene and route, or repeat the one the map was taught on")
        if intrinsics is not None and cam != intrinsics:
            raise TeachMapError(f"teach map {path} was made with camera {cam}, the camera in use is {intrinsics}: "
                                f"re-teach, or set the camera to the map's width/height/fovy")
        try:
            return cls(data["s"], data["global_desc"], data["spatial"], data["velocities"], cam,
                       header["extractor"], float(header["route_length"]), bool(header["closed"]), extras, images,
                       dict(header.get("taught_on") or {}))
        except TeachMapError as exc:
            raise TeachMapError(f"teach map {path}: {exc}") from exc
