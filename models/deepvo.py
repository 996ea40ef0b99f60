"""DeepVO: learned monocular visual odometry, the VO module of DSL's deep SLAM (DSL Sec. II-A, Fig. 3).

DeepVO (Wang et al., ICRA 2017): a FlowNet CNN (Dosovitskiy et al. 2015) encodes two consecutive
RGB frames; an LSTM runs over the sequence of encodings and a linear layer predicts each frame's
pose relative to the previous one. Trained with DSL eq. (3) (`deepvo_loss`, alpha = 100) by
models/train_deepvo.py.

Departures from DeepVO, and why (measured on campus drives, models/train_deepvo.py's recipe):
  - Planar output: (dx, dy, dyaw) of frame k in frame k-1's robot frame (x forward, y left; m,
    rad), not a 6-DoF pose: the robot drives on flat ground and DSL's EKF is planar.
  - Size: DeepVO's FlowNetS encoder is 14.6 M parameters at 184 x 608 (its LSTM 135 M). Ours keeps
    FlowNet's nine-conv layout (7/5/5/3/3/3/3/3/3 kernels, six stride-2 stages, BatchNorm, LeakyReLU
    0.1) at 1/8 to 1/16 of its widths on 96 x 72 input, a 1x1 squeeze to 64 x 2 x 2 before the
    LSTM (2 layers of 128 units, not 1000): 1.16 M parameters, 2.3 MB as float16.
  - FlowNetC, not FlowNetS: conv1-conv2 run on each frame (shared weights), then FlowNet's
    correlation layer (+-3 cells at 1/4 resolution, +-12 px of input) and conv_redir feed conv3.
    With the frames stacked into conv1 (FlowNetS, `correlation=0`), the held-out error stayed at
    the constant-velocity prior's for 200-600 Adam steps (BatchNorm or GroupNorm, stacked or
    differenced frames; with GroupNorm at lr 1e-3 the features collapsed to a constant within 25
    steps): the DeepVO ports' "learns nothing without pretrained FlowNet". With the correlation and
    BatchNorm the held-out yaw error fell below the prior's within 25 steps (0.79 vs 1.19 deg).
  - Head: sees the LSTM output and the pair's own encoding (`skip`); starts at zero, so an untrained
    network predicts `label_mean` (the constant-velocity prior) and training has to beat it. A toy
    moving-texture task took ~200 steps to learn without the skip, ~40 with it.
  - Labels: the head predicts normalised increments z; the increment is `label_mean +
    label_scale * z` (training mean / std per component, stored in the weights). The loss is on
    metres and radians, as eq. (3).
  - BatchNorm statistics are recomputed over 60 training batches after training: batches of 8
    sub-sequences of near-duplicate frames make the running averages noisy (held-out yaw error
    jumped 0.6 -> 4.9 deg between evaluations without it). GroupNorm (`norm="group"`) has no such
    gap but learned ~5x slower.

Size / speed trade-off (`DeepVO.__call__` per frame pair: resize + encoder + one LSTM step; and one
training step of 8 sub-sequences x 6 pairs; torch 2.13 CPU, 1 thread, measured while another
training ran on this shared 2-core machine, so read them as ratios):
    | input   | encoder out | params | ms/pair FlowNetC (S) | train step FlowNetC (S) |
    | 96x72   | 64x2x2      | 1.16 M | 12.2 (8.5)           | 1.2 s (0.34 s)          |
    | 128x96  | 64x2x2      | 1.16 M | 13.3 (10.8)          | 2.1 s (0.56 s)          |
    | 160x120 | 64x2x3      | 1.23 M | 21.6 (11.4)          | 3.4 s (0.87 s)          |
96 x 72 was chosen for the training budget (first measured at ~1400 steps in ~33 min on the shared
machine; the shipped run, 3000 steps on one thread, took 20 min: manifest "train.seconds"); the held-out
figures are in models/weights/manifest.json ("deepvo").

Camera frames are HxWx3 uint8 RGB of the camera the weights were trained with (`image_size`,
160 x 120), area-resized to `input_size`; pixel values are scaled to [0, 1] and centred (-0.5).
"""
from __future__ import annotations

