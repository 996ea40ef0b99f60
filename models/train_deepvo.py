"""Train DeepVO (models/deepvo.py) on recorded drives (`tnr train deepvo`).

Data arrive as arrays: per drive, frames (N, H, W, 3) uint8 and ground-truth base poses (N, 3)
(x m, y m, yaw rad, world frame); the labels are the increments of each frame in the previous
frame's robot frame (models/vo_metrics.increments). The lead's command records the training
routes with sim.recorder and calls `train(args, train_drives, heldout_drives)`.

Recipe (DeepVO, Wang et al. 2017; DSL Sec. II-A):
  - sub-sequences of `seq_len` frame pairs with random starts, `batch` of them a step, the LSTM
    starting from zero state at each sub-sequence's first pair;
  - loss DSL eq. (3) with alpha = 100 on the increments, plus the same loss on the poses of the
    sub-sequence's frames relative to its first frame, obtained by composing the predicted
    increments (`compose_weight`; the labels-in-the-first-frame trick that DeepVO's public ports
    found helpful; it penalises the drift the diagnoser sees, not only the per-frame error);
  - augmentation that uses no test-domain appearance: a horizontal flip of the whole sub-sequence
    with mirrored labels (dy, dyaw negated; valid because the camera sits on the robot's centre
    line), and a brightness gain shared by the sub-sequence's frames (+-`brightness`, log-uniform);
  - AdamW, warm-up then cosine learning rate (`fit`); seeded: initial weights by
    torch.manual_seed(seed), sub-sequence starts from a numpy Generator, augmentation from a torch
    Generator; bounded by `max_minutes` (a run re-planned or stopped by it is flagged);
  - afterwards BatchNorm statistics are recomputed over un-augmented training batches, the
    weights rounded to float16 (the file's precision), and the metric scale of the step fitted on
    the training drives (`calibrate_scale`), all before the held-out evaluation.
Held-out figures (`evaluate`, vo_metrics segment errors): t_rel over 50 m segments of the network and of
the constant-velocity prior (the mean training increment applied every frame).
"""
from __future__ import annotations

import datetime
import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from models import vo_metrics
from models.deepvo import (
    DEFAULT_NAME,
    MANIFEST_KEY,
    WEIGHTS_DIR,
    DeepVO,
    DeepVOConfig,
    DeepVONet,
    compose_torch,
    deepvo_loss,
    file_sha256,
    predict_increments,
    round_to_storage,
    resize_frames,
    save_weights,
    stack_pairs,
    to_input,
)
from models.features import write_manifest_key
from nav.progress import progress_bar
from nav.errors import ConfigError

Drive = tuple[np.ndarray, np.ndarray]
"""One recorded drive: frames (N, H, W, 3) uint8 and ground-truth poses (N, 3) (x, y, yaw)."""


