"""`tnr experiment dsl-table1 | dsl-regions | dsl-path`: the DSL diagnoser (paper 000, Sec. III) on
the district's test sessions. Protocols: ../shared/BENCHMARKS.md.

Each test route is driven once through the test domain (`sim.dsl_data.TEST_DOMAIN`; the recording
is cached, so a rerun resumes), and its frames are shown one by one to the DSL observer
(`nav.dsl.DSLObserver`: the shipped DeepVO and place classifier, the EKF, both diagnoses) exactly
as it would see them beside a navigator. Ground truth (poses, the cells really shifted) reaches
only the scoring (`sim.dsl_metrics`). All three experiments share one run per route.

Table I has two ground truths: "paper" is DSL Sec. III's own (the same diagnosis with the other
module replaced by ground truth: VO diagnosed against the true cells' viewpoints, VPR gated
against an EKF driven by the true increments); "actual" is the module's actual error against
K_d (a VPR fix more than K_d from the truth; a VO sub-trajectory whose start-to-goal distance is
off by more than K_d against the truth). Both are reported for each VPR gate (see
`nav.diagnosis.DiagnosisConfig.vpr_gate`).
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from nav.atomic import atomic_write
from nav.cells import CellGrid
from nav.diagnosis import DiagnosisConfig, vo_diagnose_log, vpr_distance
from nav.dsl import DSLConfig, DSLObserver
from nav.ekf import DSLFilter, motion, run_filter
from nav.errors import ConfigError
from sim import dsl_metrics
from sim.experiments import _commit
from sim.dsl_data import SCENE, SESSION, TEST_DOMAIN, TEST_ROUTES, Session, record_session, true_shifted_cells, visited_cells
from sim.perturb.outdoor import CellShift
from sim.progress import progress_bar
from sim.recorder import RecordConfig

# DSL Table I, percent
TABLE1_PAPER = {"vo": {"tp": 69.0, "tn": 31.0, "fp": 0.0, "fn": 0.0, "correct": 100.0},
                "vpr": {"tp": 45.5, "tn": 13.6, "fp": 7.7, "fn": 33.2, "correct": 59.1}}
TABLE1_PAPER_TEXT = {"vo": 84.5, "vpr": 58.6}  # "on average ... correctly diagnosed" (Sec. III)
GATES = ("mahalanobis", "euclidean", "innovation")


@dataclass(frozen=True)
class DSLExperimentConfig:
    """The test sessions (routes through the test domain) and the diagnoser's configuration."""

    routes: tuple[str, ...] = TEST_ROUTES
    shifts: tuple[CellShift, ...] = TEST_DOMAIN
    session: RecordConfig = field(default_factory=lambda: SESSION)
    dsl: DSLConfig = field(default_factory=lambda: DSLConfig(diagnosis=DiagnosisConfig(vpr_gate="innovation"),
                                                             gate_updates=True))
    """The online diagnoser. Gate "innovation": DSL eq. (12) with Sigma = P flags most clean fixes
    when VPR fixes are cell means (measured: 81 %); the table reports every gate. gate_updates:
    a fix diagnosed faulty does not update the online EKF (else a run of wrong fixes from a
    shifted cell drags the estimate tens of metres away and every later step is charged to the
    wrong cell); the vanilla path of dsl-path is the replay with every fix."""


@dataclass
class RouteRun:
    """One test route: its recording's ground truth, the observer's outputs and the truth per cell."""

    route: str
    gt: np.ndarray              # (N, 3) base pose
    out: dict[str, Any]         # DSLObserver.finish()
    vpr_cell: np.ndarray        # (N,) classifier's top-1 cell
    true_cell: np.ndarray       # (N,) the cell the robot is in
    shifted_true: np.ndarray    # (n_cells,) bool
    visited: np.ndarray         # (n_cells,) bool
    wall_s: float


def networks(grid: CellGrid, image_size: tuple[int, int]):
    """The shipped DeepVO (on its own camera size: frames are area-resized to it) and place
    classifier (checked against the district's grid and the session camera `image_size`);
    WeightsError naming the field and the fix otherwise."""
    from models import deepvo, place_classifier

    return (deepvo.load_default(workspace=SCENE),
            place_classifier.load_default(grid=grid, workspace=SCENE, image_size=image_size))


