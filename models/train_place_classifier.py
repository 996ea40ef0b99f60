"""Train the visual place classifier on a workspace's training drives (`tnr train place-classifier`).

DSL Sec. II-B: the training images of the training domain ("visual experience" with viewpoint
annotation) are labelled with the grid cell of their viewpoint and a VGG16 is fine-tuned to
classify them; the cell -> position table averages each cell's training viewpoints. Here:
  - data: arrays (camera images (N, H, W, 3) uint8 and planar poses (N, 3) x, y, yaw of the base,
    world frame), as recorded by sim.recorder; labels `grid.cell_of(pose xy)`; images area-resized
    once to `input_size`;
  - initialisation: the shipped in-project VGG16-layout backbone (models/weights/vgg16_tnr.pt;
    the paper's is ImageNet VGG16, which cannot be downloaded here), first `frozen_blocks` frozen;
  - augmentation that never uses test-domain appearance: brightness x U(1 +- brightness),
    contrast x U(1 +- contrast) about the image mean, zoom-in up to 1 + `zoom` and shifts of up to
    `shift_px` px (edge-replicated); no flips (a mirrored view is another place), no weather;
  - class-balanced sampling (each cell drawn equally often, frames uniformly within it) and
    label smoothing; AdamW, cosine learning rate; a `max_minutes` bound;
  - evaluation on held-out frames from a separate drive (another pass / lateral offset / seed; a
    random split of one drive would hold out near-duplicates): top-1, top-1 within `border_m`
    of a cell border vs elsewhere, per-cell top-1, and the position error of the predicted cell's
    table entry.
`train` writes `out`/place_classifier.pt and the "place_classifier" key of manifest.json (only it).
"""
from __future__ import annotations

import datetime
import math
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from models.features import WEIGHTS_DIR, file_sha256, normalise, resize, to_tensor, write_manifest_key
from models.features import load_default as load_default_features
from models.place_classifier import FILE, NAME, PlaceClassifier, PlaceNet, cell_positions, distance_to_border
from models.vgg import VGG16Features
from nav.cells import CellGrid
from nav.errors import ConfigError
from nav.progress import progress_bar


@dataclass(frozen=True)
class Args:
    """Hyperparameters of one training run; the defaults make the shipped weights."""

    seed: int = 0
    """Seeds the head's initial weights (and the backbone's with init="random"), sampling and augmentation."""
    input_size: tuple[int, int] = (128, 96)
    """Network input (width, height) px; camera images are area-resized to it once."""
    init: str = "shipped"
    """Backbone initialisation: "shipped" (models/weights/vgg16_tnr.pt) or "random" (VGG init, `widths`)."""
    widths: tuple[int, ...] = (16, 32, 64, 128, 128)
    """Block widths for init="random" (init="shipped" reads them from the weights)."""
    frozen_blocks: int = 2
    """VGG16 blocks (of 5) kept fixed: the early, generic filters; the rest is fine-tuned."""
    hidden: int = 256
    """Width of the head's hidden layer (0: a single linear layer on the pooled conv5_2)."""
    dropout: float = 0.3
    """Dropout before each linear layer of the head."""
    steps: int = 3000
    """Optimiser steps (batches of 32): ~4 passes over the district's 23.9k training frames (both
    directions of every training route)."""
    batch_size: int = 32
    """Frames per batch, drawn class-balanced."""
    lr: float = 1e-3
    """Peak learning rate of the head (cosine decay over `steps`, 5 % warm-up)."""
    backbone_lr: float = 3e-4
    """Peak learning rate of the fine-tuned backbone blocks."""
    weight_decay: float = 1e-4
    """AdamW weight decay."""
    label_smoothing: float = 0.05
    """Cross-entropy label smoothing (neighbouring cells share views near borders)."""
    brightness: float = 0.15
    """Brightness gain drawn from U(1 - b, 1 + b) per image."""
    contrast: float = 0.15
    """Contrast gain about the image mean drawn from U(1 - c, 1 + c) per image."""
    shift_px: float = 8.0
    """Largest shift (px of the network input) in x and y, edge-replicated."""
    zoom: float = 0.15
    """Largest zoom-in: scale drawn from U(1, 1 + zoom) (a crop of the view, as if a little further on).
    With one training pass per route, zoom 0.15 + shift 8 px did not help (held-out top-1 0.70 vs 0.72
    with shift 6 px, no zoom); the second pass 0.7 m to the side did (0.93): lateral parallax is what
    a 2-D augmentation cannot imitate."""
    border_m: float = 3.0
    """Held-out frames within this distance (m) of a line between cells count as near-border."""
    max_minutes: float = 45.0
    """Stop training after this much wall time (the manifest flags a stopped run)."""
    threads: int = 1
    """torch threads while training (the machines are shared)."""
    compare_sizes: tuple[tuple[int, int], ...] = ()
    """Extra input sizes to train (`compare_steps` each) and report in the trade-off table."""
    compare_steps: int = 2000
    """Steps of each comparison run (= `steps` for a like-for-like trade-off table)."""
    out: Path | None = WEIGHTS_DIR
    """Folder for place_classifier.pt and the manifest's "place_classifier" key (None: write nothing)."""
    show_progress: bool = True
    """Show a rich progress bar."""