import io
import math
import json
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from nav.atomic import atomic_write
from models.features import file_sha256  # noqa: F401  (re-exported: train_deepvo and the tests import it here)
from models.features import read_blob, read_manifest_file, shipped_file, weights_digest
from nav.errors import ConfigError, WeightsError

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
DEFAULT_NAME = "deepvo"
MANIFEST = "manifest.json"
MANIFEST_KEY = "deepvo"
FILE_FORMAT = "tnr-deepvo/1"
STAGES = 6  # stride-2 convolutions, as FlowNetS (conv1 .. conv6)
MIN_SIDE = 64  # 2**STAGES: the smallest input side that leaves a feature map after six stride-2 stages
_KERNELS = (7, 5, 5, 3, 3, 3, 3, 3, 3)  # FlowNetS conv1, conv2, conv3, conv3_1, conv4, conv4_1, conv5, conv5_1, conv6
_STRIDES = (2, 2, 2, 1, 2, 1, 2, 1, 2)
REDIR = 16  # channels of FlowNetC's conv_redir (the previous frame's own features beside the correlation)
_CHUNK = 64  # frame pairs per encoder pass in batch evaluation


@dataclass(frozen=True)
class DeepVOConfig:
    """Architecture and label normalisation of a DeepVO network (stored in its weight file)."""

    input_size: tuple[int, int] = (96, 72)
    """Network input (width, height) px; at least 64 on each side (six stride-2 stages)."""
    widths: tuple[int, ...] = (16, 32, 64, 64, 128, 128, 128, 128, 128)
    """Channels of FlowNetS's nine convs (FlowNetS: 64, 128, 256, 256, 512, 512, 512, 512, 1024)."""
    correlation: int = 3
    """FlowNetC's correlation layer after conv2 (1/4 resolution), max displacement in feature cells
    (3: +-12 px at the input); 0 = FlowNetS, the frames stacked into conv1 (`pair_input`)."""
    pair_input: str = "difference"
    """What the first conv sees: "stack" (the two frames, FlowNetS / DeepVO) or "difference" (the
    previous frame and the change to the next one: the same information, but motion is salient
    from the first step; see module doc)."""
    norm: str = "batch"
    """Normalisation after each conv: "batch" (FlowNetS, DeepVO; its running statistics are
    recomputed over many training batches after training) or "group" (GroupNorm, groups of 8
    channels: no train/eval difference, but it learned ~5x slower here, see module doc)."""
    squeeze: int = 64
    """1x1 conv channels after conv6, before the map is flattened into the LSTM input."""
    hidden: int = 128
    """LSTM units per layer (DeepVO: 1000)."""
    lstm_layers: int = 2
    """Stacked LSTM layers (DeepVO: 2)."""
    dropout: float = 0.2
    """Dropout on the encoding and between LSTM layers (training only)."""
    skip: bool = True
    """The head also sees the pair's encoding beside the LSTM output (DeepVO: LSTM output only)."""
    label_mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Mean training increment (dx m, dy m, dyaw rad): the prediction of an untrained head."""
    label_scale: tuple[float, float, float] = (0.1, 0.01, 0.02)
    """Per-component std of the training increments (m, m, rad): the head's output unit."""
    output_gain: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Gain on each predicted component (dx, dy, dyaw), applied last: the training run's metric
    scale calibration (`models.train_deepvo.calibrate_scale`; 1 = none, as in files made before it)."""

    def __post_init__(self) -> None:
        w, h = (int(v) for v in self.input_size)
        if w < MIN_SIDE or h < MIN_SIDE:
            raise ConfigError(f"DeepVOConfig.input_size {tuple(self.input_size)} is too small: each side must be at "
                              f"least {MIN_SIDE} px (six stride-2 stages), e.g. (96, 72)... use (128, 96)")
        if len(self.widths) != len(_KERNELS) or min(self.widths) < 1:
            raise ConfigError(f"DeepVOConfig.widths must be {len(_KERNELS)} positive channel counts (FlowNetS's "
                              f"nine convs), got {tuple(self.widths)}")
        if not (isinstance(self.correlation, int) and 0 <= self.correlation <= 8):
            raise ConfigError(f"DeepVOConfig.correlation must be a whole number of feature cells in [0, 8], got "
                              f"{self.correlation!r}")
        if self.pair_input not in ("stack", "difference"):
            raise ConfigError(f"DeepVOConfig.pair_input must be 'stack' or 'difference', got {self.pair_input!r}")
        if self.norm not in ("batch", "group"):
            raise ConfigError(f"DeepVOConfig.norm must be 'batch' or 'group', got {self.norm!r}")
        if min(self.label_scale) <= 0:
            raise ConfigError(f"DeepVOConfig.label_scale must be positive (m, m, rad), got {self.label_scale}")
        gain = tuple(float(v) for v in self.output_gain)
        if len(gain) != 3 or not all(math.isfinite(v) and v > 0 for v in gain):
            raise ConfigError(f"DeepVOConfig.output_gain must be 3 finite gains > 0 (dx, dy, dyaw), got "
                              f"{tuple(self.output_gain)}: use (1.0, 1.0, 1.0) for none")
        object.__setattr__(self, "output_gain", gain)
        object.__setattr__(self, "input_size", (w, h))
        object.__setattr__(self, "widths", tuple(int(v) for v in self.widths))
        object.__setattr__(self, "label_mean", tuple(float(v) for v in self.label_mean))
        object.__setattr__(self, "label_scale", tuple(float(v) for v in self.label_scale))

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "config") -> DeepVOConfig:
        """From plain data (a weight file's "config"); unknown keys are an error naming them."""
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(d) - known)
        if unknown:
            raise WeightsError(f"{source}: unknown DeepVOConfig field(s) {unknown}; known: {sorted(known)}")
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        try:
            return cls(**kw)
        except ConfigError as exc:
            raise WeightsError(f"{source}: {exc}. {_FIX}") from exc