def _for_vo(vo, image: np.ndarray) -> np.ndarray:
    """The frame at DeepVO's camera size (area resize: the average of the pixels it covers)."""
    w, h = vo.image_size
    return image if image.shape[:2] == (h, w) else cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)


def run_route(route: str, config: DSLExperimentConfig, vo, vpc, cache: Path, show_progress: bool = True) -> RouteRun:
    """Record (or load) the test session of `route` and run the DSL observer over its frames."""
    import scenes

    grid = scenes.build(SCENE, route).cells
    seq = record_session(Session(route, config.shifts, config.session), cache, show_progress)
    t0 = time.perf_counter()
    vo.reset()
    cells: list[int] = []

    def classify(frame):
        cell, probs = vpc(frame.image)
        cells.append(int(cell))
        return cell, probs

    obs = DSLObserver(lambda frame: vo(_for_vo(vo, frame.image)), classify, vpc.table, grid, seq.base_pose[0], config.dsl)
    with progress_bar(show_progress) as bar:
        task = bar.add_task(f"DSL on {route}", total=len(seq))
        for i in range(len(seq)):
            obs.observe(seq.frame(i))
            bar.advance(task)
    out = obs.finish()
    return RouteRun(route, seq.base_pose, out, np.asarray(cells), grid.cell_of(seq.base_pose[:, :2]),
                    true_shifted_cells(config.shifts, grid, route), visited_cells(seq, grid),
                    time.perf_counter() - t0)


# --- ground truths of Table I ------------------------------------------------------------------

def true_increments(gt: np.ndarray) -> np.ndarray:
    """(N, 3) planar increments of the ground-truth poses, frame k in frame k - 1 (row 0 NaN)."""
    d = np.diff(gt[:, :2], axis=0)
    c, s = np.cos(gt[:-1, 2]), np.sin(gt[:-1, 2])
    dyaw = (np.diff(gt[:, 2]) + np.pi) % (2 * np.pi) - np.pi
    inc = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], dyaw])
    return np.vstack([np.full((1, 3), np.nan), inc])


def vpr_flags(run: RouteRun, dsl: DSLConfig, gate: str, increments: np.ndarray | None = None) -> np.ndarray:
    """The VPR diagnosis (eq. 12 with `gate`) replayed with the EKF driven by `increments` (default:
    the run's VO) and updated by the run's fixes: per step bool fault (an unusable fix is a fault)."""
    inc = run.out["vo_increment"] if increments is None else increments
    fixes = run.out["vpr_xy"]
    ekf = DSLFilter(dsl.ekf)
    ekf.reset(run.gt[0], dsl.start_cov)
    R = dsl.ekf.R
    out = np.ones(len(fixes), bool)
    for k in range(len(fixes)):
        if k > 0 and np.all(np.isfinite(inc[k])):
            ekf.predict(inc[k])
        if np.all(np.isfinite(fixes[k])):
            d = vpr_distance(fixes[k], ekf.x, ekf.P, R, gate)
            out[k] = d > dsl.diagnosis.K_d
            if not (dsl.gate_updates and out[k]):
                ekf.update(fixes[k])
    return out