# --- data ------------------------------------------------------------------------------------
def labels(grid: CellGrid, poses: np.ndarray, source: str) -> np.ndarray:
    """Cell of each pose (N, 3); ConfigError naming `source` if any lies outside the grid."""
    cells = grid.cell_of(np.asarray(poses, dtype=float)[:, :2])
    if (cells < 0).any():
        i = int(np.flatnonzero(cells < 0)[0])
        raise ConfigError(f"{source}: pose {i} {tuple(np.round(poses[i, :2], 2))} lies outside the cell grid "
                          f"{grid.as_dict()} ({int((cells < 0).sum())} poses do). Fix: pass the workspace's grid")
    return cells


def _check(images: np.ndarray, poses: np.ndarray, source: str) -> None:
    if images.ndim != 4 or images.shape[3] != 3 or images.dtype != np.uint8:
        raise ConfigError(f"field '{source}_images': expected (N, H, W, 3) uint8 camera images, got "
                          f"{images.shape} {images.dtype}")
    if poses.shape != (len(images), 3):
        raise ConfigError(f"field '{source}_poses': expected ({len(images)}, 3) x, y, yaw, got {poses.shape}")


def shrink(images: np.ndarray, input_size: tuple[int, int]) -> np.ndarray:
    """(N, H, W, 3) -> (N, h, w, 3) uint8 at the network input size (area interpolation)."""
    return np.stack([resize(im, input_size) for im in images]) if len(images) else images


def augment(x: torch.Tensor, args: Args, gen: torch.Generator) -> torch.Tensor:
    """Brightness, contrast, zoom and shift of (B, 3, h, w) images in [0, 1] (training domain only):
    one affine resampling per image (scale U(1, 1 + zoom), translation U(-shift_px, shift_px) px plus
    whatever the zoom leaves room for), edges replicated."""
    b, _, h, w = x.shape
    gain = torch.empty(b, 1, 1, 1).uniform_(1 - args.brightness, 1 + args.brightness, generator=gen)
    con = torch.empty(b, 1, 1, 1).uniform_(1 - args.contrast, 1 + args.contrast, generator=gen)
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    x = ((x - mean) * con + mean) * gain
    if args.zoom > 0 or args.shift_px > 0:
        inv = 1.0 / torch.empty(b).uniform_(1.0, 1.0 + args.zoom, generator=gen)  # crop side / image side
        room = 1.0 - inv  # normalised coordinates span 2: the crop's centre may move by 1 - 1/s
        theta = torch.zeros(b, 2, 3)
        theta[:, 0, 0], theta[:, 1, 1] = inv, inv
        for k, n in ((0, w), (1, h)):
            move = room + 2.0 * args.shift_px / n
            theta[:, k, 2] = (torch.rand(b, generator=gen) * 2 - 1) * move
        grid = F.affine_grid(theta, list(x.shape), align_corners=False)
        x = F.grid_sample(x, grid, mode="bilinear", padding_mode="border", align_corners=False)
    return x.clamp(0.0, 1.0)


