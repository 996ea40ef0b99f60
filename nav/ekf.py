"""The DSL back end's EKF (DSL Sec. II-C, eqs. (4)-(11)): planar pose from VO increments and VPR fixes.

State x = (x, y, yaw) in the world frame (m, m, rad, yaw counter-clockwise from +x). The control
input u = a VO increment (dx, dy, dyaw) in the robot frame at the previous pose (DeepVO / ORB VO
between consecutive frames); the observation y = the place classifier's position (x, y) in the
world frame (the mean training viewpoint of the predicted cell, DSL Sec. II-B).

Built on filterpy's `ExtendedKalmanFilter` (its Joseph-form update); its `predict` is linear, so
`predict_x` is overridden with the motion model f and `F` is set to the Jacobian A before each
predict. Notes on the paper's text:
  * eq. (11) writes G(k) [y(k) - h(x^-(k+1))]; the gain and the observation belong to step k + 1
    (eq. (10) computes G(k+1)). An index typo: we use the standard form
    x(k+1) = x^-(k+1) + G(k+1) [y(k+1) - h(x^-(k+1))].
  * Q(k) is "the error covariance matrix of the input vector" (eq. (9)); it is mapped into the
    state through the input Jacobian: Q = J_u M J_u^T, M the VO increment covariance.
A non-finite input or observation never reaches the state: `predict` / `update` refuse it and
return False (the DSL observer records that step as a fault).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from nav.cells import CELL_M
from nav.errors import ConfigError

_C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
"""DSL eq. (7): C = dh/dx for h(x) = (x, y)."""


def wrap(angle: float) -> float:
    """Angle wrapped to [-pi, pi), rad."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def motion(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """DSL eq. (4) without noise: f(x, u) = (x + R(yaw) (dx, dy), wrap(yaw + dyaw)); shapes (3,) or (3, 1)."""
    px, py, yaw = np.ravel(x).tolist()
    dx, dy, dyaw = np.ravel(u).tolist()
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([px + c * dx - s * dy, py + s * dx + c * dy, wrap(yaw + dyaw)]).reshape(np.shape(x))


def motion_jacobians(x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A, J_u): df/dx (DSL eq. (6)) and df/du, both 3 x 3, at the prior x and the input u."""
    yaw = float(np.ravel(x)[2])
    dx, dy = np.ravel(u)[:2].tolist()
    c, s = math.cos(yaw), math.sin(yaw)
    A = np.array([[1.0, 0.0, -s * dx - c * dy], [0.0, 1.0, c * dx - s * dy], [0.0, 0.0, 1.0]])
    J_u = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return A, J_u