def table1_rows(runs: list[RouteRun], config: DSLExperimentConfig, table: np.ndarray) -> list[dict[str, Any]]:
    """Table I rows (all routes pooled): VO and VPR, each gate, against both ground truths."""
    rows = []
    diag = config.dsl.diagnosis
    gt_xy = np.concatenate([r.gt[:, :2] for r in runs])
    # VO: the run's diagnosis (VPR fixes from the classifier) ...
    vo_pred = np.concatenate([r.out["vo_state"] for r in runs])
    # ... against the actual error (true positions in place of the fixes) and against the paper's
    # truth (the true cells' viewpoints in place of the fixes, same-cell pairs skipped)
    vo_actual = np.concatenate([dsl_metrics.vo_truth_states(r.out["vo_increment"], r.gt[:, :2], diag) for r in runs])
    vo_paper = np.concatenate([vo_diagnose_log(r.out["vo_increment"], table[r.true_cell, :2], r.true_cell, diag)
                               for r in runs])
    for truth, states in (("actual", vo_actual), ("paper", vo_paper)):
        rows.append({"module": "vo", "truth": truth, "gate": "-", **dsl_metrics.table1_counts(vo_pred, states)})
    fixes = np.concatenate([r.out["vpr_xy"] for r in runs])
    vpr_actual = dsl_metrics.vpr_truth_faults(fixes, gt_xy, diag.K_d)
    for gate in GATES:
        pred = np.concatenate([vpr_flags(r, config.dsl, gate) for r in runs])
        paper = np.concatenate([vpr_flags(r, config.dsl, gate, true_increments(r.gt)) for r in runs])
        for truth, states in (("actual", vpr_actual), ("paper", paper)):
            rows.append({"module": "vpr", "truth": truth, "gate": gate, **dsl_metrics.table1_counts(pred, states)})
    return rows


def region_rows(runs: list[RouteRun]) -> list[dict[str, Any]]:
    """One row per route: the DSL map's shifted cells against the truly shifted visited cells."""
    rows = []
    for r in runs:
        m = r.out["map"]
        row = {"route": r.route, **dsl_metrics.cell_scores(m.shifted, r.shifted_true, r.visited)}
        for part in ("vo", "vpr"):
            s = dsl_metrics.cell_scores(getattr(m, f"shifted_{part}"), r.shifted_true, r.visited)
            row.update({f"{part}_precision": s["precision"], f"{part}_recall": s["recall"]})
        row["n_visited"] = int(r.visited.sum())
        # the place classifier's top-1 on this test session, inside and outside the shifted cells
        inside = r.shifted_true[np.clip(r.true_cell, 0, None)] & (r.true_cell >= 0)
        hit = r.vpr_cell == r.true_cell
        row["vpc_top1_shifted"] = float(hit[inside].mean()) if inside.any() else float("nan")
        row["vpc_top1_unshifted"] = float(hit[~inside].mean()) if (~inside).any() else float("nan")
        rows.append(row)
    return rows


def dead_reckoning(run: RouteRun) -> np.ndarray:
    """(N, 3) the VO alone from the known start: increments composed (invalid ones skipped)."""
    x = np.asarray(run.gt[0], dtype=float)
    out = [x]
    for u in run.out["vo_increment"][1:]:
        x = motion(x, u) if np.all(np.isfinite(u)) else x
        out.append(x)
    return np.asarray(out)


def vanilla_path(run: RouteRun, config: DSLConfig | None = None) -> np.ndarray:
    """(N, 3) the vanilla deep SLAM: the EKF replayed over every VO increment and every VPR fix."""
    config = config or DSLExperimentConfig().dsl
    return run_filter(run.out["vo_increment"], run.out["vpr_xy"], run.gt[0], config.start_cov, config.ekf)[0]


def path_rows(runs: list[RouteRun]) -> list[dict[str, Any]]:
    """One row per route: ATE (SE(2)-aligned RMSE, m) of the vanilla and the with-DSL EKF paths."""
    rows = []
    for r in runs:
        van = dsl_metrics.ate_rmse(r.gt[:, :2], vanilla_path(r)[:, :2])
        dsl = dsl_metrics.ate_rmse(r.gt[:, :2], r.out["with_dsl_x"][:, :2])
        rows.append({"route": r.route, "ate_vanilla_m": van, "ate_dsl_m": dsl,
                     "ate_vo_only_m": dsl_metrics.ate_rmse(r.gt[:, :2], dead_reckoning(r)[:, :2]),
                     "reduction_pct": 100.0 * (1.0 - dsl / van) if van > 0 else float("nan"),
                     "length_m": float(np.sum(np.linalg.norm(np.diff(r.gt[:, :2], axis=0), axis=1)))})
    return rows


# --- figures and reports -----------------------------------------------------------------------

def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110, bbox_inches="tight"))
    _plt().close(fig)


