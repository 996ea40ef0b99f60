"""Visual place classifier (VPC): a camera image -> the grid cell it was taken in (DSL Sec. II-B).

DSL Sec. II-B: "the VPR task was formulated as a classification task over a set of predefined
place classes", the cells of a regular grid (nav.cells.CellGrid, 30 m x 30 m), by fine-tuning
VGG16. `PlaceNet` is the project's VGG16-layout conv stack (models.vgg.VGG16Features, up to
conv5_2) with a classification head: conv5_2 average-pooled to a 2 x 2 grid (the feature
extractor's grid2x2 layout, keeping the coarse arrangement of the view), then an MLP over the
grid's cells. The paper fine-tunes an ImageNet VGG16; no pretrained weights can be downloaded
here (FINDINGS.md), so the initialisation is the shipped in-project backbone
(models/weights/vgg16_tnr.pt, place-recognition features trained on rendered rooms), with its
first blocks frozen.

DSL Sec. II-B, cell -> position: "the location and orientation vectors of these viewpoints [the
training images of the top-one class] were averaged": `cell_positions` is that table (mean x, y;
circular mean yaw), NaN for cells without training images; classes without training images are
never predicted.

Input size vs accuracy vs speed (held-out top-1 of a separate drive; ms of one call: 320x240 image,
resize to softmax, batch 1, 1 torch thread, the three back to back on the shared 2-core CPU):

  | input   | district, 40 cells, 2000 steps     | campus, 20 m cells, 300 steps | ms / call |
  |---------|------------------------------------|-------------------------------|-----------|
  | 96x72   | 0.902 (near border 0.71)           | 0.837                         | 3.4       |
  | 128x96  | 0.928 (near border 0.75)           | 0.864                         | 5.2       |
  | 160x120 | 0.928 (near border 0.74)           | 0.825                         | 6.8       |

(district: the forward drives only.) 128x96: the accuracy of 160x120 at three quarters of its
cost. The shipped weights are 128x96 trained by `tnr train place-classifier` on both directions
of every training route, 3000 steps: held-out top-1 0.948 (near border 0.81) on held-out drives in
both directions (manifest: "place_classifier").

`PlaceClassifier(image) -> (cell, probs)` is what the diagnoser calls; its `identity` (name,
input size, camera size, grid, workspace, sha256) is what a diagnosis log stores. Weights
remember their grid, workspace and sizes; loading them for another is a WeightsError.
"""
from __future__ import annotations

import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from models.features import WEIGHTS_DIR, file_sha256, normalise, read_manifest, resize, to_tensor
from models.vgg import VGG16Features
from nav.cells import CellGrid
from nav.errors import ConfigError, WeightsError

NAME = "place_classifier"
FILE = f"{NAME}.pt"
FORMAT_VERSION = 1
POOL_GRID = (2, 2)  # conv5_2 average-pooled to 2 x 2 (the extractor's grid2x2 layout)
BLOCK_ENDS = (5, 10, 17, 24)  # torchvision indices just after each of VGG16's first four max-pools
CONV5_2_END = 28  # features[:28] ends with the ReLU after conv5_2 (models.vgg.CONV5_2 = 27)
_CHUNK = 16


# --- the cell -> position table ----------------------------------------------------------------
def cell_positions(poses: np.ndarray, cells: np.ndarray, n_cells: int) -> np.ndarray:
    """(n_cells, 3) table: per cell the mean (x, y) m and the circular mean yaw (rad, in (-pi, pi])
    of the training viewpoints `poses` (N, 3) labelled with that cell (`cells` (N,), -1 ignored);
    NaN rows for cells without training images. DSL Sec. II-B: location and orientation averaged."""
    poses = np.asarray(poses, dtype=float)
    cells = np.asarray(cells, dtype=int)
    table = np.full((n_cells, 3), np.nan)
    for c in range(n_cells):
        p = poses[cells == c]
        if len(p):
            table[c, :2] = p[:, :2].mean(axis=0)
            # the mean of the unit orientation vectors; its direction is the circular mean
            table[c, 2] = np.arctan2(np.sin(p[:, 2]).mean(), np.cos(p[:, 2]).mean())
    return table