@dataclass(frozen=True)
class Args:
    """Hyperparameters of one DeepVO training run; the defaults make the shipped weights."""

    seed: int = 0
    """Seeds the initial weights, the sub-sequence starts and the augmentation."""
    steps: int = 3000
    """Planned optimiser steps (the learning-rate schedule spans them; 17-20 min on 1 thread here)."""
    max_minutes: float = 33.0
    """Safety stop of the training loop (wall clock); a stopped run is flagged and not reproducible."""
    batch: int = 8
    """Sub-sequences per step."""
    seq_len: int = 6
    """Frame pairs per sub-sequence (DeepVO's ports: 5-7 at 10 Hz on KITTI; ours span 6 x ~0.25 m = 1.5 m)."""
    lr: float = 5e-4
    """Peak learning rate (AdamW; warm-up over 10 % of the steps, then cosine to zero)."""
    weight_decay: float = 1e-4
    """AdamW weight decay."""
    alpha: float = 100.0
    """DSL eq. (3): weight of the squared yaw error (rad^2) against the squared position error (m^2)."""
    compose_weight: float = 1.0
    """Weight of eq. (3) on the poses relative to the sub-sequence's first frame (0: increments only)."""
    flip: bool = True
    """Mirror half the sub-sequences left-right, labels (dx, -dy, -dyaw)."""
    strides: tuple[int, ...] = (1,)
    """Frame strides a sub-sequence is drawn at (uniformly per sub-sequence): stride k pairs frames
    k apart, so the steps are k times longer, as at 1/k of the frame rate or k times the speed.
    (1,): the recorded rate only. Several strides make the step length vary, meant to make the
    network measure it instead of learning the mean step (with (1,) it did not: held-out dx RMSE
    0.0232 m against the constant prior's 0.0228 m). Measured, (1, 2): worse (held-out t_rel 38.2 %,
    dx RMSE 0.115 m: it learned the mixture's mean step); manifest "rejected_runs"."""
    brightness: float = 0.2
    """Brightness gain per sub-sequence, exp(U(-b, b)) (0: off)."""
    input_size: tuple[int, int] = DeepVOConfig.input_size
    """Network input (width, height) px; camera frames are area-resized to it."""
    widths: tuple[int, ...] = DeepVOConfig.widths
    """FlowNetS's nine conv widths (see DeepVOConfig)."""
    hidden: int = 128
    """LSTM units per layer."""
    lstm_layers: int = 2
    """Stacked LSTM layers."""
    dropout: float = 0.2
    """Dropout on the encoding and between the LSTM layers."""
    reset_every: int | None = 6
    """LSTM reset period (pairs) of the shipped DeepVO wrapper and of the held-out evaluation: =
    seq_len, the LSTM never runs longer than it was trained on (district, first run: held-out t_rel
    9.9 % against 12.3 % carrying the state over the drive, None). The other mode is reported too."""
    segment_m: float = 50.0
    """Segment length (m) of the held-out relative translation error."""
    threads: int = 1
    """torch CPU threads while training. On the shared 2-core machines 2 threads were 3-5x slower
    than 1 (13.7 vs 2.5 ms a pair): oversubscribed cores punish torch's thread barrier."""
    calibrate_scale: bool = True
    """After training and the BatchNorm recalibration, fit the gain of the dx output on the training
    drives in eval mode (`calibrate_scale`) and store it in the weights (`DeepVOConfig.output_gain`).
    Measured (district, the speed-drift drives, 3000 steps, seed 0): with BatchNorm's recomputed
    population statistics the network's steps came out ~10 % short on its own training drives
    (dx bias -0.025 m; -0.004 m with the statistics of 48-pair batches, as in training), so its
    held-out t_rel was 12.6 %; the gain fitted on the training drives (1.11) gave 4.7 %."""
    recalibrate_batches: int = 60
    """After training, BatchNorm running statistics are recomputed (plain average) over this many
    training batches without augmentation: the running averages of the last ~10 batches of 8
    sub-sequences each are too noisy for eval mode."""
    out: Path | None = WEIGHTS_DIR
    """Folder for deepvo.pt and the "deepvo" section of manifest.json; None writes nothing."""
    workspace: str = ""
    """Where the training drives come from (e.g. "district"), stored in the weights."""
    image_size: tuple[int, int] | None = None
    """Camera frame size (width, height) px the shipped wrapper accepts; None: the drives' frame size."""
    rate_hz: float | None = None
    """Frame rate of the drives (stored: the wrapper must be fed at it)."""
    command: str = "tnr train deepvo"
    """The command line recorded in the manifest."""
    data: str = ""
    """A description of the drives recorded in the manifest (routes, speeds, offsets)."""
    progress: bool = True
    """Show a rich progress bar."""

    def __post_init__(self) -> None:
        if not self.strides or min(self.strides) < 1:
            raise ConfigError(f"deepvo field 'strides' = {self.strides!r}: give frame strides >= 1, e.g. 1,2")


# --- data ------------------------------------------------------------------------------------
@dataclass
class _Prepared:
    frames: list[np.ndarray]  # per drive (N, h, w, 3) uint8 at the network input size
    labels: list[np.ndarray]  # per drive (N-1, 3) float32 increments
    poses: list[np.ndarray]   # per drive (N, 3) float64