def map_figure(runs: list[RouteRun], grid: CellGrid, path: Path) -> None:
    """Per route: the DSL map (each cell's faulty fraction) beside the truth, over the district's plan."""
    from matplotlib.patches import Rectangle

    plt = _plt()
    fig, axes = plt.subplots(len(runs), 2, figsize=(12, 3.6 * len(runs)), squeeze=False)
    for row, r in zip(axes, runs):
        m = r.out["map"]
        for ax, title in zip(row, ("DSL map: faulty fraction per cell (outlined: declared shifted)",
                                   "truth: shifted cells (the perturbations' own report)")):
            for c in range(grid.n_cells):
                x0, y0, x1, y1 = grid.rect(c)
                if title.startswith("DSL"):
                    f = m.fraction[c]
                    colour = (0.9, 0.9, 0.9) if not np.isfinite(f) else plt.cm.Reds(float(f))
                    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=colour, edgecolor="grey", lw=0.5))
                    if m.shifted[c]:
                        ax.add_patch(Rectangle((x0 + 1, y0 + 1), x1 - x0 - 2, y1 - y0 - 2, fill=False,
                                               edgecolor="k", lw=2.0))
                    if np.isfinite(f):
                        ax.text((x0 + x1) / 2, (y0 + y1) / 2, f"{f:.2f}", ha="center", va="center", fontsize=6)
                else:
                    colour = (0.85, 0.2, 0.2) if r.shifted_true[c] else ((0.95, 0.95, 0.95) if r.visited[c] else "w")
                    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=colour, edgecolor="grey", lw=0.5))
            ax.plot(r.gt[:, 0], r.gt[:, 1], "b-", lw=0.6, alpha=0.6)
            ax.set_xlim(grid.origin[0], grid.origin[0] + grid.shape[0] * grid.size)
            ax.set_ylim(grid.origin[1], grid.origin[1] + grid.shape[1] * grid.size)
            ax.set_aspect("equal")
            ax.set_title(f"{r.route}: {title}", fontsize=8)
    _save(fig, path)


def path_figure(runs: list[RouteRun], grid: CellGrid, path: Path) -> None:
    """DSL Fig. 6: the ground truth (the paper's GPS), the vanilla EKF path, the path with DSL."""
    from matplotlib.patches import Rectangle

    plt = _plt()
    fig, axes = plt.subplots(1, len(runs), figsize=(7 * len(runs), 4.8), squeeze=False)
    for ax, r in zip(axes[0], runs):
        for c in np.flatnonzero(r.shifted_true):
            x0, y0, x1, y1 = grid.rect(int(c))
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=(1, 0.85, 0.85), edgecolor="none"))
        ax.plot(r.gt[:, 0], r.gt[:, 1], "k-", lw=1.2, label="ground truth")
        ax.plot(*dead_reckoning(r)[:, :2].T, ":", color="grey", lw=0.8, label="VO alone")
        ax.plot(*vanilla_path(r)[:, :2].T, "-", color="tab:red", lw=0.8, label="vanilla EKF")
        ax.plot(*r.out["with_dsl_x"][:, :2].T, "-", color="tab:blue", lw=0.8, label="with DSL")
        ax.set_aspect("equal")
        ax.set_title(f"{r.route} (shaded: shifted cells)", fontsize=9)
        ax.legend(fontsize=7)
    _save(fig, path)


def table1_figure(rows: list[dict[str, Any]], path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3.8))
    picks = [r for r in rows if r["truth"] == "actual" and r["gate"] in ("-", "innovation")]
    labels = [f"{r['module']} (ours)" for r in picks] + ["vo (paper)", "vpr (paper)"]
    vals = [[r[k] for k in ("tp", "tn", "fp", "fn")] for r in picks]
    vals += [[TABLE1_PAPER[m][k] for k in ("tp", "tn", "fp", "fn")] for m in ("vo", "vpr")]
    left = np.zeros(len(labels))
    for j, (k, col) in enumerate(zip(("TP", "TN", "FP", "FN"), ("tab:green", "tab:olive", "tab:orange", "tab:red"))):
        v = np.array([x[j] for x in vals])
        ax.barh(labels, v, left=left, color=col, label=k)
        left += v
    ax.set_xlabel("% of decided samples")
    ax.set_title("DSL Table I: ours (ground truth = actual error > K_d, innovation gate) beside the paper's")
    ax.legend(fontsize=8, ncol=4)
    _save(fig, path)