def distance_to_border(grid: CellGrid, xy: np.ndarray) -> np.ndarray:
    """Distance (m) from each point (..., 2) to the nearest line between two cells of `grid` (its
    inner grid lines; inf for a 1 x 1 grid)."""
    p = np.asarray(xy, dtype=float)
    d = np.full(p.shape[:-1], np.inf)
    for axis in (0, 1):
        n = grid.shape[axis]
        if n < 2:
            continue
        lines = grid.origin[axis] + grid.size * np.arange(1, n)
        d = np.minimum(d, np.abs(p[..., axis, None] - lines).min(axis=-1))
    return d


# --- the network -------------------------------------------------------------------------------
class PlaceNet(nn.Module):
    """VGG16 conv stack (to conv5_2) + grid2x2 average pooling + LayerNorm + MLP head -> logits (B, n_cells).

    `frozen_blocks` (0-4) of VGG16's five blocks are kept fixed (run without gradients) when
    fine-tuning; `hidden` = 0 makes the head a single linear layer."""

    def __init__(self, backbone: VGG16Features, n_cells: int, hidden: int = 256, dropout: float = 0.3,
                 frozen_blocks: int = 2) -> None:
        super().__init__()
        if not 0 <= frozen_blocks <= 4:
            raise ConfigError(f"frozen_blocks must be 0..4 (VGG16 blocks kept fixed), got {frozen_blocks!r}")
        self.backbone = backbone
        self.n_cells, self.hidden, self.dropout, self.frozen_blocks = int(n_cells), int(hidden), float(dropout), int(frozen_blocks)
        d = backbone.widths[4] * POOL_GRID[0] * POOL_GRID[1]
        # LayerNorm: the pooled activations' scale differs by orders of magnitude between backbones
        # (a fresh VGG init without batch norm vs trained weights); the head sees unit-scale inputs
        layers: list[nn.Module] = [nn.Flatten(), nn.LayerNorm(d), nn.Dropout(dropout)]
        if hidden > 0:
            layers += [nn.Linear(d, hidden), nn.ReLU(inplace=True), nn.Dropout(dropout)]
            d = hidden
        layers.append(nn.Linear(d, n_cells))
        self.head = nn.Sequential(*layers)
        self._split = 0 if frozen_blocks == 0 else BLOCK_ENDS[frozen_blocks - 1]
        for layer in list(backbone.features)[:self._split]:
            for p in layer.parameters():
                p.requires_grad_(False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) ImageNet-normalised images -> (B, n_cells) logits."""
        feats = self.backbone.features
        with torch.no_grad():  # frozen blocks: no activations kept for backward
            for layer in feats[:self._split]:
                x = layer(x)
        for layer in feats[self._split:CONV5_2_END]:
            x = layer(x)
        return self.head(F.adaptive_avg_pool2d(x, POOL_GRID))


# --- the classifier the diagnoser calls --------------------------------------------------------
class PlaceClassifier:
    """A trained PlaceNet with its grid, workspace, sizes and cell -> position table.

    `classifier(image)` -> (cell, probs (n_cells,) float32): the top-one class and the softmax
    over the grid's cells (cells without training images get probability 0 and are never the
    answer). `position(cell)` -> (x, y, yaw): DSL Sec. II-B's averaged viewpoint of that cell's
    training images, world frame, m and rad. Images are `image_size` (width, height) HxWx3 uint8
    RGB camera images, area-resized to `input_size`, ImageNet-normalised."""

    def __init__(self, net: PlaceNet, grid: CellGrid, workspace: str, table: np.ndarray,
                 input_size: tuple[int, int], image_size: tuple[int, int], name: str = NAME,
                 sha256: str = "", info: dict[str, Any] | None = None) -> None:
        table = np.asarray(table, dtype=float)
        if table.shape != (grid.n_cells, 3):
            raise WeightsError(f"field 'table': the cell -> position table has shape {table.shape}, the grid has "
                               f"{grid.n_cells} cells (expected ({grid.n_cells}, 3)). Fix: retrain the classifier")
        if net.n_cells != grid.n_cells:
            raise WeightsError(f"field 'grid': the network has {net.n_cells} classes but the grid has {grid.n_cells} "
                               f"cells. Fix: retrain the classifier for this grid")
        self.net = net.eval()
        self.grid, self.workspace, self.table = grid, str(workspace), table
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.name, self.sha256, self.info = name, sha256, dict(info or {})
        self._known = torch.from_numpy(np.isfinite(table[:, 0]))

    @property
    def n_cells(self) -> int:
        return self.grid.n_cells

    @property
    def identity(self) -> dict[str, Any]:
        """What a diagnosis log stores to tell which classifier made its measurements (JSON)."""
        return {"name": self.name, "input_size": list(self.input_size), "image_size": list(self.image_size),
                "grid": self.grid.as_dict(), "workspace": self.workspace, "sha256": self.sha256}

    def preprocess(self, images: Sequence[np.ndarray]) -> torch.Tensor:
        """HxWx3 uint8 camera images -> (B, 3, h, w) normalised float32 network input."""
        out = []
        for k, img in enumerate(images):
            img = np.asarray(img)
            want = (self.image_size[1], self.image_size[0], 3)
            if img.shape != want or img.dtype != np.uint8:
                raise ConfigError(f"field 'image' (image {k}): shape {img.shape} dtype {img.dtype}, but this place "
                                  f"classifier takes {self.image_size[0]}x{self.image_size[1]} RGB uint8 camera images "
                                  f"(shape {want}). Fix: pass the camera it was trained for, or retrain it for "
                                  f"this camera")
            out.append(resize(img, self.input_size))
        return normalise(to_tensor(np.stack(out)))

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        """Network logits with never-trained cells masked to -inf."""
        return self.net(x).masked_fill(~self._known, float("-inf"))

    def batch(self, images: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Many images -> (cells (B,) int64, probs (B, n_cells) float32); same values as per-image calls."""
        if len(images) == 0:
            return np.zeros(0, np.int64), np.zeros((0, self.n_cells), np.float32)
        probs = []
        with torch.inference_mode():
            for i in range(0, len(images), _CHUNK):
                x = self.preprocess(images[i:i + _CHUNK])
                probs.append(torch.softmax(self.logits(x), dim=1).numpy())
        p = np.concatenate(probs).astype(np.float32, copy=False)
        return p.argmax(axis=1).astype(np.int64), p

    def __call__(self, image: np.ndarray) -> tuple[int, np.ndarray]:
        """One HxWx3 uint8 camera image -> (top-one cell, probs (n_cells,) float32)."""
        with torch.inference_mode():
            p = torch.softmax(self.logits(self.preprocess([image])), dim=1)[0].numpy()
        return int(p.argmax()), p.astype(np.float32, copy=False)

    def position(self, cell: int) -> tuple[float, float, float]:
        """(x, y, yaw) m, rad: the averaged viewpoint of cell's training images (NaN if it had none)."""
        c = self.grid.check(cell)
        x, y, yaw = self.table[c]
        return float(x), float(y), float(yaw)

    def save(self, path: str | Path) -> Path:
        """Write the weights, grid, workspace, sizes and table to one torch file (atomic); returns the path."""
        from nav.atomic import atomic_write

        meta = {"format_version": FORMAT_VERSION, "name": self.name, "grid": self.grid.as_dict(),
                "workspace": self.workspace, "input_size": list(self.input_size), "image_size": list(self.image_size),
                "widths": list(self.net.backbone.widths), "hidden": self.net.hidden, "dropout": self.net.dropout,
                "frozen_blocks": self.net.frozen_blocks, "normalisation": "imagenet", "info": self.info}
        blob = {"meta": json.dumps(meta),
                "backbone": {k: v.detach().clone() for k, v in self.net.backbone.state_dict().items()},
                "head": {k: v.detach().clone() for k, v in self.net.head.state_dict().items()},
                "table": torch.from_numpy(self.table.copy())}
        path = Path(path)
        atomic_write(path, lambda f: torch.save(blob, f))
        path.chmod(0o644)  # mkstemp made it private; weights are shipped files
        self.sha256 = file_sha256(path)
        return path

    @classmethod
    def load(cls, path: str | Path, *, grid: CellGrid | None = None, workspace: str | None = None,
             image_size: tuple[int, int] | None = None, input_size: tuple[int, int] | None = None) -> PlaceClassifier:
        """Load a saved classifier; each of grid / workspace / image_size / input_size that is given must be
        the one the weights were trained for, else WeightsError naming the field and the fix."""
        path = Path(path)
        if not path.is_file():
            raise WeightsError(f"place-classifier weight file {path} does not exist. Fix: run `tnr train "
                               f"place-classifier` (models.train_place_classifier.train), or pass an existing file")
        try:
            blob = torch.load(io.BytesIO(path.read_bytes()), map_location="cpu", weights_only=True)
            meta = json.loads(blob["meta"])
            version = meta["format_version"]
        except Exception as exc:  # a truncated or foreign file surfaces as several exception types
            raise WeightsError(f"place-classifier weight file {path} is corrupt or not a place classifier "
                               f"({type(exc).__name__}: {str(exc)[:200]}). Fix: rerun `tnr train place-classifier`") from exc
        if version != FORMAT_VERSION:
            raise WeightsError(f"place-classifier weight file {path} has format_version {version!r}, this code reads "
                               f"{FORMAT_VERSION}. Fix: rerun `tnr train place-classifier`")
        saved_grid = CellGrid.from_dict(meta["grid"])
        wanted = {"grid": (grid, saved_grid), "workspace": (workspace, meta["workspace"]),
                  "image_size": (None if image_size is None else tuple(int(v) for v in image_size),
                                 tuple(meta["image_size"])),
                  "input_size": (None if input_size is None else tuple(int(v) for v in input_size),
                                 tuple(meta["input_size"]))}
        for field, (want, have) in wanted.items():
            if want is not None and want != have:
                show = (lambda g: g.as_dict()) if field == "grid" else (lambda v: v)
                raise WeightsError(f"place-classifier weight file {path}: field {field!r} is {show(have)!r}, but "
                                   f"{show(want)!r} was asked for: these weights classify another "
                                   f"{'workspace' if field == 'workspace' else field.replace('_', ' ')}. Fix: train "
                                   f"them for it (`tnr train place-classifier` on that scene's training routes "
                                   f"with that {field}), or load the weights made for it")
        try:
            backbone = VGG16Features.from_state_dict(blob["backbone"], source=f"weight file {path} (backbone)")
            net = PlaceNet(backbone, saved_grid.n_cells, meta["hidden"], meta["dropout"], meta["frozen_blocks"])
            net.head.load_state_dict(blob["head"], strict=True)
        except (KeyError, RuntimeError) as exc:
            raise WeightsError(f"place-classifier weight file {path} does not fit its own description "
                               f"({type(exc).__name__}: {str(exc)[:200]}). Fix: rerun `tnr train place-classifier`") from exc
        return cls(net, saved_grid, meta["workspace"], blob["table"].numpy(), tuple(meta["input_size"]),
                   tuple(meta["image_size"]), name=meta["name"], sha256=file_sha256(path), info=meta.get("info"))


def load_default(grid: CellGrid | None = None, workspace: str | None = None,
                 image_size: tuple[int, int] | None = None, weights_dir: Path = WEIGHTS_DIR) -> PlaceClassifier:
    """The shipped classifier (the manifest's "place_classifier" entry), checked against its sha256;
    grid / workspace / image_size as in `PlaceClassifier.load`."""
    manifest = read_manifest(weights_dir)
    entry = manifest.get(NAME)
    if not isinstance(entry, dict) or "file" not in entry or "sha256" not in entry:
        raise WeightsError(f"{weights_dir / 'manifest.json'} has no {NAME!r} entry with file and sha256. Fix: run "
                           f"`tnr train place-classifier`")
    path = weights_dir / entry["file"]
    if path.is_file() and file_sha256(path) != entry["sha256"]:
        raise WeightsError(f"place-classifier weight file {path} has sha256 {file_sha256(path)[:16]}..., but the "
                           f"manifest says {str(entry['sha256'])[:16]}...: the file was changed or damaged. Fix: "
                           f"rerun `tnr train place-classifier` (or restore the file)")
    return PlaceClassifier.load(path, grid=grid, workspace=workspace, image_size=image_size)