def prepare(drives: Sequence[Drive], input_size: tuple[int, int], name: str = "drive") -> _Prepared:
    """Resize frames to the network input and compute the increment labels; checks shapes."""
    frames, labels, poses = [], [], []
    for k, (f, p) in enumerate(drives):
        f, p = np.asarray(f), np.asarray(p, np.float64)
        if f.ndim != 4 or f.shape[3] != 3 or f.dtype != np.uint8:
            raise ConfigError(f"{name} {k}: frames must be (N, H, W, 3) uint8, got {f.shape} {f.dtype}")
        if p.shape != (len(f), 3):
            raise ConfigError(f"{name} {k}: poses must be (N, 3) = ({len(f)}, 3) (x, y, yaw), got {p.shape}")
        frames.append(resize_frames(f, input_size))
        labels.append(vo_metrics.increments(p).astype(np.float32))
        poses.append(p)
    return _Prepared(frames, labels, poses)


def windows(data: _Prepared, seq_len: int) -> np.ndarray:
    """(M, 2) (drive, first frame) of every sub-sequence of seq_len pairs."""
    rows = [np.stack([np.full(n, k), np.arange(n)], 1)
            for k, f in enumerate(data.frames) if (n := len(f) - seq_len) > 0]
    if not rows:
        raise ConfigError(f"no training drive has more than seq_len + 1 = {seq_len + 1} frames")
    return np.concatenate(rows)


def flip_labels(labels: torch.Tensor) -> torch.Tensor:
    """Labels of a left-right mirrored drive: (dx, dy, dyaw) -> (dx, -dy, -dyaw)."""
    return labels * torch.tensor([1.0, -1.0, -1.0], dtype=labels.dtype)


def make_batch(data: _Prepared, starts: np.ndarray, seq_len: int, args: Args,
               gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, L, 6, h, w) augmented frame pairs and (B, L, 3) increment labels for the windows `starts`
    (each drawn at one of `args.strides`; `windows` must leave room for the largest)."""
    xs, ys = [], []
    for d, s in starts:
        k = args.strides[int(torch.randint(len(args.strides), (), generator=gen))] if len(args.strides) > 1 \
            else args.strides[0]
        x = to_input(torch.from_numpy(data.frames[d][s:s + k * seq_len + 1:k]))  # (L+1, 3, h, w)
        y = torch.from_numpy(data.labels[d][s:s + seq_len] if k == 1 else
                             vo_metrics.increments(data.poses[d][s:s + k * seq_len + 1:k]).astype(np.float32))
        if args.brightness > 0:
            gain = math.exp(float(torch.empty(()).uniform_(-args.brightness, args.brightness, generator=gen)))
            x = ((x + 0.5) * gain).clamp_(0.0, 1.0) - 0.5
        if args.flip and float(torch.rand((), generator=gen)) < 0.5:
            x, y = x.flip(-1), flip_labels(y)
        xs.append(stack_pairs(x))
        ys.append(y)
    return torch.stack(xs), torch.stack(ys)


def label_stats(data: _Prepared, flip: bool, strides: Sequence[int] = (1,)) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std of the training increments at `strides`, each stride weighted equally (with
    flip, dy and dyaw are symmetric: mean 0)."""
    per = [np.concatenate([vo_metrics.increments(p[::k]) for p in data.poses]) for k in strides]
    n = min(len(a) for a in per)
    y = np.concatenate([a[:n] if len(strides) > 1 else a for a in per]).astype(np.float64)
    mean, std = y.mean(0), y.std(0)
    if flip:
        mean[1:] = 0.0
        std[1:] = np.sqrt((y[:, 1:] ** 2).mean(0))
    return mean, np.maximum(std, 1e-4)


