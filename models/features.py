"""Image -> (global descriptor, spatial feature map): the CNN features of SSM-Nav's place recognition.

SSM-Nav Sec. III-A (SSM-VPR [11]): stage I ranks the teach images by a global descriptor from
VGG16 conv5_2; stage II matches conv4_2 feature maps location by location. `FeatureExtractor`
wraps a `VGG16Features` network with its input size, input normalisation and global pooling, and
carries an `identity` that teach maps store to refuse features from another extractor.

Images are HxWx3 uint8 RGB of the camera size the extractor was made for (`image_size`); they
are resized (area interpolation) to `input_size`, scaled to [0, 1] and normalised with the
ImageNet mean / std, which is what torchvision VGG16 checkpoints expect.
"""
from __future__ import annotations

import hashlib
import io
import json
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from models.vgg import VGG16Features
from nav.errors import ConfigError, WeightsError

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
DEFAULT_NAME = "vgg16_tnr"
MANIFEST = "manifest.json"
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
NETWORK_STRIDE = 8  # network-input pixels per conv4_2 column (three 2x2 max-pools)
_POOLINGS = re.compile(r"^(avg|max|gem|grid(\d+)x(\d+))$")
_CHUNK = 4  # images per forward pass in `batch`: larger batches are slower per image on the CPU (cache)


def check_pooling(pooling: str) -> None:
    """Raise ConfigError unless `pooling` is one of avg, max, gem, grid<h>x<w> (e.g. grid2x2)."""
    if not isinstance(pooling, str) or not _POOLINGS.match(pooling):
        raise ConfigError(f"global pooling {pooling!r} is unknown: choose avg, max, gem or grid<h>x<w> (e.g. grid2x2)")


def global_descriptor(conv5: torch.Tensor, pooling: str) -> torch.Tensor:
    """(B, C, h, w) conv5_2 activations -> (B, D) L2-normalised global descriptors.

    avg / max: mean / max over locations (D = C). gem: generalised mean with p = 3 (Radenovic et
    al. 2018; D = C). grid<a>x<b>: average-pooled to an a x b grid, each cell L2-normalised, then
    flattened (D = a*b*C): keeps the coarse layout of the view, which tells apart places that see
    the same objects in another arrangement.
    """
    check_pooling(pooling)
    if pooling == "avg":
        d = conv5.mean(dim=(2, 3))
    elif pooling == "max":
        d = conv5.amax(dim=(2, 3))
    elif pooling == "gem":
        d = conv5.clamp_min(1e-6).pow(3.0).mean(dim=(2, 3)).pow(1.0 / 3.0)
    else:
        m = _POOLINGS.match(pooling)
        assert m is not None
        cells = F.adaptive_avg_pool2d(conv5, (int(m.group(2)), int(m.group(3))))
        d = F.normalize(cells, dim=1).flatten(1)
    return F.normalize(d, dim=1)


def resize(image: np.ndarray, input_size: tuple[int, int]) -> np.ndarray:
    """HxWx3 uint8 -> input_size (width, height) x3 uint8 by area interpolation (a no-op at that size)."""
    w, h = input_size
    if image.shape[1] == w and image.shape[0] == h:
        return image
    return cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)


def to_tensor(images: np.ndarray) -> torch.Tensor:
    """(B, H, W, 3) uint8 -> (B, 3, H, W) float32 in [0, 1] (channels_last memory, fast on the CPU)."""
    x = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).to(torch.float32).div_(255.0)
    return x.contiguous(memory_format=torch.channels_last)


def normalise(x: torch.Tensor) -> torch.Tensor:
    """ImageNet mean / std normalisation of (B, 3, H, W) images in [0, 1]."""
    mean = torch.tensor(IMAGENET_MEAN, dtype=x.dtype).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, dtype=x.dtype).view(1, 3, 1, 1)
    return (x - mean) / std


