"""Train the shipped place-recognition features on rendered rooms (`tnr train features`).

No pretrained weights can be downloaded here (FINDINGS.md), so the VGG16-style network of
SSM-Nav Sec. III-A is trained in-project, self-supervised by ground-truth place:
  - data: `scenes.rooms.random_room(seed)` rooms; views along each room's route with lateral and
    yaw jitter; per view a second render from the same spot turned by a known yaw, under other
    lighting (bright: intensities x0.3-1.5, some lights off, colour tint; dark: one light source
    left; very dark: the robot's torch), through the navigation camera's auto exposure and noise,
    then exposure / gamma / noise augmentation on the tensors;
  - (a) stage I: a supervised-contrastive InfoNCE on the global descriptors (positives: the same
    place, i.e. within 0.5 m and 20 deg, under any lighting; negatives: the other places of the batch,
    many from the same room);
  - (b) stage II: a dense InfoNCE over conv4_2 locations: a turn by dyaw moves content by
    fx * tan(dyaw) px (exactly: u' = fx tan(atan(u / fx) + dyaw)), so location i of one view must
    match the (bilinearly weighted) shifted location of the other.
At the end it measures held-out recall@1 on rooms never trained on (database under the built
lighting, queries dimmed to 0.4) for the trained and the untrained network, and writes the
weights and models/weights/manifest.json. The views are rendered by `sim.training_views` (the
command lives there) and arrive here as arrays (`models.training_views.Views`, `HeldOut`); the
held-out evaluation and the speed benchmark are `models.feature_eval`.
"""
from __future__ import annotations

import argparse
import datetime
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from models.feature_eval import extractor_call_ms, held_out_eval
from models.features import (
    DEFAULT_NAME,
    MANIFEST,
    NETWORK_STRIDE,
    WEIGHTS_DIR,
    FeatureExtractor,
    file_sha256,
    global_descriptor,
    normalise,
    to_tensor,
)
from models.training_views import HeldOut, Views, fx_px
from models.vgg import VGG16Features

Progress = Callable[[int, int, str], None]
"""Told (steps done, steps planned, a one-line status) after each training step."""


@dataclass(frozen=True)
class Args:
    """Hyperparameters of one training run; the defaults make the shipped weights."""

    rooms: int = 48
    """Training rooms (`scenes.rooms` seeds TRAIN_SEEDS[0 .. rooms-1], offset by `seed * rooms`)."""
    views_per_room: int = 56
    """Places sampled along each room's route; each gives two renders (other yaw, other lighting)."""
    epochs: int = 5
    """Passes over all places."""
    seed: int = 0
    """Seeds the room offsets, the view sampling, the initial weights, batching and augmentation."""
    out: Path = WEIGHTS_DIR
    """Folder for vgg16_tnr.pt and manifest.json."""
    widths: tuple[int, ...] = (16, 32, 64, 128, 128)
    """Channels of VGG16's five blocks (torchvision: 64, 128, 256, 512, 512). Chosen by `benchmark`:
    about 4-6 ms per 160x120 image with 2 threads (6-7 ms with 1), against 11-18 ms for
    (32, 64, 128, 256, 256); the navigator's whole decision has ~15 ms."""
    input_size: tuple[int, int] = (160, 120)
    """Network input (width, height) px; camera images are area-resized to it. 224x168 gives a finer
    conv4_2 (28x21, 11.4 px per column of a 320 px camera instead of 16) at ~1.5-2x the cost and
    ~4x the stage-II matching cost; sub-cell refinement already reaches ~1.4 px median at 160x120."""
    pooling: str = "grid2x2"
    """Global pooling of conv5_2 (models.features.global_descriptor). Chosen by held-out recall@1 of
    two otherwise equal runs (32 rooms x 64 views, 5 epochs): trained with grid2x2 0.984 dimmed /
    0.927 hard, with gem 0.986 / 0.906; the hard queries (0.5 m, 10 deg, random light) decide."""
    batch_rooms: int = 4
    batch_places: int = 4
    """A batch holds batch_places places from each of batch_rooms rooms (hard same-room negatives)."""
    lr: float = 1e-3
    tau_global: float = 0.1
    tau_dense: float = 0.07
    dense_weight: float = 1.0
    max_dyaw_deg: float = 12.0
    """Yaw between the two renders of a place: shifts of up to ~4 conv4_2 columns at 160 px."""
    lateral_m: float = 0.3
    yaw_jitter_deg: float = 6.0
    eval_rooms: int = 8
    eval_spacing_m: float = 0.5
    max_train_minutes: float = 9.0
    """Safety stop of the training loop (a stopped run is flagged in the manifest, not reproducible)."""
    bench: bool = False
    """Only print the speed benchmark and exit."""