def mahalanobis(z: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> float:
    """sqrt((z - mean)^T cov^-1 (z - mean)), unitless; inf where cov is singular."""
    r = np.asarray(z, dtype=float) - np.asarray(mean, dtype=float)
    try:
        return float(math.sqrt(max(0.0, float(r @ np.linalg.solve(cov, r)))))
    except np.linalg.LinAlgError:
        return math.inf


@dataclass(frozen=True)
class EKFConfig:
    """Noise model of the DSL EKF. The paper gives no values; each default is argued at its field."""

    vo_trans_frac: float = 0.10
    """Std of each translation component of a VO increment per metre of the step's length. DeepVO's
    translational drift on KITTI is of order 5-10 % of the distance; a learned VO in a shifted
    domain does worse, and catching that is the diagnosis' job, not the filter's. 0.10 makes VPR's
    8.7 m fixes pull the estimate back over a few tens of metres without chasing cell jumps."""
    vo_trans_floor_m: float = 0.01
    """Translation std floor per step (m): a VO standing still still jitters by about a centimetre
    (ORB VO on these renders: 1.2-2.2 cm per-step error, FINDINGS.md)."""
    vo_yaw_frac: float = 0.10
    """Yaw std of an increment per radian of its turn (VO underestimates / overestimates turns)."""
    vo_yaw_floor_rad: float = 0.002
    """Yaw std floor per step (rad, ~0.1 deg): with 0.3 m steps a straight 600 m drifts by ~5 deg (1 sigma)."""
    vpr_std_m: float = CELL_M / math.sqrt(12.0)
    """Isotropic std (m) of a VPR fix, R = vpr_std_m^2 I. The fix is the mean viewpoint of the
    predicted cell's training images; a robot anywhere in a 30 m cell (DSL Sec. III) is uniformly
    spread about it, std = side / sqrt(12) = 8.66 m per axis. Set it from the grid's side when
    that is not 30 m."""

    def __post_init__(self) -> None:
        for name in ("vo_trans_frac", "vo_trans_floor_m", "vo_yaw_frac", "vo_yaw_floor_rad", "vpr_std_m"):
            value = getattr(self, name)
            ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
            if not (ok and math.isfinite(value) and value >= 0):
                raise ConfigError(f"EKF field '{name}' = {value!r}: must be a finite number >= 0")
        if self.vpr_std_m <= 0:
            raise ConfigError(f"EKF field 'vpr_std_m' = {self.vpr_std_m!r}: must be > 0 m (default 30 / sqrt(12))")
        if self.vo_trans_floor_m <= 0 or self.vo_yaw_floor_rad <= 0:
            raise ConfigError("EKF fields 'vo_trans_floor_m' and 'vo_yaw_floor_rad' must be > 0: "
                              "a zero floor makes a zero increment noise-free and P singular")

    def increment_cov(self, u: np.ndarray) -> np.ndarray:
        """M: covariance (3 x 3, robot frame) of a VO increment u = (dx, dy, dyaw) (m, m, rad)."""
        step = math.hypot(float(u[0]), float(u[1]))
        st = self.vo_trans_frac * step + self.vo_trans_floor_m
        sr = self.vo_yaw_frac * abs(float(u[2])) + self.vo_yaw_floor_rad
        return np.diag([st * st, st * st, sr * sr])

    @property
    def R(self) -> np.ndarray:
        """Observation covariance (2 x 2, world frame, m^2)."""
        return np.eye(2) * self.vpr_std_m ** 2


class _Unicycle(ExtendedKalmanFilter):
    """filterpy's EKF with the nonlinear motion model in place of its linear F x + B u."""

    def predict_x(self, u: np.ndarray = 0) -> None:  # type: ignore[override]
        self.x = motion(self.x, u)


def _hx(x: np.ndarray) -> np.ndarray:
    return x[:2]


def _H(x: np.ndarray) -> np.ndarray:
    return _C


def _finite(a: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(a)))


