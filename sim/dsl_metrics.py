"""Scoring the DSL diagnoser against ground truth: trajectory alignment and ATE, the paper's Table I
counts, ground-truth fault labels, and the DSL map against the cells really shifted.

Pure functions of logged arrays (positions in metres, world frame). Ground truth reaches DSL only
here: `nav/` never sees it.
"""
from __future__ import annotations

from typing import Iterable, Literal

import numpy as np

from nav.diagnosis import FAULT, OK, UNDETERMINED, DiagnosisConfig, vo_diagnose_log
from nav.errors import ConfigError

Align = Literal["se2", "sim2", "se3", "none"]


def umeyama(reference: np.ndarray, estimate: np.ndarray, with_scale: bool) -> tuple[np.ndarray, np.ndarray, float]:
    """(R, t, s) minimising sum |reference_i - (s R estimate_i + t)|^2 over rotations R (d x d, det +1),
    translations t (d,) and, with_scale, a scale s (else s = 1). Umeyama (1991) closed form with its
    reflection fix; reference, estimate: (N, d) corresponding points, N >= 2."""
    ref, est = np.asarray(reference, dtype=float), np.asarray(estimate, dtype=float)
    if ref.ndim != 2 or ref.shape != est.shape or len(ref) < 2:
        raise ConfigError(f"umeyama: reference and estimate must be equal (N, d) arrays with N >= 2, "
                          f"got {ref.shape} and {est.shape}")
    mu_r, mu_e = ref.mean(axis=0), est.mean(axis=0)
    er, ee = ref - mu_r, est - mu_e
    cov = er.T @ ee / len(ref)  # Umeyama eq. (38): Sigma_xy, target x source
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(ref.shape[1])
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:  # eq. (39): a reflection would fit better; forbid it
        S[-1, -1] = -1.0
    R = U @ S @ Vt
    var_e = float(np.mean(np.sum(ee ** 2, axis=1)))
    s = float(np.trace(np.diag(D) @ S) / var_e) if with_scale and var_e > 0 else 1.0  # eq. (42)
    t = mu_r - s * R @ mu_e  # eq. (41)
    return R, t, s


def ate_rmse(reference_xy: np.ndarray, estimate_xy: np.ndarray, align: Align = "se2") -> float:
    """Absolute trajectory error (m): RMS of |reference - aligned estimate| over the rows where both
    are finite, after a rigid ("se2"; "se3" for (N, 3) positions), similarity ("sim2") or no ("none")
    alignment of the estimate."""
    ref, est = np.asarray(reference_xy, dtype=float), np.asarray(estimate_xy, dtype=float)
    if align not in ("se2", "sim2", "se3", "none"):
        raise ConfigError(f"ate_rmse: align = {align!r}: use 'se2', 'sim2', 'se3' or 'none'")
    dims = 3 if align == "se3" else 2
    if ref.shape != est.shape or ref.ndim != 2 or (align != "none" and ref.shape[1] != dims):
        raise ConfigError(f"ate_rmse: reference and estimate must be equal (N, {dims}) arrays for align = {align!r}, "
                          f"got {ref.shape}, {est.shape}")
    ok = np.all(np.isfinite(ref), axis=1) & np.all(np.isfinite(est), axis=1)
    ref, est = ref[ok], est[ok]
    if len(ref) < (1 if align == "none" else 2):
        return float("nan")
    if align != "none":
        R, t, s = umeyama(ref, est, with_scale=align == "sim2")  # se2 / se3: rigid
        est = s * est @ R.T + t
    return float(np.sqrt(np.mean(np.sum((ref - est) ** 2, axis=1))))


def _states(a: np.ndarray) -> np.ndarray:
    """Bool faults or FAULT / OK / UNDETERMINED states as states."""
    a = np.asarray(a)
    return np.where(a, FAULT, OK) if a.dtype == bool else a.astype(int)


def table1_counts(predicted_faults: np.ndarray, ground_truth_faults: np.ndarray) -> dict[str, float]:
    """DSL Table I: TP, TN, FP, FN as percent of the samples decided by both (bool faults, or
    FAULT / OK / UNDETERMINED states), correct = TP + TN, and n, the decided samples."""
    p, g = _states(predicted_faults), _states(ground_truth_faults)
    if p.shape != g.shape:
        raise ConfigError(f"table1_counts: predicted {p.shape} and ground truth {g.shape} differ in shape")
    keep = (p != UNDETERMINED) & (g != UNDETERMINED)
    n = int(keep.sum())
    p, g = p[keep] == FAULT, g[keep] == FAULT

    def pct(mask: np.ndarray) -> float:
        return 100.0 * float(mask.sum()) / n if n else float("nan")

    out = {"tp": pct(p & g), "tn": pct(~p & ~g), "fp": pct(p & ~g), "fn": pct(~p & g)}
    out["correct"] = out["tp"] + out["tn"]
    out["n"] = n
    return out


def vpr_truth_faults(vpr_xy: np.ndarray, true_xy: np.ndarray, K_d: float = DiagnosisConfig.K_d) -> np.ndarray:
    """Ground-truth VPR faults (N,) bool: the fix lies more than K_d m from the true position; a
    missing (NaN) fix is a fault, as the diagnoser counts it."""
    err = np.hypot(*(np.asarray(vpr_xy, dtype=float) - np.asarray(true_xy, dtype=float)).T)
    return ~(err <= K_d)


def vo_truth_states(vo_increments: np.ndarray, true_xy: np.ndarray,
                    config: DiagnosisConfig = DiagnosisConfig()) -> np.ndarray:
    """Ground-truth VO decisions (N,) FAULT / OK / UNDETERMINED: DSL Sec. III, the same sub-trajectory
    procedure (nav.diagnosis) with the VPR fixes replaced by the true positions (no same-cell skip:
    true positions are never non-informative). Windows follow VO distance, as the diagnoser's do, so
    both label the same steps."""
    return vo_diagnose_log(vo_increments, true_xy, None, config)


def _cell_set(cells: Iterable[int] | np.ndarray) -> set[int]:
    a = np.asarray(list(cells) if not isinstance(cells, np.ndarray) else cells)
    return set(np.flatnonzero(a).tolist()) if a.dtype == bool else set(a.astype(int).tolist())


def cell_scores(found_cells: Iterable[int] | np.ndarray, true_cells: Iterable[int] | np.ndarray,
                visited_cells: Iterable[int] | np.ndarray) -> dict[str, float]:
    """The DSL map against the truly shifted cells, counting only visited cells (indices or
    per-cell bool masks). Precision is 1 when nothing was found (no false claim), recall 1 when
    nothing visited was shifted; f1 = 2PR / (P + R), 0 when both are 0."""
    visited = _cell_set(visited_cells)
    found, true = _cell_set(found_cells) & visited, _cell_set(true_cells) & visited
    hits = len(found & true)
    precision = hits / len(found) if found else 1.0
    recall = hits / len(true) if true else 1.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    return {"precision": precision, "recall": recall, "f1": f1,
            "n_shifted_true": len(true), "n_shifted_found": len(found)}