def augment(x: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    """Per image: exposure x0.6-1.5, gamma 0.78-1.28, Gaussian noise sigma 0-0.02 (images in [0, 1])."""
    b = x.shape[0]
    gain = torch.exp(torch.empty(b, 1, 1, 1).uniform_(math.log(0.6), math.log(1.5), generator=gen))
    gamma = torch.exp(torch.empty(b, 1, 1, 1).uniform_(-0.25, 0.25, generator=gen))
    sigma = torch.empty(b, 1, 1, 1).uniform_(0.0, 0.02, generator=gen)
    noise = torch.randn(x.shape, generator=gen) * sigma
    return ((x * gain).clamp(0.0, 1.0).pow(gamma) + noise).clamp(0.0, 1.0)


# --- losses ----------------------------------------------------------------------------------
def place_masks(xy: np.ndarray, yaw: np.ndarray, room: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """(positive, ignored) masks over all pairs of views: positive = same room, within 0.5 m and
    20 deg; ignored = the view itself and near misses (within 1.5 m and 45 deg) that are neither."""
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    dyaw = np.abs((yaw[:, None] - yaw[None] + np.pi) % (2 * np.pi) - np.pi)
    same = room[:, None] == room[None]
    pos = same & (d < 0.5) & (dyaw < math.radians(20.0))
    near = same & (d < 1.5) & (dyaw < math.radians(45.0))
    np.fill_diagonal(pos, False)
    ignore = near & ~pos
    np.fill_diagonal(ignore, True)
    return torch.from_numpy(pos), torch.from_numpy(ignore)


def global_loss(g: torch.Tensor, pos: torch.Tensor, ignore: torch.Tensor, tau: float) -> torch.Tensor:
    """Supervised-contrastive InfoNCE (Khosla et al. 2020) on L2-normalised descriptors (B, D)."""
    logits = (g @ g.T) / tau
    logits = logits.masked_fill(ignore, float("-inf"))
    log_p = logits - torch.logsumexp(logits, dim=1, keepdim=True)
    n_pos = pos.sum(1)
    has = n_pos > 0
    per_anchor = -(log_p.masked_fill(~pos, 0.0)).sum(1)[has] / n_pos[has]
    return per_anchor.mean()


def shift_targets(dyaw: float, h: int, w: int, input_size: tuple[int, int], fovy: float) -> np.ndarray:
    """(h*w, h*w) bilinear target weights: row i = where conv4_2 location i of a view appears in the
    same view turned left by dyaw (rad) by a camera of vertical field of view `fovy` (rad); all-zero
    rows for locations that leave the image."""
    wi, hi = input_size
    f = fx_px(hi, fovy)
    col, row = np.meshgrid(np.arange(w), np.arange(h))
    u = (col + 0.5) * NETWORK_STRIDE - wi / 2.0  # px right of the optical axis
    v = (row + 0.5) * NETWORK_STRIDE - hi / 2.0  # px below it
    theta = np.arctan(u / f)
    u2 = f * np.tan(theta + dyaw)  # a left turn moves content right
    v2 = v * np.cos(theta) / np.cos(theta + dyaw)
    c2 = (u2 + wi / 2.0) / NETWORK_STRIDE - 0.5
    r2 = (v2 + hi / 2.0) / NETWORK_STRIDE - 0.5
    T = np.zeros((h * w, h * w), np.float32)
    c0, r0 = np.floor(c2).astype(int), np.floor(r2).astype(int)
    fc, fr = c2 - c0, r2 - r0
    valid = (c2 >= 0) & (c2 <= w - 1) & (r2 >= 0) & (r2 <= h - 1)
    for dc, dr, wt in ((0, 0, (1 - fc) * (1 - fr)), (1, 0, fc * (1 - fr)), (0, 1, (1 - fc) * fr), (1, 1, fc * fr)):
        cc, rr = np.clip(c0 + dc, 0, w - 1), np.clip(r0 + dr, 0, h - 1)
        idx = (rr * w + cc).ravel()
        np.add.at(T, (np.arange(h * w), idx), (wt * valid).ravel())
    return T


def dense_loss(fa: torch.Tensor, fb: torch.Tensor, targets: torch.Tensor, tau: float) -> torch.Tensor:
    """Dense InfoNCE: each conv4_2 location of a (B, C, h, w) must pick its shifted counterpart in b
    (soft bilinear targets (B, hw, hw)); rows without a counterpart are skipped."""
    qa = F.normalize(fa.flatten(2), dim=1)  # (B, C, hw)
    qb = F.normalize(fb.flatten(2), dim=1)
    logits = torch.einsum("bci,bcj->bij", qa, qb) / tau
    log_p = torch.log_softmax(logits, dim=2)
    valid = targets.sum(2) > 0.5
    return -(targets * log_p).sum(2)[valid].mean()


# --- manifest --------------------------------------------------------------------------------
OTHER_SECTIONS = ("deepvo", "place_classifier")
"""Keys of manifest.json that other networks' training writes: kept when the features' part is rewritten."""

def _portable(path: Path) -> str:
    """`path` relative to the repository root when it lies inside it (manifests travel between machines)."""
    root = WEIGHTS_DIR.parent.parent
    try:
        return str(Path(path).resolve().relative_to(root))
    except ValueError:
        return str(path)


# --- training --------------------------------------------------------------------------------
def batches(views: Views, args: Args, rng: np.random.Generator) -> list[np.ndarray]:
    """One epoch: each room's places in random chunks of batch_places, batch_rooms chunks a batch."""
    chunks = []
    for r in np.unique(views.room):
        idx = rng.permutation(np.flatnonzero(views.room == r))
        chunks += [idx[i:i + args.batch_places] for i in range(0, len(idx), args.batch_places)]
    order = rng.permutation(len(chunks))
    return [np.concatenate([chunks[j] for j in order[i:i + args.batch_rooms]])
            for i in range(0, len(order), args.batch_rooms)]


def train(net: VGG16Features, views: Views, args: Args, progress: Progress | None = None) -> dict:
    """Train in place; returns loss statistics. Seeded: batches from a numpy Generator, augmentation
    from a torch Generator, both from args.seed. `progress` hears of every step."""
    rng = np.random.default_rng([args.seed, 7])
    gen = torch.Generator().manual_seed(args.seed)
    net.train().to(memory_format=torch.channels_last)
    params = [p for p in net.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=args.lr, weight_decay=1e-4)
    per_epoch = math.ceil(len(views.room) / (args.batch_rooms * args.batch_places))
    total = per_epoch * args.epochs
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=args.lr, total_steps=total, pct_start=0.1)
    t0, step, stopped = time.perf_counter(), 0, False
    hist: list[tuple[float, float]] = []
    with torch.no_grad():
        probe = net(torch.zeros(1, 3, args.input_size[1], args.input_size[0]))[0]
    h, w = probe.shape[2:]
    fovy = views.camera.fovy
    for epoch in range(args.epochs):
        for idx in batches(views, args, rng):
            x = torch.cat([to_tensor(views.a[idx]), to_tensor(views.b[idx])])
            x = normalise(augment(x, gen)).contiguous(memory_format=torch.channels_last)
            c4, c5 = net(x)
            n = len(idx)
            g = global_descriptor(c5, args.pooling)
            pos, ignore = place_masks(np.concatenate([views.xy[idx]] * 2),
                                      np.concatenate([views.yaw[idx], views.yaw[idx] + views.dyaw[idx]]),
                                      np.concatenate([views.room[idx]] * 2))
            lg = global_loss(g, pos, ignore, args.tau_global)
            t_ab = torch.from_numpy(np.stack([shift_targets(views.dyaw[i], h, w, args.input_size, fovy)
                                              for i in idx]))
            t_ba = torch.from_numpy(np.stack([shift_targets(-views.dyaw[i], h, w, args.input_size, fovy)
                                              for i in idx]))
            ld = 0.5 * (dense_loss(c4[:n], c4[n:], t_ab, args.tau_dense) + dense_loss(c4[n:], c4[:n], t_ba, args.tau_dense))
            loss = lg + args.dense_weight * ld
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            step += 1
            hist.append((float(lg.detach()), float(ld.detach())))
            if progress is not None:
                progress(step, total, f"train e{epoch + 1} global {lg:.3f} dense {ld:.3f}")
            if time.perf_counter() - t0 > 60.0 * args.max_train_minutes:
                stopped = True
                break
        if stopped:
            print(f"WARNING: training stopped by max_train_minutes={args.max_train_minutes} at step {step}/{total}; "
                  "this run is not reproducible step for step")
            break
    net.eval()
    tail = np.asarray(hist[-max(1, per_epoch):])
    return {"steps": step, "planned_steps": total, "stopped_by_time_budget": stopped,
            "seconds": round(time.perf_counter() - t0, 1), "final_global_loss": round(float(tail[:, 0].mean()), 4),
            "final_dense_loss": round(float(tail[:, 1].mean()), 4),
            "first_global_loss": round(float(hist[0][0]), 4), "first_dense_loss": round(float(hist[0][1]), 4)}


def parse(argv: list[str] | None) -> Args:
    """`Args` from the command line of `tnr train features` (unknown options are an error)."""
    d = Args()
    p = argparse.ArgumentParser(prog="tnr train features", description=__doc__.splitlines()[0])
    p.add_argument("--rooms", type=int, default=d.rooms)
    p.add_argument("--views-per-room", type=int, default=d.views_per_room)
    p.add_argument("--epochs", type=int, default=d.epochs)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--out", type=Path, default=d.out)
    p.add_argument("--widths", type=lambda s: tuple(int(v) for v in s.split(",")), default=d.widths,
                   help="five comma-separated block widths, e.g. 16,32,64,128,128")
    p.add_argument("--input-size", type=lambda s: tuple(int(v) for v in s.lower().split("x")), default=d.input_size,
                   help="network input WIDTHxHEIGHT, e.g. 160x120")
    p.add_argument("--pooling", default=d.pooling)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--eval-rooms", type=int, default=d.eval_rooms)
    p.add_argument("--max-train-minutes", type=float, default=d.max_train_minutes)
    p.add_argument("--bench", action="store_true", help="only print the speed benchmark")
    a = p.parse_args(argv)
    return Args(rooms=a.rooms, views_per_room=a.views_per_room, epochs=a.epochs, seed=a.seed, out=a.out,
                widths=a.widths, input_size=a.input_size, pooling=a.pooling, lr=a.lr, eval_rooms=a.eval_rooms,
                max_train_minutes=a.max_train_minutes, bench=a.bench)


POOLINGS = ("grid2x2", "gem", "avg", "max", "grid2x3", "grid1x3")


def run(args: Args, views: Views, held_out: HeldOut, *, bench: list[dict], camera: dict[str, Any],
        render_seconds: float, command: str, t_start: float, progress: Progress | None = None) -> dict:
    """Train a fresh network (torch seeded by args.seed) on `views`, evaluate it and the untrained one
    on `held_out`, and write `args.out`/vgg16_tnr.pt and its manifest (naming `command`, `camera`
    (the renders' camera settings), the speed `bench`mark and the timings). Returns the manifest."""
    torch.manual_seed(args.seed)
    net = VGG16Features(args.widths)
    untrained = held_out_eval(net, held_out, args.input_size, POOLINGS)
    print(f"rendered {len(views.room)} places x 2 in {render_seconds:.0f} s; untrained: {untrained}")
    stats = train(net, views, args, progress)
    trained = held_out_eval(net, held_out, args.input_size, POOLINGS)
    print(f"held-out recall@1 (queries dimmed to 0.4): trained {trained['recall_at_1'][args.pooling]:.3f}, "
          f"untrained {untrained['recall_at_1'][args.pooling]:.3f} ({args.pooling}); stage-II offset error "
          f"trained {trained['stage2_offset_error_px']}, untrained {untrained['stage2_offset_error_px']}")
    print(f"all poolings, trained: {trained['recall_at_1']}; hard queries: trained {trained['recall_at_1_hard']}, "
          f"untrained {untrained['recall_at_1_hard']}")
    print(f"dark / very-dark queries: trained {trained['recall_at_1_dark']:.3f} / {trained['recall_at_1_very_dark']:.3f}, "
          f"untrained {untrained['recall_at_1_dark']:.3f} / {untrained['recall_at_1_very_dark']:.3f}")

    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"{DEFAULT_NAME}.pt"
    sd = {k: v.detach().contiguous().clone() for k, v in net.state_dict().items()}
    torch.save(sd, path)
    ext = FeatureExtractor(VGG16Features.from_state_dict(sd), args.input_size, args.pooling)
    call_ms = extractor_call_ms(ext)
    print(f"FeatureExtractor call (resize + normalise + network + pooling), ms per image: {call_ms}")
    manifest = {
        "name": DEFAULT_NAME, "file": path.name, "sha256": file_sha256(path), "size_bytes": path.stat().st_size,
        "command": command,
        "seed": args.seed, "widths": list(args.widths), "input_size": list(args.input_size), "pooling": args.pooling,
        "normalisation": "imagenet", "descriptor_dim": ext.descriptor_dim, "spatial_shape": list(ext.spatial_shape),
        "stride_px_at_320": ext.stride, "camera": camera,
        "args": {k: (_portable(v) if isinstance(v, Path) else v) for k, v in asdict(args).items()},
        "extractor_call_ms": call_ms,
        "train_rooms": [views.seeds[0], views.seeds[-1]] if views.seeds else [],
        "train": {**stats, "render_seconds": round(render_seconds, 1), "places": len(views.room)},
        "held_out": {"seeds": list(held_out.seeds), "protocol": held_out.protocol + " Correct if the "
                     "top-1 database view is within 0.5 m of the query; stage II: database view vs the same view turned "
                     "by U(-8, 8) deg about the camera, dimmed, offset error in 320 px camera pixels",
                     "recall_at_1": trained["recall_at_1"][args.pooling],
                     "recall_at_1_untrained": untrained["recall_at_1"][args.pooling],
                     "stage2_offset_error_px": trained["stage2_offset_error_px"],
                     "stage2_offset_error_px_untrained": untrained["stage2_offset_error_px"],
                     "recall_at_1_hard": trained["recall_at_1_hard"][args.pooling],
                     "recall_at_1_hard_untrained": untrained["recall_at_1_hard"][args.pooling],
                     "by_pooling_trained": trained["recall_at_1"], "by_pooling_untrained": untrained["recall_at_1"],
                     "by_pooling_hard_trained": trained["recall_at_1_hard"],
                     "by_pooling_hard_untrained": untrained["recall_at_1_hard"],
                     **{f"recall_at_1_{k}{tag}": r[f"recall_at_1_{k}"] for k in ("dark", "very_dark")
                        for tag, r in (("", trained), ("_untrained", untrained))}},
        "benchmark": bench,
        "options": {"160x120": "conv4_2 20x15 (stride 8 of the input = 16 px of a 320 px camera), conv5_2 10x7",
                    "224x168": "conv4_2 28x21 (11.4 px of a 320 px camera), conv5_2 14x10; ~2x the cost"},
        "torch": torch.__version__, "total_seconds": round(time.perf_counter() - t_start, 1),
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
    previous = args.out / MANIFEST
    if previous.is_file():  # the other networks' sections (deepvo, place_classifier) stay as they were
        old = json.loads(previous.read_text())
        manifest.update({k: old[k] for k in OTHER_SECTIONS if k in old})
    previous.write_text(json.dumps(manifest, indent=2) + "\n")
    print(f"wrote {path} ({manifest['size_bytes'] / 1e6:.1f} MB) and {args.out / MANIFEST} in "
          f"{manifest['total_seconds']:.0f} s")
    return manifest


if __name__ == "__main__":
    print("the training views are rendered in sim/: run `tnr train features [options]`", file=sys.stderr)
    sys.exit(2)
