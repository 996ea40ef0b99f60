"""Planar odometry metrics: compose frame-to-frame increments, KITTI-style segment errors.

Pure numpy. A pose is (x, y, yaw) in metres and radians in some fixed (world) frame; an
increment (dx, dy, dyaw) is frame k's pose expressed in frame k-1's robot frame (x forward,
y left), which is what DeepVO predicts (models/deepvo.py). Used by the DeepVO training command
for its held-out figures and by the tuning agent to score odometry front ends.

Segment error (KITTI odometry devkit, Geiger et al. 2012, restricted to SE(2)): for every start
frame i, the end frame j is the first frame at least `length` metres of ground-truth travelled
distance later; the error is the translation of inv(gt_i^-1 gt_j) (est_i^-1 est_j), i.e. where the
estimate puts the end pose relative to the start pose compared with the truth, divided by
`length`. `t_rel_pct` is its mean over all segments in percent.
"""
from __future__ import annotations

import numpy as np


def wrap(angle: np.ndarray | float) -> np.ndarray:
    """Angles (rad) wrapped to [-pi, pi)."""
    return (np.asarray(angle, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi


def relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose(s) b expressed in the frame of pose(s) a: a^-1 b. Both (..., 3); returns (..., 3)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap(b[..., 2] - a[..., 2])], axis=-1)


def increments(poses: np.ndarray) -> np.ndarray:
    """(N, 3) world poses -> (N-1, 3) increments (dx, dy, dyaw) of each frame in the previous frame."""
    poses = _poses(poses, "poses")
    return relative(poses[:-1], poses[1:])


def compose(incs: np.ndarray, start: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """(N-1, 3) increments -> (N, 3) poses, starting at `start`: p_k = p_{k-1} (+) inc_k.
    The inverse of `increments` (up to yaw wrapping)."""
    incs = np.asarray(incs, np.float64).reshape(-1, 3)
    out = np.empty((len(incs) + 1, 3))
    out[0] = np.asarray(start, np.float64)
    x, y, th = out[0]
    for k, (dx, dy, dth) in enumerate(incs, start=1):
        c, s = np.cos(th), np.sin(th)
        x, y, th = x + c * dx - s * dy, y + s * dx + c * dy, th + dth
        out[k] = x, y, th
    out[:, 2] = wrap(out[:, 2])
    return out


def travelled(poses: np.ndarray) -> np.ndarray:
    """(N,) cumulative ground distance (m) along the positions of (N, 3) poses, from 0."""
    poses = _poses(poses, "poses")
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1))])


def segment_pairs(gt: np.ndarray, length: float = 50.0) -> tuple[np.ndarray, np.ndarray]:
    """(start, end) frame indices: every start frame with an end frame at least `length` m of
    ground-truth travel later (the first such frame). Empty when the drive is shorter."""
    if not length > 0:
        raise ValueError(f"segment length must be positive (m), got {length}")
    d = travelled(gt)
    end = np.searchsorted(d, d + length, side="left")
    ok = end < len(d)
    return np.flatnonzero(ok), end[ok]


def segment_errors(gt: np.ndarray, est: np.ndarray, length: float = 50.0) -> tuple[np.ndarray, np.ndarray]:
    """Per segment of `length` m (see `segment_pairs`): translation error / length (fraction) and
    absolute rotation error (rad) of the estimate's end pose relative to its start pose."""
    gt, est = _poses(gt, "gt"), _poses(est, "est")
    if gt.shape != est.shape:
        raise ValueError(f"gt {gt.shape} and est {est.shape} must be the same (N, 3) poses")
    i, j = segment_pairs(gt, length)
    err = relative(relative(gt[i], gt[j]), relative(est[i], est[j]))
    return np.linalg.norm(err[:, :2], axis=1) / length, np.abs(err[:, 2])


def t_rel_pct(gt: np.ndarray, est: np.ndarray, length: float = 50.0) -> float:
    """Mean relative translation error over all `length`-m segments, percent (NaN if none)."""
    t, _ = segment_errors(gt, est, length)
    return float(100.0 * t.mean()) if len(t) else float("nan")


def r_rel_deg_per_m(gt: np.ndarray, est: np.ndarray, length: float = 50.0) -> float:
    """Mean relative rotation error over all `length`-m segments, degrees per metre (NaN if none)."""
    _, r = segment_errors(gt, est, length)
    return float(np.degrees(r.mean()) / length) if len(r) else float("nan")


def constant_velocity(mean_increment: np.ndarray, n: int) -> np.ndarray:
    """(n, 3) increments of the constant-velocity prior: the same (dx, dy, dyaw) every frame."""
    return np.repeat(np.asarray(mean_increment, np.float64).reshape(1, 3), n, axis=0)


def odometry_figures(gt: np.ndarray, est_incs: np.ndarray, prior_increment: np.ndarray,
                     length: float = 50.0) -> dict[str, float]:
    """t_rel (%) and r_rel (deg/m) over `length`-m segments of the increments `est_incs` (N-1, 3)
    composed from gt[0], and of the constant-velocity prior `prior_increment`, on one drive."""
    gt = _poses(gt, "gt")
    est = compose(est_incs, gt[0])
    prior = compose(constant_velocity(prior_increment, len(gt) - 1), gt[0])
    return {"t_rel_pct": t_rel_pct(gt, est, length), "r_rel_deg_per_m": r_rel_deg_per_m(gt, est, length),
            "t_rel_const_velocity_pct": t_rel_pct(gt, prior, length),
            "r_rel_const_velocity_deg_per_m": r_rel_deg_per_m(gt, prior, length),
            "segments": int(len(segment_pairs(gt, length)[0])), "metres": float(travelled(gt)[-1])}


def _poses(p: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(p, np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must be (N, 3) planar poses (x, y, yaw), got shape {p.shape}")
    return p