def _md_table(rows: list[dict[str, Any]], cols: list[str]) -> str:
    def fmt(v: Any) -> str:
        return f"{v:.3f}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(fmt(r.get(c, "")) for c in cols) + " |" for r in rows]
    return "\n".join(lines)


PAPER_TEXT = {
    "dsl-table1": ("DSL Table I (NCLT, 2012/01/11 -> 2012/04/29): VO TP 69.0, TN 31.0, FP 0.0, FN 0.0 %; VPR TP 45.5, "
                   "TN 13.6, FP 7.7, FN 33.2 %; text: 84.5 % (VO) and 58.6 % (VPR) correct."),
    "dsl-regions": "The paper could not measure this (NCLT has no ground truth of where the domain shifted).",
    "dsl-path": "DSL Fig. 6: the path with DSL is closer to GPS than the vanilla one; no number given.",
}
COLUMNS = {
    "dsl-table1": ["module", "truth", "gate", "tp", "tn", "fp", "fn", "correct", "n"],
    "dsl-regions": ["route", "precision", "recall", "f1", "n_shifted_true", "n_shifted_found", "vo_precision",
                    "vo_recall", "vpr_precision", "vpr_recall", "n_visited", "vpc_top1_shifted", "vpc_top1_unshifted"],
    "dsl-path": ["route", "ate_vanilla_m", "ate_dsl_m", "reduction_pct", "ate_vo_only_m", "length_m"],
}


def run(names: list[str], out_dir: Path = Path("results/experiments"), config: DSLExperimentConfig | None = None,
        show_progress: bool = True) -> dict[str, dict[str, Any]]:
    """Run the DSL experiments `names` (one shared run per test route); write NAME.json / .md / .png."""
    import scenes
    from sim.scenario import to_data

    config = config or DSLExperimentConfig()
    unknown = [n for n in names if n not in COLUMNS]
    if unknown:
        raise ConfigError(f"unknown DSL experiment {unknown[0]!r}: choose from {', '.join(COLUMNS)}")
    t0 = time.perf_counter()
    grid = scenes.build(SCENE, config.routes[0]).cells
    cam = config.session.camera
    vo, vpc = networks(grid, (cam.width, cam.height))
    cache = Path("results/dsl/recordings")
    runs = [run_route(route, config, vo, vpc, cache, show_progress) for route in config.routes]
    makers = {"dsl-table1": lambda: table1_rows(runs, config, vpc.table), "dsl-regions": lambda: region_rows(runs),
              "dsl-path": lambda: path_rows(runs)}
    figures = {"dsl-table1": lambda rows, p: table1_figure(rows, p), "dsl-regions": lambda rows, p: map_figure(runs, grid, p),
               "dsl-path": lambda rows, p: path_figure(runs, grid, p)}
    wall = time.perf_counter() - t0
    results = {}
    out_dir.mkdir(parents=True, exist_ok=True)
    for name in names:
        rows = makers[name]()
        out = {"experiment": name, "paper": "000 (DSL)", "rows": rows, "paper_result": PAPER_TEXT[name],
               "config": to_data(config), "networks": {"deepvo": vo.identity, "place_classifier": vpc.identity},
               "shifted_cells": {r.route: np.flatnonzero(r.shifted_true).tolist() for r in runs},
               "wall_s": wall, "dsl_wall_s": {r.route: r.wall_s for r in runs}, "commit": _commit()}
        atomic_write(out_dir / f"{name}.json", lambda f: f.write(json.dumps(out, indent=2, default=str).encode()))
        md = (f"# {name}\n\nPaper: {PAPER_TEXT[name]}\n\nOurs (district test sessions, {len(runs)} routes, "
              f"{wall:.0f} s):\n\n{_md_table(rows, COLUMNS[name])}\n")
        atomic_write(out_dir / f"{name}.md", lambda f: f.write(md.encode()))
        figures[name](rows, out_dir / f"{name}.png")
        results[name] = out
    return results
