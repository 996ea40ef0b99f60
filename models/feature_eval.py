"""Evaluation and speed benchmarks of the place-recognition features.

Held-out recall@1 (a query is correct if its cosine top-1 database view lies within 0.5 m) and the
stage-II offset error of SSM-VPR spatial matching against the known image shift of a turn
(u' = fx tan(atan(u / fx) + dyaw)), on held-out rooms rendered by `sim.training_views.render_eval_room`
and handed over as arrays (`models.training_views.HeldOut`; `tnr eval features` runs it for a
weight file); and forward / `FeatureExtractor` call times per image.
"""
from __future__ import annotations

import time

import numpy as np
import torch

from models.features import FeatureExtractor, global_descriptor
from models.training_views import HeldOut, fx_px
from models.vgg import VGG16Features
from nav.types import CameraIntrinsics
from nav.vpr import VPRConfig, normalise_spatial, spatial_match


def rotation_shift_px(dyaw: float, camera: CameraIntrinsics) -> float:
    """Mean horizontal image shift (px, + = content moves right) over the columns of `camera`
    turned left by dyaw (rad) about its centre: u' = fx tan(atan(u / fx) + dyaw)."""
    f = fx_px(camera.height, camera.fovy)
    width = camera.width
    u = np.arange(width) + 0.5 - width / 2.0
    return float(np.mean(f * np.tan(np.arctan(u / f) + dyaw) - u))


def recall_at_1(db_g: np.ndarray, db_xy: np.ndarray, q_g: np.ndarray, q_xy: np.ndarray, radius: float = 0.5) -> float:
    """Fraction of queries whose cosine top-1 database view lies within `radius` m of the query."""
    top = np.argmax(q_g @ db_g.T, axis=1)
    return float(np.mean(np.linalg.norm(db_xy[top] - q_xy, axis=1) <= radius))


def held_out_eval(net: VGG16Features, held_out: HeldOut, input_size: tuple[int, int],
                  poolings: tuple[str, ...]) -> dict:
    """Mean per-room recall@1 of `net` for each global pooling (and, for the first pooling, of the
    dark and very-dark queries), and the stage-II offset error (camera px) of SSM-VPR spatial
    matching between each database view and its turned copy."""
    camera = held_out.camera
    rooms = held_out.rooms
    ext = FeatureExtractor(net, input_size, poolings[0], (camera.width, camera.height))
    recall: dict[str, list[float]] = {p: [] for p in poolings}
    hard: dict[str, list[float]] = {p: [] for p in poolings}
    dark: dict[str, list[float]] = {k: [] for k in ("dark", "very_dark")}
    errors = []
    for r in rooms:
        c4, c5 = {}, {}
        for key in ("db", "q", "rot", "hard", "dark", "very_dark"):
            m4, m5 = [], []
            for i in range(0, len(r[key]), 8):
                with torch.inference_mode():
                    a, b = ext.net(ext.preprocess(list(r[key][i:i + 8])))
                m4.append(a)
                m5.append(b)
            c4[key], c5[key] = torch.cat(m4).numpy(), torch.cat(m5)
        for p in poolings:
            with torch.inference_mode():
                dg, qg = global_descriptor(c5["db"], p).numpy(), global_descriptor(c5["q"], p).numpy()
                hg = global_descriptor(c5["hard"], p).numpy()
                if p == poolings[0]:
                    for key in dark:
                        dark[key].append(recall_at_1(dg, r["db_xy"], global_descriptor(c5[key], p).numpy(), r["dark_xy"]))
            recall[p].append(recall_at_1(dg, r["db_xy"], qg, r["q_xy"]))
            hard[p].append(recall_at_1(dg, r["db_xy"], hg, r["db_xy"]))
        _, H, W = c4["db"].shape[1:]
        for k, dyaw in enumerate(r["rot_dyaw"]):
            m = spatial_match(normalise_spatial(c4["rot"][k]), normalise_spatial(c4["db"][k]), H, W, VPRConfig())
            true = rotation_shift_px(float(dyaw), camera)
            errors.append(abs(m.offset_cells * ext.stride - true))
    e = np.asarray(errors)
    return {"recall_at_1": {p: round(float(np.mean(v)), 4) for p, v in recall.items()},
            "recall_at_1_hard": {p: round(float(np.mean(v)), 4) for p, v in hard.items()},
            **{f"recall_at_1_{k}": round(float(np.mean(v)), 4) for k, v in dark.items()},
            "stage2_offset_error_px": {"median": round(float(np.median(e)), 2), "p90": round(float(np.quantile(e, 0.9)), 2),
                                       "n": len(e)}}