def weights_digest(net: torch.nn.Module) -> str:
    """sha256 over a network's state_dict key names and float32 tensor bytes (file-format
    independent); every shipped network (features, DeepVO) is named by it."""
    h = hashlib.sha256()
    for key, value in net.state_dict().items():
        h.update(key.encode())
        h.update(value.detach().to(torch.float32).contiguous().numpy().tobytes())
    return h.hexdigest()


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class FeatureExtractor:
    """A VGG16-style network with its input size, normalisation and global pooling.

    `extractor(image)` -> (global (D,) float32 L2-normalised from conv5_2, spatial (C, h, w)
    float32 conv4_2 activations). `image_size` (width, height, px) is the camera resolution it
    accepts; `stride` converts conv4_2 columns to camera pixels for steering offsets.
    """

    def __init__(self, net: VGG16Features, input_size: tuple[int, int] = (160, 120), pooling: str = "grid2x2",
                 image_size: tuple[int, int] = (320, 240), name: str = "custom", sha256: str | None = None) -> None:
        check_pooling(pooling)
        iw, ih = (int(v) for v in input_size)
        if iw < 32 or ih < 32:
            raise ConfigError(f"feature input_size {input_size} is too small: conv5_2 needs at least 32x32 px (stride 16)")
        self.net = net.eval().to(memory_format=torch.channels_last)
        self.input_size = (iw, ih)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.pooling = pooling
        self.name = name
        self.sha256 = sha256 if sha256 is not None else weights_digest(net)
        with torch.inference_mode():
            c4, c5 = self.net(torch.zeros(1, 3, ih, iw))
            g = global_descriptor(c5, pooling)
        self.spatial_shape: tuple[int, int, int] = tuple(int(v) for v in c4.shape[1:])  # type: ignore[assignment]
        self.descriptor_dim: int = int(g.shape[1])

    @property
    def stride(self) -> float:
        """Camera pixels per conv4_2 column: image width / feature-map width (e.g. 320 / 20 = 16)."""
        return self.image_size[0] / self.spatial_shape[2]

    @property
    def identity(self) -> dict[str, Any]:
        """What a teach map stores to detect features made by another extractor (JSON-serialisable)."""
        return {"name": self.name, "sha256": self.sha256, "widths": list(self.net.widths),
                "input_size": list(self.input_size), "pooling": self.pooling, "normalisation": "imagenet",
                "descriptor_dim": self.descriptor_dim, "spatial_shape": list(self.spatial_shape),
                "network_stride": NETWORK_STRIDE}

    def preprocess(self, images: Sequence[np.ndarray]) -> torch.Tensor:
        """HxWx3 uint8 camera images -> the network's (B, 3, h, w) normalised float32 input."""
        resized = []
        for k, img in enumerate(images):
            img = np.asarray(img)
            if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
                raise ConfigError(f"image {k} has shape {img.shape} dtype {img.dtype}: pass HxWx3 uint8 RGB images")
            if (img.shape[1], img.shape[0]) != self.image_size:
                raise ConfigError(
                    f"image {k} is {img.shape[1]}x{img.shape[0]} px but this extractor was made for "
                    f"{self.image_size[0]}x{self.image_size[1]} camera images (its stride depends on it): load it "
                    f"with image_size=({img.shape[1]}, {img.shape[0]})")
            resized.append(resize(img, self.input_size))
        return normalise(to_tensor(np.stack(resized)))

    def _forward(self, x: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
        with torch.inference_mode():
            c4, c5 = self.net(x)
            g = global_descriptor(c5, self.pooling)
        return g.numpy().astype(np.float32, copy=False), c4.contiguous().numpy().astype(np.float32, copy=False)

    def __call__(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One HxWx3 uint8 image -> (global (D,), spatial (C, h, w)), float32."""
        g, s = self._forward(self.preprocess([image]))
        return g[0], s[0]

    def batch(self, images: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Many images (teach time) -> (globals (B, D), spatials (B, C, h, w)); same values as per-image calls."""
        if len(images) == 0:
            c, h, w = self.spatial_shape
            return np.zeros((0, self.descriptor_dim), np.float32), np.zeros((0, c, h, w), np.float32)
        gs, ss = [], []
        for i in range(0, len(images), _CHUNK):
            g, s = self._forward(self.preprocess(images[i:i + _CHUNK]))
            gs.append(g)
            ss.append(s)
        return np.concatenate(gs), np.concatenate(ss)


def read_blob(path: str | Path, what: str, file_format: str, fix: str) -> dict[str, Any]:
    """The dict a trainer saved with torch.save under {"format": file_format, ...}: a missing,
    corrupt or foreign file is a WeightsError naming `what` (e.g. "DeepVO weight file"), the path and `fix`."""
    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"{what} {path} does not exist. {fix}")
    try:
        blob = torch.load(io.BytesIO(path.read_bytes()), map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated or foreign file surfaces as several exception types
        raise WeightsError(f"{what} {path} is corrupt or not a torch file ({type(exc).__name__}). {fix}") from exc
    if not isinstance(blob, dict) or blob.get("format") != file_format:
        got = blob.get("format") if isinstance(blob, dict) else type(blob).__name__
        raise WeightsError(f"{path} is not a {what} (format {got!r}, expected {file_format!r}): it may be another "
                           f"network's weights. {fix}")
    return blob


def shipped_file(weights_dir: Path, section: dict[str, Any], what: str, fix: str) -> tuple[Path, str]:
    """(path, sha256) of the weight file a manifest section names, checked against its sha256: a
    missing or changed file is a WeightsError naming `what`, the file and `fix`."""
    path = Path(weights_dir) / section["file"]
    manifest = Path(weights_dir) / MANIFEST
    if not path.is_file():
        raise WeightsError(f"{what} {path} named by {manifest} does not exist. {fix}")
    digest = file_sha256(path)
    if digest != section["sha256"]:
        raise WeightsError(f"{what} {path} has sha256 {digest[:16]}..., but {manifest} says "
                           f"{str(section['sha256'])[:16]}...: the file was changed or damaged. {fix}")
    return path, digest


def _read_weights(path: Path) -> Any:
    if not path.is_file():
        raise WeightsError(f"weight file {path} does not exist. Fix: run `tnr train features` to make "
                           f"it, or pass the path of an existing file")
    try:
        data = path.read_bytes()
        return torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated or foreign file surfaces as several exception types
        raise WeightsError(f"weight file {path} is corrupt or not a torch state_dict ({type(exc).__name__}: "
                           f"{str(exc).splitlines()[0][:200] if str(exc) else ''}). Fix: re-save it with "
                           f"torch.save(model.state_dict(), path), or rerun `tnr train features`") from exc


def load_checkpoint(path: str | Path, input_size: tuple[int, int] = (160, 120), pooling: str = "grid2x2",
                    image_size: tuple[int, int] = (320, 240), name: str | None = None) -> FeatureExtractor:
    """A FeatureExtractor from a user's checkpoint in torchvision VGG16 layout (`features.N.*`;
    `classifier.*` ignored; may be nested under 'state_dict'). Widths are read from the shapes.
    A missing, corrupt or ill-fitting file raises WeightsError naming the file and key."""
    path = Path(path)
    net = VGG16Features.from_state_dict(_read_weights(path), source=f"weight file {path}")
    return FeatureExtractor(net, input_size, pooling, image_size, name=name or path.stem, sha256=file_sha256(path))


def read_manifest_file(weights_dir: Path = WEIGHTS_DIR, fix: str = "Fix: run `tnr train features`") -> dict[str, Any]:
    """weights_dir/manifest.json as a dict (every network's key); a missing or unreadable file is a
    WeightsError naming it and ending with `fix`."""
    path = Path(weights_dir) / MANIFEST
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise WeightsError(f"weights manifest {path} does not exist. {fix}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise WeightsError(f"weights manifest {path} is not valid JSON ({exc}). {fix}") from exc


def write_manifest_key(weights_dir: Path, key: str, value: dict[str, Any]) -> Path:
    """Set `key` of weights_dir/manifest.json to `value`, re-reading the file just before and leaving
    every other key as it is (other trainers own them); atomic, mode 0644 like the shipped file."""
    from nav.atomic import atomic_write

    path = Path(weights_dir) / MANIFEST
    manifest = json.loads(path.read_text()) if path.is_file() else {}
    manifest[key] = value
    text = json.dumps(manifest, indent=2) + "\n"
    atomic_write(path, lambda f: f.write(text.encode()))
    path.chmod(0o644)  # atomic_write's temporary file is private (mkstemp)
    return path


def read_manifest(weights_dir: Path = WEIGHTS_DIR) -> dict[str, Any]:
    """The shipped weights' manifest (name, file, sha256, widths, input_size, pooling, ...)."""
    path = weights_dir / MANIFEST
    manifest = read_manifest_file(weights_dir)
    for key in ("name", "file", "sha256", "input_size", "pooling"):
        if key not in manifest:
            raise WeightsError(f"weights manifest {path} has no field {key!r}. Fix: run `tnr train features`")
    return manifest


def load_default(image_size: tuple[int, int] = (320, 240), weights_dir: Path = WEIGHTS_DIR) -> FeatureExtractor:
    """The shipped extractor (models/weights/vgg16_tnr.pt), checked against the manifest's sha256."""
    manifest = read_manifest(weights_dir)
    path = weights_dir / manifest["file"]
    if not path.is_file():
        raise WeightsError(f"weight file {path} named by {weights_dir / MANIFEST} does not exist. "
                           f"Fix: run `tnr train features`")
    digest = file_sha256(path)
    if digest != manifest["sha256"]:
        raise WeightsError(f"weight file {path} has sha256 {digest[:16]}..., but {weights_dir / MANIFEST} says "
                           f"{str(manifest['sha256'])[:16]}...: the file was changed or damaged. Fix: run "
                           f"`tnr train features` (or restore the file)")
    net = VGG16Features.from_state_dict(_read_weights(path), source=f"weight file {path}")
    return FeatureExtractor(net, tuple(manifest["input_size"]), manifest["pooling"], image_size,
                            name=manifest["name"], sha256=digest)