class DSLFilter:
    """EKF over the planar pose (x, y, yaw) (m, m, rad, world frame); VO increments in, VPR fixes in."""

    def __init__(self, config: EKFConfig = EKFConfig()) -> None:
        self.config = config
        self._kf = _Unicycle(dim_x=3, dim_z=2, dim_u=3)
        self._kf.R = config.R
        self.n_refused = 0
        """How many predicts / updates were refused for a non-finite input."""

    def reset(self, pose: np.ndarray, cov: np.ndarray) -> None:
        """Start from `pose` (x, y, yaw) with covariance `cov` (3 x 3, symmetric positive definite)."""
        pose = np.asarray(pose, dtype=float).reshape(-1)
        cov = np.asarray(cov, dtype=float)
        if pose.shape != (3,) or not _finite(pose):
            raise ConfigError(f"EKF reset: pose must be finite (x, y, yaw), got {pose!r}")
        if cov.shape != (3, 3) or not _finite(cov) or np.min(np.linalg.eigvalsh((cov + cov.T) / 2)) <= 0:
            raise ConfigError("EKF reset: cov must be a finite, symmetric positive definite 3 x 3 matrix")
        self._kf.x = np.array([[pose[0]], [pose[1]], [wrap(pose[2])]])
        self._kf.P = (cov + cov.T) / 2
        self.n_refused = 0

    @property
    def x(self) -> np.ndarray:
        """Pose estimate (x, y, yaw), shape (3,), a copy."""
        return self._kf.x[:, 0].copy()

    @property
    def P(self) -> np.ndarray:
        """Pose covariance, 3 x 3, a copy."""
        return self._kf.P.copy()

    def predict(self, u: np.ndarray, cov_u: np.ndarray | None = None) -> bool:
        """DSL eqs. (8)-(9) for the VO increment u = (dx, dy, dyaw) (robot frame at the previous pose).

        cov_u: the increment's covariance M (3 x 3); None takes `config.increment_cov(u)`. Returns
        False, leaving the state untouched, when u or cov_u is not finite."""
        u = np.asarray(u, dtype=float).reshape(-1)
        if u.shape != (3,):
            raise ValueError(f"predict: u must be (dx, dy, dyaw), got shape {u.shape}")
        M = None
        if _finite(u):
            M = self.config.increment_cov(u) if cov_u is None else np.asarray(cov_u, dtype=float)
        if M is None or M.shape != (3, 3) or not _finite(M):
            self.n_refused += 1
            return False
        kf = self._kf
        A, J_u = motion_jacobians(kf.x[:, 0], u)  # DSL eq. (6), at the prior
        kf.F = A
        kf.Q = J_u @ M @ J_u.T  # Q(k): the input covariance mapped into the state
        x0, P0 = kf.x, kf.P
        kf.predict(u)  # eq. (8): x^- = f(x, u) (predict_x); eq. (9): P^- = A P A^T + Q
        return self._commit(x0, P0)

    def innovation_cov(self) -> np.ndarray:
        """S = C P C^T + R (2 x 2, m^2): the covariance of the VPR innovation at the current state."""
        return self._kf.P[:2, :2] + self._kf.R

    def gate(self, z: np.ndarray) -> float:
        """DSL eq. (12): Mahalanobis distance (unitless) of the VPR fix z (x, y) from the estimate,
        with Sigma = P (the position block of the covariance now, i.e. before `update(z)`).
        Not filterpy's `.mahalanobis`, which uses S after an update."""
        z = np.asarray(z, dtype=float).reshape(-1)
        if z.shape != (2,) or not _finite(z):
            return math.nan
        return mahalanobis(z, self._kf.x[:2, 0], self._kf.P[:2, :2])

    def update(self, z: np.ndarray) -> bool:
        """DSL eqs. (10)-(11) (standard indices, see the module note) with the VPR fix z = (x, y), m.

        Returns False, leaving the state untouched, when z is not finite."""
        z = np.asarray(z, dtype=float).reshape(-1)
        if z.shape != (2,):
            raise ValueError(f"update: z must be (x, y), got shape {z.shape}")
        if not _finite(z):
            self.n_refused += 1
            return False
        kf = self._kf
        x0, P0 = kf.x, kf.P
        kf.update(z.reshape(2, 1), _H, _hx)  # eq. (10): G = P^- C^T (C P^- C^T + R)^-1; Joseph-form P
        kf.x[2, 0] = wrap(float(kf.x[2, 0]))
        return self._commit(x0, P0)

    def _commit(self, x0: np.ndarray, P0: np.ndarray) -> bool:
        """Symmetrise P; roll back to (x0, P0) if the step overflowed to a non-finite state."""
        kf = self._kf
        if not (_finite(kf.x) and _finite(kf.P)):
            kf.x, kf.P = x0, P0
            self.n_refused += 1
            return False
        kf.P = (kf.P + kf.P.T) / 2
        return True


def run_filter(increments: np.ndarray, fixes: np.ndarray, start_pose: np.ndarray, start_cov: np.ndarray,
               config: EKFConfig = EKFConfig(), vo_cov_scale: np.ndarray | None = None,
               use_fix: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Replay a log through the EKF: at step k predict with increments[k] (N, 3) then update with
    fixes[k] (N, 2); NaN rows are skipped. vo_cov_scale (N,) multiplies each increment's M;
    use_fix (N,) bool drops fixes. Returns the posterior poses (N, 3) and covariances (N, 3, 3)."""
    inc = np.asarray(increments, dtype=float)
    fix = np.asarray(fixes, dtype=float)
    n = len(inc)
    if inc.shape != (n, 3) or fix.shape != (n, 2):
        raise ConfigError(f"run_filter: increments must be (N, 3) and fixes (N, 2), got {inc.shape}, {fix.shape}")
    scale = np.ones(n) if vo_cov_scale is None else np.asarray(vo_cov_scale, dtype=float)
    use = np.ones(n, dtype=bool) if use_fix is None else np.asarray(use_fix, dtype=bool)
    ekf = DSLFilter(config)
    ekf.reset(start_pose, start_cov)
    xs, Ps = np.empty((n, 3)), np.empty((n, 3, 3))
    for k in range(n):
        if _finite(inc[k]):
            ekf.predict(inc[k], config.increment_cov(inc[k]) * scale[k])
        if use[k] and _finite(fix[k]):
            ekf.update(fix[k])
        xs[k], Ps[k] = ekf.x, ekf.P
    return xs, Ps