def balanced_sampler(cells: np.ndarray, rng: np.random.Generator):
    """A function batch_size -> frame indices, each known cell equally likely, frames uniform within it."""
    counts = np.bincount(cells)
    p = 1.0 / counts[cells]
    p /= p.sum()
    return lambda n: rng.choice(len(cells), size=n, p=p)


# --- fitting ---------------------------------------------------------------------------------
def _backbone(args: Args) -> tuple[VGG16Features, str]:
    if args.init == "shipped":
        ext = load_default_features()
        net = VGG16Features.from_state_dict(ext.net.state_dict(), source="shipped features")
        return net, f"{ext.name} sha256 {ext.sha256[:16]}"
    if args.init == "random":
        return VGG16Features(args.widths), "random (torchvision VGG init)"
    raise ConfigError(f"Args.init {args.init!r} is unknown: choose 'shipped' or 'random'")


def fit(args: Args, x_train: np.ndarray, cells: np.ndarray, n_cells: int) -> tuple[PlaceNet, dict[str, Any]]:
    """Train a PlaceNet on (N, h, w, 3) uint8 images at the input size with cell labels; returns it and stats."""
    torch.manual_seed(args.seed)
    before = torch.get_num_threads()
    torch.set_num_threads(args.threads)
    backbone, init = _backbone(args)
    net = PlaceNet(backbone, n_cells, args.hidden, args.dropout, args.frozen_blocks)
    net.to(memory_format=torch.channels_last)
    rng = np.random.default_rng([args.seed, 11])
    gen = torch.Generator().manual_seed(args.seed + 1)
    sample = balanced_sampler(cells, rng)
    head = list(net.head.parameters())
    body = [p for p in net.backbone.parameters() if p.requires_grad]
    opt = torch.optim.AdamW([{"params": head, "lr": args.lr}, {"params": body, "lr": args.backbone_lr}],
                            weight_decay=args.weight_decay)
    warm = max(1, args.steps // 20)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda k: min(1.0, (k + 1) / warm) * 0.5 * (1 + math.cos(math.pi * min(1.0, k / args.steps))))
    y_all = torch.from_numpy(cells.astype(np.int64))
    t0, losses, accs, stopped, step = time.perf_counter(), [], [], False, 0
    net.train()
    with progress_bar(args.show_progress) as bar:
        task = bar.add_task(f"place classifier {args.input_size[0]}x{args.input_size[1]}", total=args.steps)
        for step in range(1, args.steps + 1):
            idx = sample(args.batch_size)
            x = normalise(augment(to_tensor(x_train[idx]), args, gen)).contiguous(memory_format=torch.channels_last)
            logits = net(x)
            loss = F.cross_entropy(logits, y_all[idx], label_smoothing=args.label_smoothing)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            losses.append(float(loss.detach()))
            accs.append(float((logits.argmax(1) == y_all[idx]).float().mean()))
            bar.update(task, completed=step, description=f"place classifier loss {np.mean(losses[-20:]):.3f} "
                                                         f"acc {np.mean(accs[-20:]):.2f}")
            if time.perf_counter() - t0 > 60.0 * args.max_minutes:
                stopped = True
                break
    net.eval()
    torch.set_num_threads(before)
    if stopped:
        print(f"WARNING: place-classifier training stopped by max_minutes={args.max_minutes} at step "
              f"{step}/{args.steps}; the run is not reproducible step for step")
    tail = max(1, min(50, len(losses) // 5))
    return net, {"init": init, "steps": step, "planned_steps": args.steps, "stopped_by_time_budget": stopped,
                 "seconds": round(time.perf_counter() - t0, 1), "first_loss": round(losses[0], 4),
                 "final_loss": round(float(np.mean(losses[-tail:])), 4),
                 "final_batch_accuracy": round(float(np.mean(accs[-tail:])), 4)}


# --- evaluation ------------------------------------------------------------------------------
def evaluate(clf: PlaceClassifier, images: np.ndarray, poses: np.ndarray, border_m: float = 3.0) -> dict[str, Any]:
    """Held-out figures: top-1; top-1 within `border_m` of a cell border and elsewhere; per cell;
    position error (m) of the predicted cell's table entry vs the frame's pose; frames whose cell
    had no training images (they count as wrong)."""
    cells = clf.grid.cell_of(poses[:, :2])
    pred, probs = clf.batch(list(images))
    ok = pred == cells
    near = distance_to_border(clf.grid, poses[:, :2]) < border_m
    err = np.linalg.norm(clf.table[pred, :2] - poses[:, :2], axis=1)
    cell_err = np.linalg.norm(clf.table[np.where(cells >= 0, cells, 0), :2] - poses[:, :2], axis=1)
    per_cell = {str(c): {"n": int((cells == c).sum()), "top1": round(float(ok[cells == c].mean()), 4)}
                for c in np.unique(cells[cells >= 0])}

    def rate(mask: np.ndarray) -> float | None:
        return round(float(ok[mask].mean()), 4) if mask.any() else None

    return {"n": int(len(cells)), "top1": rate(np.ones_like(ok)), "border_m": border_m,
            "top1_near_border": rate(near), "n_near_border": int(near.sum()),
            "top1_elsewhere": rate(~near), "n_elsewhere": int((~near).sum()),
            "n_untrained_cell": int((~np.isfinite(clf.table[np.where(cells >= 0, cells, 0), 0]) | (cells < 0)).sum()),
            "position_error_m": {"median": round(float(np.median(err)), 2), "p90": round(float(np.percentile(err, 90)), 2)},
            "position_error_m_true_cell": {"median": round(float(np.nanmedian(cell_err)), 2),
                                           "p90": round(float(np.nanpercentile(cell_err, 90)), 2)},
            "mean_top1_prob": round(float(probs.max(axis=1).mean()), 4), "per_cell": per_cell}


def call_ms(clf: PlaceClassifier, repeats: int = 30) -> float:
    """Median ms of one `clf(image)` call (resize + normalise + network + softmax), 1 torch thread."""
    img = np.random.default_rng(0).integers(0, 256, size=(clf.image_size[1], clf.image_size[0], 3), dtype=np.uint8)
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    ts = []
    for k in range(repeats + 3):
        t0 = time.perf_counter()
        clf(img)
        if k >= 3:
            ts.append(1000 * (time.perf_counter() - t0))
    torch.set_num_threads(before)
    return round(float(np.median(ts)), 2)


# --- the command -----------------------------------------------------------------------------
def train(args: Args, train_images: np.ndarray, train_poses: np.ndarray, heldout_images: np.ndarray,
          heldout_poses: np.ndarray, grid: CellGrid, workspace: str, *, command: str = "",
          data: dict[str, Any] | None = None) -> dict[str, Any]:
    """Train on the training drives' frames (camera images (N, H, W, 3) uint8, base poses (N, 3) x, y
    m, yaw rad), evaluate on the held-out drive's, and (args.out not None) write place_classifier.pt
    and the manifest's "place_classifier" key. `command` and `data` (what was recorded) go into the
    manifest. Returns the figures (the manifest entry)."""
    t_start = time.perf_counter()
    train_images, heldout_images = np.asarray(train_images), np.asarray(heldout_images)
    train_poses, heldout_poses = np.asarray(train_poses, float), np.asarray(heldout_poses, float)
    _check(train_images, train_poses, "train")
    _check(heldout_images, heldout_poses, "heldout")
    if heldout_images.shape[1:] != train_images.shape[1:]:
        raise ConfigError(f"field 'heldout_images': {heldout_images.shape[1:]} frames, but the training frames are "
                          f"{train_images.shape[1:]}: record both with the same camera")
    image_size = (int(train_images.shape[2]), int(train_images.shape[1]))
    cells = labels(grid, train_poses, "train_poses")
    labels(grid, heldout_poses, "heldout_poses")
    table = cell_positions(train_poses, cells, grid.n_cells)

    results: list[dict[str, Any]] = []
    best: PlaceClassifier | None = None
    runs = [args] + [replace(args, input_size=tuple(s), steps=args.compare_steps) for s in args.compare_sizes
                     if tuple(s) != tuple(args.input_size)]
    for run_args in runs:
        x = shrink(train_images, run_args.input_size)
        net, stats = fit(run_args, x, cells, grid.n_cells)
        clf = PlaceClassifier(net, grid, workspace, table, run_args.input_size, image_size)
        held = evaluate(clf, heldout_images, heldout_poses, args.border_m)
        results.append({"input_size": list(run_args.input_size), "steps": stats["steps"],
                        "train_seconds": stats["seconds"], "held_out_top1": held["top1"],
                        "top1_near_border": held["top1_near_border"], "top1_elsewhere": held["top1_elsewhere"],
                        "call_ms_1_thread": call_ms(clf)})
        print(f"input {run_args.input_size[0]}x{run_args.input_size[1]}: held-out top-1 {held['top1']} "
              f"(near border {held['top1_near_border']}, elsewhere {held['top1_elsewhere']}), "
              f"{results[-1]['call_ms_1_thread']} ms per call (1 thread), {stats['seconds']} s training")
        if best is None:
            best, best_stats, best_held = clf, stats, held
    assert best is not None
    train_counts = np.bincount(cells, minlength=grid.n_cells)
    entry: dict[str, Any] = {
        "name": NAME, "file": FILE, "command": command, "seed": args.seed, "workspace": workspace,
        "grid": grid.as_dict(), "input_size": list(args.input_size), "image_size": list(image_size),
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(args).items()},
        "train": {**best_stats, "frames": int(len(train_images)), "cells_with_frames": int((train_counts > 0).sum()),
                  "frames_per_cell": train_counts.tolist()},
        "data": data or {},
        "held_out": {**best_held, "protocol": "frames of a separate drive (another pass / lateral offset / seed, "
                     "not a split of the training drives), labelled by the cell of the base pose; near border: within "
                     f"{args.border_m} m of a line between two cells"},
        "input_size_tradeoff": results,
        "call_ms_1_thread": results[0]["call_ms_1_thread"],
        "torch": torch.__version__,
    }
    best.info = {"train_seconds": best_stats["seconds"], "held_out_top1": best_held["top1"]}
    if args.out is not None:
        path = best.save(Path(args.out) / FILE)
        entry.update(sha256=file_sha256(path), size_bytes=path.stat().st_size)
        entry["total_seconds"] = round(time.perf_counter() - t_start, 1)
        entry["date"] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        write_manifest_entry(Path(args.out), entry)
    else:
        entry["total_seconds"] = round(time.perf_counter() - t_start, 1)
    entry["classifier"] = best
    return entry


def write_manifest_entry(weights_dir: Path, entry: dict[str, Any]) -> Path:
    """Set the manifest's "place_classifier" key to `entry`, re-reading the file just before and
    leaving every other key as it is (other trainers own them); atomic."""
    return write_manifest_key(weights_dir, NAME, {k: v for k, v in entry.items() if k != "classifier"})