# --- evaluation ------------------------------------------------------------------------------
def evaluate(net: DeepVONet, data: _Prepared, prior: np.ndarray, segment_m: float,
             reset_every: int | None) -> dict[str, Any]:
    """Held-out figures over all drives: segment errors pooled over drives (each segment counts
    once), plus per-step RMSE of the increments, for the network and the constant-velocity prior."""
    t_net, t_cv, r_net, r_cv, per_drive = [], [], [], [], []
    sq_net, sq_cv = [], []
    for k, (f, p, y) in enumerate(zip(data.frames, data.poses, data.labels)):
        inc = predict_increments(net, f, reset_every)
        cv = vo_metrics.constant_velocity(prior, len(inc))
        est, base = vo_metrics.compose(inc, p[0]), vo_metrics.compose(cv, p[0])
        tn, rn = vo_metrics.segment_errors(p, est, segment_m)
        tc, rc = vo_metrics.segment_errors(p, base, segment_m)
        t_net.append(tn), t_cv.append(tc), r_net.append(rn), r_cv.append(rc)
        sq_net.append((inc - y) ** 2), sq_cv.append((cv - y) ** 2)
        per_drive.append({"drive": k, "frames": len(f), "metres": round(float(vo_metrics.travelled(p)[-1]), 1),
                          "segments": len(tn), "t_rel_pct": _pct(tn), "t_rel_const_velocity_pct": _pct(tc)})
    tn, tc, rn, rc = (np.concatenate(v) for v in (t_net, t_cv, r_net, r_cv))
    en, ec = np.sqrt(np.concatenate(sq_net).mean(0)), np.sqrt(np.concatenate(sq_cv).mean(0))
    return {"t_rel_pct": _pct(tn), "t_rel_const_velocity_pct": _pct(tc),
            "r_rel_deg_per_m": round(float(np.degrees(rn.mean()) / segment_m), 4) if len(rn) else None,
            "r_rel_const_velocity_deg_per_m": round(float(np.degrees(rc.mean()) / segment_m), 4) if len(rc) else None,
            "segment_m": segment_m, "segments": int(len(tn)),
            "step_rmse": {"dx_m": round(float(en[0]), 5), "dy_m": round(float(en[1]), 5),
                          "dyaw_deg": round(float(np.degrees(en[2])), 4)},
            "step_rmse_const_velocity": {"dx_m": round(float(ec[0]), 5), "dy_m": round(float(ec[1]), 5),
                                         "dyaw_deg": round(float(np.degrees(ec[2])), 4)},
            "frames": int(sum(len(f) for f in data.frames)),
            "metres": round(float(sum(vo_metrics.travelled(p)[-1] for p in data.poses)), 1),
            "per_drive": per_drive}


def _pct(x: np.ndarray) -> float | None:
    return round(float(100.0 * x.mean()), 3) if len(x) else None