# --- benchmark -------------------------------------------------------------------------------
def benchmark(widths_options: tuple[tuple[int, ...], ...] = ((16, 32, 64, 128, 128), (32, 64, 128, 256, 256)),
              sizes: tuple[tuple[int, int], ...] = ((160, 120), (224, 168)), threads: tuple[int, ...] = (1, 2),
              repeats: int = 15, camera_width: int = 320) -> list[dict]:
    """Forward time (ms per image, batch 1, channels_last, median and min of `repeats`) per option,
    and the conv4_2 stride in pixels of a `camera_width` px camera."""
    rows = []
    before = torch.get_num_threads()
    for t in threads:
        torch.set_num_threads(t)
        for widths in widths_options:
            net = VGG16Features(widths).eval().to(memory_format=torch.channels_last)
            for w, h in sizes:
                x = torch.randn(1, 3, h, w).contiguous(memory_format=torch.channels_last)
                ts = []
                with torch.inference_mode():
                    for k in range(repeats + 3):
                        t0 = time.perf_counter()
                        c4, _ = net(x)
                        if k >= 3:
                            ts.append(1000 * (time.perf_counter() - t0))
                rows.append({"threads": t, "widths": list(widths), "input_size": [w, h], "median_ms": float(np.median(ts)),
                             "min_ms": float(np.min(ts)), "conv4_2": list(c4.shape[1:]),
                             "stride_px_at_320": camera_width / c4.shape[3]})
    torch.set_num_threads(before)
    return rows


def extractor_call_ms(ext: FeatureExtractor, repeats: int = 30) -> dict[str, float]:
    """Median time (ms) of one `ext(image)` call on a camera-size image, with 1 and 2 torch threads."""
    img = np.random.default_rng(0).integers(0, 256, size=(ext.image_size[1], ext.image_size[0], 3), dtype=np.uint8)
    before, out = torch.get_num_threads(), {}
    for t in (1, 2):
        torch.set_num_threads(t)
        ts = []
        for k in range(repeats + 3):
            t0 = time.perf_counter()
            ext(img)
            if k >= 3:
                ts.append(1000 * (time.perf_counter() - t0))
        out[f"{t}_thread{'s' if t > 1 else ''}"] = round(float(np.median(ts)), 2)
    torch.set_num_threads(before)
    return out


def print_benchmark(rows: list[dict]) -> None:
    from rich.console import Console
    from rich.table import Table
    table = Table(title="VGG16Features forward (batch 1, up to conv5_2)")
    for col in ("threads", "widths", "input", "median ms", "min ms", "conv4_2 (C,h,w)", "stride @320 px"):
        table.add_column(col)
    for r in rows:
        table.add_row(str(r["threads"]), str(tuple(r["widths"])), "x".join(map(str, r["input_size"])),
                      f"{r['median_ms']:.1f}", f"{r['min_ms']:.1f}", str(tuple(r["conv4_2"])), f"{r['stride_px_at_320']:.1f}")
    Console(width=110).print(table)


if __name__ == "__main__":
    import sys

    print("the held-out rooms are rendered in sim/: run `tnr eval features [--weights FILE] [--eval-rooms N]`",
          file=sys.stderr)
    sys.exit(2)