def correlation(f1: torch.Tensor, f2: torch.Tensor, d: int) -> torch.Tensor:
    """FlowNetC's correlation layer: for every displacement (u, v) in [-d, d]^2 feature cells, the
    cosine similarity of f1 at each location with f2 displaced by (u, v); (M, (2d+1)^2, H, W)."""
    f1, f2 = F.normalize(f1, dim=1), F.normalize(f2, dim=1)
    h, w = f1.shape[2:]
    p = F.pad(f2, (d, d, d, d))
    return torch.stack([(f1 * p[:, :, v:v + h, u:u + w]).sum(1) for v in range(2 * d + 1) for u in range(2 * d + 1)], 1)


def _groups(channels: int) -> int:
    """GroupNorm groups: 8 channels a group (at least one group)."""
    return max(1, channels // 8)


def _side(n: int) -> int:
    for s in _STRIDES:
        n = -(-n // s)  # odd kernel k, padding k // 2: out = ceil(n / stride)
    return n


class DeepVONet(nn.Module):
    """FlowNetS-style encoder over stacked frame pairs + LSTM + linear head.

    forward((B, L, 6, h, w) normalised pairs, state) -> ((B, L, 3) increments in m / rad, state).
    """

    def __init__(self, config: DeepVOConfig = DeepVOConfig()) -> None:
        super().__init__()
        self.config = config
        convs = [self._conv(c_in, c, k, s) for c_in, c, k, s in
                 zip((6,) + config.widths[:-1], config.widths, _KERNELS, _STRIDES)]
        if config.correlation > 0:
            # FlowNetC: conv1-conv2 on each frame (shared), correlation, conv_redir, then conv3 .. conv6
            d = 2 * config.correlation + 1
            convs[0] = self._conv(3, config.widths[0], _KERNELS[0], _STRIDES[0])
            convs[2] = self._conv(d * d + REDIR, config.widths[2], _KERNELS[2], _STRIDES[2])
            self.tower = nn.Sequential(*convs[0], *convs[1])
            self.redir = nn.Sequential(nn.Conv2d(config.widths[1], REDIR, 1), nn.LeakyReLU(0.1, inplace=True))
            convs = convs[2:]
        squeeze = [nn.Conv2d(config.widths[-1], config.squeeze, 1), nn.LeakyReLU(0.1, inplace=True)]
        self.encoder = nn.Sequential(*[m for c in convs for m in c], *squeeze)
        w, h = config.input_size
        self.feature_hw = (_side(h), _side(w))
        self.feature_dim = config.squeeze * self.feature_hw[0] * self.feature_hw[1]
        self.drop = nn.Dropout(config.dropout)
        self.lstm = nn.LSTM(self.feature_dim, config.hidden, config.lstm_layers, batch_first=True,
                            dropout=config.dropout if config.lstm_layers > 1 else 0.0)
        self.head = nn.Linear(config.hidden + (self.feature_dim if config.skip else 0), 3)
        nn.init.zeros_(self.head.weight)  # start at the constant-velocity prior (label_mean)
        nn.init.zeros_(self.head.bias)
        self.register_buffer("label_mean", torch.tensor(config.label_mean, dtype=torch.float32))
        self.register_buffer("label_scale", torch.tensor(config.label_scale, dtype=torch.float32))
        # from the config, not the state dict (files made before the gain existed load unchanged)
        self.register_buffer("output_gain", torch.tensor(config.output_gain, dtype=torch.float32), persistent=False)

    def set_output_gain(self, gain: tuple[float, float, float]) -> None:
        """Set `DeepVOConfig.output_gain` on this network (its config and the buffer it applies)."""
        self.config = replace(self.config, output_gain=tuple(gain))
        self.output_gain.copy_(torch.tensor(self.config.output_gain, dtype=torch.float32))

    def _conv(self, c_in: int, c: int, k: int, s: int) -> list[nn.Module]:
        norm = nn.BatchNorm2d(c) if self.config.norm == "batch" else nn.GroupNorm(_groups(c), c)
        return [nn.Conv2d(c_in, c, k, s, padding=k // 2, bias=False), norm, nn.LeakyReLU(0.1, inplace=True)]

    def encode(self, pairs: torch.Tensor) -> torch.Tensor:
        """(M, 6, h, w) normalised frame pairs (previous frame's channels first) -> (M, feature_dim)."""
        if self.config.correlation > 0:
            m = pairs.shape[0]
            f = self.tower(torch.cat([pairs[:, :3], pairs[:, 3:]], dim=0))
            f1, f2 = f[:m], f[m:]
            x = torch.cat([correlation(f1, f2, self.config.correlation), self.redir(f1)], dim=1)
        elif self.config.pair_input == "difference":
            x = torch.cat([pairs[:, :3], pairs[:, 3:] - pairs[:, :3]], dim=1)
        else:
            x = pairs
        return self.encoder(x).flatten(1)

    def recur(self, enc: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None = None
              ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """(B, L, feature_dim) encodings -> ((B, L, 3) increments in m / rad, LSTM state)."""
        enc = self.drop(enc)
        out, state = self.lstm(enc, state)
        if self.config.skip:
            out = torch.cat([out, enc], dim=-1)
        return (self.label_mean + self.label_scale * self.head(out)) * self.output_gain, state

    def forward(self, pairs: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None = None
                ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        b, l = pairs.shape[:2]
        return self.recur(self.encode(pairs.flatten(0, 1)).view(b, l, -1), state)


# --- loss ------------------------------------------------------------------------------------
def deepvo_loss(pred: torch.Tensor, target: torch.Tensor, alpha: float = 100.0) -> torch.Tensor:
    """DSL eq. (3) on (B, L, 3) poses (x m, y m, yaw rad): per sample, the sum over its L frames of
    the squared position error plus alpha x the squared (wrapped) yaw error; mean over the B samples."""
    dp = ((pred[..., :2] - target[..., :2]) ** 2).sum(-1)
    dyaw = torch.remainder(pred[..., 2] - target[..., 2] + torch.pi, 2 * torch.pi) - torch.pi
    return (dp + alpha * dyaw ** 2).sum(-1).mean()  # DSL eq. (3): (1/N) sum_i sum_k |P^-P|^2 + alpha |phi^-phi|^2


def compose_torch(incs: torch.Tensor) -> torch.Tensor:
    """(B, L, 3) increments -> (B, L, 3) poses of frames 1..L in frame 0 (differentiable)."""
    x = torch.zeros_like(incs[:, 0, 0])
    y, th = torch.zeros_like(x), torch.zeros_like(x)
    out = []
    for k in range(incs.shape[1]):
        dx, dy, dth = incs[:, k, 0], incs[:, k, 1], incs[:, k, 2]
        c, s = torch.cos(th), torch.sin(th)
        x, y, th = x + c * dx - s * dy, y + s * dx + c * dy, th + dth
        out.append(torch.stack([x, y, th], dim=-1))
    return torch.stack(out, dim=1)


# --- preprocessing ---------------------------------------------------------------------------
def resize_frames(frames: np.ndarray, input_size: tuple[int, int]) -> np.ndarray:
    """(N, H, W, 3) uint8 -> (N, h, w, 3) uint8 at input_size (w, h), area interpolation."""
    w, h = input_size
    if frames.shape[1:3] == (h, w):
        return np.ascontiguousarray(frames)
    return np.stack([cv2.resize(f, (w, h), interpolation=cv2.INTER_AREA) for f in frames])


def to_input(frames: np.ndarray | torch.Tensor) -> torch.Tensor:
    """(..., h, w, 3) uint8 -> (..., 3, h, w) float32 in [-0.5, 0.5] (FlowNet-style centring)."""
    x = torch.as_tensor(np.ascontiguousarray(frames) if isinstance(frames, np.ndarray) else frames)
    return x.movedim(-1, -3).to(torch.float32).div_(255.0).sub_(0.5)


def stack_pairs(x: torch.Tensor) -> torch.Tensor:
    """(..., N, 3, h, w) frames -> (..., N-1, 6, h, w): each frame stacked on the one before it."""
    return torch.cat([x[..., :-1, :, :, :], x[..., 1:, :, :, :]], dim=-3)


# --- weights ---------------------------------------------------------------------------------
def round_to_storage(net: DeepVONet) -> DeepVONet:
    """Round the float weights to float16 and back in place: the values the weight file stores (the
    file is half the size; evaluate after this so that the figures are the shipped file's)."""
    with torch.no_grad():
        for v in net.state_dict().values():
            if v.is_floating_point():
                v.copy_(v.to(torch.float16).to(v.dtype))
    return net


def save_weights(net: DeepVONet, path: str | Path, meta: dict[str, Any] | None = None) -> Path:
    """Write state_dict (floats as float16) + config + `meta` (camera, rate, workspace, ...)
    atomically; returns the path. Loading gives float32 weights equal to `round_to_storage(net)`."""
    blob = {"format": FILE_FORMAT, "config": json.loads(json.dumps(asdict(net.config))),
            "meta": json.loads(json.dumps(meta or {})),
            "state_dict": {k: (v.detach().half() if v.is_floating_point() else v.detach()).contiguous().clone()
                           for k, v in net.state_dict().items()}}
    buf = io.BytesIO()
    torch.save(blob, buf)
    path = atomic_write(path, lambda f: f.write(buf.getvalue()))
    os.chmod(path, 0o644)  # the temporary file's 0600 would stay: weights are for everyone to read
    return path


_FIX = "Fix: run `tnr train deepvo` to make it (or pass the path of a DeepVO weight file)"


def load_weights(path: str | Path, input_size: tuple[int, int] | None = None,
                 workspace: str | None = None) -> tuple[DeepVONet, dict[str, Any]]:
    """(network in eval mode, meta) from a file written by `save_weights`. A missing, corrupt or
    foreign file, or one made for another `input_size` or `workspace` (when given), raises
    WeightsError naming the file, the field and the fix."""
    path = Path(path)
    blob = read_blob(path, "DeepVO weight file", FILE_FORMAT, _FIX)
    config = DeepVOConfig.from_dict(dict(blob["config"]), source=f"DeepVO weight file {path}")
    meta = dict(blob.get("meta") or {})
    if input_size is not None and tuple(int(v) for v in input_size) != config.input_size:
        raise WeightsError(f"DeepVO weight file {path} was trained for input_size {list(config.input_size)}, not "
                           f"{list(input_size)}: a network is only valid at the input size it was trained at. Fix: "
                           f"ask for input_size={tuple(config.input_size)}, or retrain with `tnr train deepvo "
                           f"--input-size {input_size[0]}x{input_size[1]}`")
    if workspace is not None and meta.get("workspace") != workspace:
        raise WeightsError(f"DeepVO weight file {path} was trained in workspace {meta.get('workspace')!r}, not "
                           f"{workspace!r}. Fix: train weights for {workspace!r} with `tnr train deepvo`, or load "
                           f"this file with workspace={meta.get('workspace')!r}")
    net = DeepVONet(config)
    try:
        sd = {k: v.to(torch.float32) if torch.is_tensor(v) and v.is_floating_point() else v
              for k, v in dict(blob["state_dict"]).items()}
        net.load_state_dict(sd, strict=True)
    except (RuntimeError, KeyError, TypeError) as exc:
        raise WeightsError(f"DeepVO weight file {path} does not fit its own config ({str(exc).splitlines()[0][:200]})."
                           f" {_FIX}") from exc
    return net.eval(), meta


# --- inference -------------------------------------------------------------------------------
@dataclass
class _State:
    prev: torch.Tensor | None = None  # previous frame, network input (3, h, w)
    lstm: tuple[torch.Tensor, torch.Tensor] | None = None
    steps: int = 0  # pairs since the last LSTM reset
    extra: dict[str, Any] = field(default_factory=dict)


class DeepVO:
    """Stateful odometry for the diagnoser: `vo(frame)` -> increment (dx, dy, dyaw) float64 (3,)
    of this frame in the previous frame's robot frame (m, rad), or None for the first frame after
    construction or `reset()`. Frames are HxWx3 uint8 of `image_size` (width, height) px.

    `reset_every`: the LSTM state is zeroed every so many pairs (the previous frame is kept), so
    that it never runs longer than the sub-sequences it was trained on; None carries it forever.
    """

    def __init__(self, net: DeepVONet, image_size: tuple[int, int] | None = None, name: str = "custom",
                 sha256: str | None = None, meta: dict[str, Any] | None = None, reset_every: int | None = None) -> None:
        self.net = net.eval()
        self.meta = dict(meta or {})
        cam = image_size or self.meta.get("image_size") or net.config.input_size
        self.image_size = (int(cam[0]), int(cam[1]))
        if reset_every is None:
            reset_every = self.meta.get("reset_every")
        if reset_every is not None and int(reset_every) < 1:
            raise ConfigError(f"DeepVO reset_every must be a whole number >= 1 or None, got {reset_every!r}")
        self.reset_every = None if reset_every is None else int(reset_every)
        self.name = name
        self.sha256 = sha256 if sha256 is not None else weights_digest(net)
        self._s = _State()

    @property
    def input_size(self) -> tuple[int, int]:
        return self.net.config.input_size

    @property
    def identity(self) -> dict[str, Any]:
        """What a manifest or a diagnoser log stores to name this odometry (JSON-serialisable)."""
        return {"name": self.name, "sha256": self.sha256, "input_size": list(self.input_size),
                "image_size": list(self.image_size), "reset_every": self.reset_every,
                "rate_hz": self.meta.get("rate_hz"), "workspace": self.meta.get("workspace")}

    def reset(self) -> None:
        """Forget the previous frame and the LSTM state: the next call returns None."""
        self._s = _State()

    def check(self, image: np.ndarray, field_name: str = "image") -> np.ndarray:
        """`image` as an HxWx3 uint8 array of image_size, or ConfigError naming `field_name`."""
        image = np.asarray(image)
        w, h = self.image_size
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ConfigError(f"DeepVO {field_name} has shape {image.shape} dtype {image.dtype}: pass HxWx3 uint8 RGB")
        if image.shape[:2] != (h, w):
            raise ConfigError(f"DeepVO {field_name} is {image.shape[1]}x{image.shape[0]} px but these weights take "
                              f"{w}x{h} camera frames (image_size): render at {w}x{h}, or build DeepVO with "
                              f"image_size=({image.shape[1]}, {image.shape[0]}) (frames are resized to "
                              f"{self.input_size[0]}x{self.input_size[1]}; keep the training camera's field of view)")
        return image

    def __call__(self, image: np.ndarray) -> np.ndarray | None:
        x = to_input(resize_frames(self.check(image)[None], self.input_size))[0]
        s = self._s
        if s.prev is None:
            s.prev = x
            return None
        if self.reset_every is not None and s.steps >= self.reset_every:
            s.lstm, s.steps = None, 0
        with torch.inference_mode():
            enc = self.net.encode(torch.cat([s.prev, x], dim=0)[None])
            inc, s.lstm = self.net.recur(enc[None], s.lstm)
        s.prev, s.steps = x, s.steps + 1
        return inc[0, 0].to(torch.float64).numpy().copy()

    def sequence(self, frames: np.ndarray | Sequence[np.ndarray]) -> np.ndarray:
        """(N, H, W, 3) uint8 frames of one drive -> (N-1, 3) float64 increments: the same numbers
        as N calls after a reset (to float32 round-off), computed in batches. Leaves the state alone."""
        frames = np.asarray(frames)
        if frames.ndim != 4:
            raise ConfigError(f"DeepVO frames must be (N, H, W, 3) uint8, got shape {frames.shape}")
        if len(frames):
            self.check(frames[0], "frames[0]")
            self.check(frames[-1], "frames[-1]")
        return predict_increments(self.net, resize_frames(frames, self.input_size), self.reset_every)


def predict_increments(net: DeepVONet, frames: np.ndarray, reset_every: int | None = None) -> np.ndarray:
    """(N, h, w, 3) uint8 frames already at the network's input size -> (N-1, 3) float64
    increments, LSTM state carried over the whole drive (zeroed every `reset_every` pairs)."""
    if len(frames) < 2:
        return np.zeros((0, 3))
    was_training = net.training
    net.eval()
    with torch.inference_mode():
        encs = []
        for i in range(0, len(frames) - 1, _CHUNK):
            x = to_input(frames[i:i + _CHUNK + 1])
            encs.append(net.encode(stack_pairs(x)))
        enc = torch.cat(encs)[None]  # (1, N-1, D)
        k = enc.shape[1] if reset_every is None else int(reset_every)
        out = [net.recur(enc[:, i:i + k])[0] for i in range(0, enc.shape[1], k)]
    net.train(was_training)
    return torch.cat(out, dim=1)[0].to(torch.float64).numpy()


# --- shipped weights -------------------------------------------------------------------------
def read_manifest(weights_dir: Path = WEIGHTS_DIR) -> dict[str, Any]:
    """The "deepvo" section of models/weights/manifest.json (file, sha256, config, figures)."""
    path = weights_dir / MANIFEST
    section = read_manifest_file(weights_dir, _FIX).get(MANIFEST_KEY)
    if not isinstance(section, dict) or "file" not in section or "sha256" not in section:
        raise WeightsError(f"weights manifest {path} has no {MANIFEST_KEY!r} section with 'file' and 'sha256'. {_FIX}")
    return section


def load_default(image_size: tuple[int, int] | None = None, weights_dir: Path = WEIGHTS_DIR,
                 workspace: str | None = None, reset_every: int | None = None) -> DeepVO:
    """The shipped DeepVO (models/weights/deepvo.pt), checked against the manifest's sha256."""
    section = read_manifest(weights_dir)
    path, digest = shipped_file(weights_dir, section, "DeepVO weight file", _FIX)
    net, meta = load_weights(path, workspace=workspace)
    return DeepVO(net, image_size, name=section.get("name", DEFAULT_NAME), sha256=digest, meta=meta,
                  reset_every=reset_every)