# --- training --------------------------------------------------------------------------------
def fit(net: DeepVONet, data: _Prepared, args: Args, on_step=None) -> dict[str, Any]:
    """Train `net` in place on `data`; returns loss statistics. `on_step(step, total, loss)` is told.

    Learning rate: linear warm-up over 10 % of the steps, then cosine to zero at the last one. If the
    first 20 steps show that `args.steps` cannot finish within `max_minutes`, the schedule is
    re-planned once to the steps that fit (flagged: such a run depends on the machine's speed)."""
    rng = np.random.default_rng([args.seed, 11])
    gen = torch.Generator().manual_seed(args.seed + 1)
    wins = windows(data, args.seq_len * max(args.strides))
    opt = torch.optim.AdamW(net.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    plan = {"total": max(2, args.steps)}

    def lr_factor(i: int) -> float:
        warm = max(1, round(0.1 * plan["total"]))
        if i < warm:
            return (i + 1) / warm
        return 0.5 * (1.0 + math.cos(math.pi * min(1.0, (i - warm) / max(1, plan["total"] - warm))))

    sched = torch.optim.lr_scheduler.LambdaLR(opt, lr_factor)
    net.train()
    t0, hist, stopped, replanned, step = time.perf_counter(), [], False, False, 0
    budget, t5 = 60.0 * args.max_minutes, 0.0
    while step < plan["total"]:
        step += 1
        x, y = make_batch(data, wins[rng.integers(0, len(wins), args.batch)], args.seq_len, args, gen)
        pred, _ = net(x)
        loss = deepvo_loss(pred, y, args.alpha)
        if args.compose_weight > 0:
            loss = loss + args.compose_weight * deepvo_loss(compose_torch(pred), compose_torch(y), args.alpha)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
        opt.step()
        sched.step()
        hist.append(float(loss.detach()))
        elapsed = time.perf_counter() - t0
        if step == 5:
            t5 = elapsed  # the first steps pay one-off costs (imports, allocations)
        if step == 25 and not replanned:
            per_step = (elapsed - t5) / 20
            if elapsed + per_step * (plan["total"] - step) > budget:
                plan["total"] = max(step + 1, step + int((0.95 * budget - elapsed) / per_step))
                replanned = True
        if on_step is not None:
            on_step(step, plan["total"], hist[-1])
        if elapsed > budget and step < plan["total"]:
            stopped = True
            break
    recalibrate(net, data, args, rng, gen)
    round_to_storage(net)  # the figures are then those of the float16 weight file
    net.eval()
    k = max(1, min(50, len(hist) // 10))
    return {"steps": step, "planned_steps": args.steps, "replanned_steps": plan["total"] if replanned else None,
            "stopped_by_time_budget": stopped, "seconds": round(time.perf_counter() - t0, 1),
            "first_loss": round(float(np.mean(hist[:k])), 5), "final_loss": round(float(np.mean(hist[-k:])), 5),
            "sub_sequences": int(len(wins))}


def recalibrate(net: DeepVONet, data: _Prepared, args: Args, rng: np.random.Generator, gen: torch.Generator) -> None:
    """Recompute BatchNorm running statistics as the plain average over `recalibrate_batches`
    un-augmented training batches (no gradient); a no-op for GroupNorm networks."""
    bns = [m for m in net.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    if not bns or args.recalibrate_batches <= 0:
        return
    for m in bns:
        m.reset_running_stats()
        m.momentum = None  # cumulative average
    plain = replace(args, flip=False, brightness=0.0, strides=(1,))  # the statistics of inference: stride 1
    wins = windows(data, args.seq_len)
    net.train()
    with torch.no_grad():
        for _ in range(args.recalibrate_batches):
            x, _ = make_batch(data, wins[rng.integers(0, len(wins), args.batch)], args.seq_len, plain, gen)
            net.encode(x.flatten(0, 1))
    for m in bns:
        m.momentum = 0.1
    net.eval()


def calibrate_scale(net: DeepVONet, data: _Prepared, reset_every: int | None) -> dict[str, float]:
    """Fit and set the gain of the network's dx output (`DeepVOConfig.output_gain`) on the training
    drives, as the network runs at inference (eval mode, LSTM reset every `reset_every` pairs):
    least squares through the origin, g = sum(p y) / sum(p p) over every pair's predicted p and
    true y step length. Only the metric scale of the step is fitted; the other components keep
    gain 1. Returns the gain and the dx bias (m) on the training drives before and after."""
    pred = np.concatenate([predict_increments(net, f, reset_every)[:, 0] for f in data.frames])
    true = np.concatenate([y[:, 0] for y in data.labels]).astype(np.float64)
    gain = float(pred @ true / max(float(pred @ pred), 1e-12))
    if not (math.isfinite(gain) and gain > 0):
        raise ConfigError(f"DeepVO scale calibration failed (gain {gain!r}): the network predicts no forward "
                          "motion on its training drives; train longer or check the drives' labels")
    net.set_output_gain((gain, 1.0, 1.0))
    return {"dx_gain": round(gain, 5), "train_dx_bias_before_m": round(float((pred - true).mean()), 5),
            "train_dx_bias_after_m": round(float((gain * pred - true).mean()), 5)}


def step_ms(vo: DeepVO, threads: int = 1, pairs: int = 20) -> float:
    """Median wall time (ms) of one `vo(frame)` call (resize + encoder + LSTM step) on `threads`."""
    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        w, h = vo.image_size
        frames = np.random.default_rng(0).integers(0, 256, (pairs + 4, h, w, 3), dtype=np.uint8)
        vo.reset()
        ts = []
        for f in frames:
            t = time.perf_counter()
            vo(f)
            ts.append(time.perf_counter() - t)
        vo.reset()
        return round(1e3 * float(np.median(ts[4:])), 2)
    finally:
        torch.set_num_threads(old)


def write_manifest_section(weights_dir: Path, section: dict[str, Any]) -> Path:
    """Set the "deepvo" key of weights_dir/manifest.json, leaving every other key as it was."""
    return write_manifest_key(weights_dir, MANIFEST_KEY, section)


def train(args: Args, train_drives: Sequence[Drive], heldout_drives: Sequence[Drive],
          other_heldout: dict[str, Sequence[Drive]] | None = None) -> dict[str, Any]:
    """Train a fresh DeepVO on `train_drives`, evaluate it on `heldout_drives` (separate drives of
    the training domain; the manifest's "held_out") and on each named set of `other_heldout`
    ("held_out_NAME", same protocol and prior), write args.out/deepvo.pt and the manifest's
    "deepvo" section (unless args.out is None). Returns the figures (the manifest section)."""
    t_start = time.perf_counter()
    old_threads = torch.get_num_threads()
    torch.set_num_threads(args.threads)
    try:
        data = prepare(train_drives, args.input_size, "training drive")
        held = prepare(heldout_drives, args.input_size, "held-out drive")
        mean, std = label_stats(data, args.flip, args.strides)
        prior = np.concatenate(data.labels).astype(np.float64).mean(0)  # the constant-velocity prior
        config = DeepVOConfig(input_size=args.input_size, widths=args.widths, hidden=args.hidden,
                              lstm_layers=args.lstm_layers, dropout=args.dropout,
                              label_mean=tuple(mean), label_scale=tuple(std))
        torch.manual_seed(args.seed)
        net = DeepVONet(config)
        n_params = sum(p.numel() for p in net.parameters())
        with progress_bar(args.progress) as bar:
            task = bar.add_task("train deepvo", total=args.steps)
            stats = fit(net, data, args, lambda s, n, loss: bar.update(task, completed=s, total=n,
                                                                       description=f"train deepvo loss {loss:.4f}"))
        scale = calibrate_scale(net, data, args.reset_every) if args.calibrate_scale else None
        config = net.config
        held_out = evaluate(net, held, prior, args.segment_m, args.reset_every) if held.frames else {}
        other = replace(args, reset_every=args.seq_len if args.reset_every is None else None)
        held_alt = evaluate(net, held, prior, args.segment_m, other.reset_every) if held.frames else {}
        image_size = args.image_size or (int(train_drives[0][0].shape[2]), int(train_drives[0][0].shape[1]))
        meta = {"image_size": list(image_size), "rate_hz": args.rate_hz, "workspace": args.workspace,
                "reset_every": args.reset_every, "prior_increment": [float(v) for v in prior]}
        figures: dict[str, Any] = {
            "name": DEFAULT_NAME, "command": args.command, "seed": args.seed,
            "config": json.loads(json.dumps(asdict(config))), "params": int(n_params), **meta,
            "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(args).items()},
            "data": {"description": args.data, "train_drives": len(data.frames),
                     "train_frames": int(sum(len(f) for f in data.frames)),
                     "train_metres": round(float(sum(vo_metrics.travelled(p)[-1] for p in data.poses)), 1),
                     "heldout_drives": len(held.frames)},
            "train": stats, "scale_calibration": scale,
            "held_out": {**held_out, "protocol": (
                "separate drives of the training domain (not frames split from the training drives); increments "
                f"composed from the drive's first ground-truth pose, LSTM reset_every={args.reset_every}; t_rel = "
                "mean over every start frame of |translation of inv(gt_i^-1 gt_j) (est_i^-1 est_j)| / "
                f"{args.segment_m} m, "
                f"j the first frame {args.segment_m} m of travel later (KITTI-style, SE(2)); constant velocity = "
                "the mean training increment every frame")},
            f"held_out_reset_every_{other.reset_every}": {k: held_alt.get(k) for k in
                                                          ("t_rel_pct", "r_rel_deg_per_m", "step_rmse")},
            "ms_per_pair": {},
            "torch": torch.__version__,
        }
        for name, drives in (other_heldout or {}).items():
            more = prepare(drives, args.input_size, f"held-out drive ({name})")
            if more.frames:
                figures[f"held_out_{name}"] = evaluate(net, more, prior, args.segment_m, args.reset_every)
        vo = DeepVO(net, image_size, name=DEFAULT_NAME, meta=meta)
        figures["ms_per_pair"] = {"1_thread": step_ms(vo, 1), "2_threads": step_ms(vo, 2)}
        if args.out is not None:
            path = save_weights(net, Path(args.out) / f"{DEFAULT_NAME}.pt", meta)
            figures.update({"file": path.name, "sha256": file_sha256(path), "size_bytes": path.stat().st_size})
        figures["total_seconds"] = round(time.perf_counter() - t_start, 1)
        figures["date"] = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
        if args.out is not None:
            write_manifest_section(Path(args.out), figures)
        return figures
    finally:
        torch.set_num_threads(old_threads)
