"""The DSL observer (Yoshida & Tanaka, DSL Sec. II): a deep SLAM (VO + place classifier + EKF) that
diagnoses its own modules online and localises the domain-shifted cells of the workspace.

Each frame (DSL Fig. 2): VO increment -> EKF predict (eqs. (8)-(9)); classifier cell -> the
cell's mean training viewpoint (Sec. II-B) -> VPR diagnosis against the EKF prior (eq. (12)) ->
EKF update (eqs. (10)-(11)); VO diagnosis every K_t m (Sec. II-D). It watches, never steers.

Bad input never crashes the drive nor silently enters the map: a VO output that is None (after
the first frame), non-finite or not 3 numbers, a classifier cell the grid lacks or a cell with no
training viewpoints is skipped by the EKF and recorded as a fault of its module at that step
(telemetry "vo_invalid" / "vpr_invalid" with "vpr_reason"); a table made for another grid is a
ConfigError at construction.

The "with DSL" path (DSL Sec. III: "modifies the test data by excluding the portion identified")
is an interpretation: the VO verdict arrives only every K_t m, so the path is a replay of the log
after the drive, with the VPR fixes diagnosed faulty dropped and the increments of VO-faulty steps
kept but their covariance multiplied by `vo_fault_inflation`, so VPR carries the estimate there.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from nav.cells import CellGrid
from nav.diagnosis import FAULT, UNDETERMINED, Diagnoser, DiagnosisConfig, dsl_map, map_cells
from nav.ekf import DSLFilter, EKFConfig, run_filter
from nav.errors import ConfigError
from nav.types import Frame

VisualOdometry = Callable[[Frame], "np.ndarray | None"]
"""Frame -> VO increment (dx, dy, dyaw) since the previous frame, robot frame at the previous pose
(m, m, rad); None on a tracking failure (and at the first frame)."""
PlaceClassifier = Callable[[Frame], "tuple[int, Any]"]
"""Frame -> (top-1 cell index, its probability vector over cells or its score)."""


@dataclass(frozen=True)
class DSLConfig:
    """The DSL observer: the EKF's noise model, the diagnosis (paper defaults) and the start."""

    ekf: EKFConfig = field(default_factory=EKFConfig)
    diagnosis: DiagnosisConfig = field(default_factory=DiagnosisConfig)
    start_std_m: float = 1.0
    """Std (m) of the start position: DSL assumes pose tracking (Sec. II, (2)), a known start."""
    start_std_rad: float = 0.05
    """Std (rad) of the start heading."""
    gate_updates: bool = False
    """False (the paper's vanilla deep SLAM): every valid VPR fix updates the online EKF and the
    diagnosis only reports. True: a fix diagnosed faulty is not applied online (a departure)."""
    vo_fault_inflation: float = 100.0
    """With-DSL replay: variance factor on a VO-faulty step's increment covariance (100 = 10x std),
    enough for 8.7 m VPR fixes to outweigh a VO drifting by tens of % over a 50 m window."""

    def __post_init__(self) -> None:
        for name in ("start_std_m", "start_std_rad"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"DSL field '{name}' = {v!r}: must be a finite number > 0")
        if not (isinstance(self.vo_fault_inflation, (int, float)) and math.isfinite(self.vo_fault_inflation)
                and self.vo_fault_inflation >= 1):
            raise ConfigError(f"DSL field 'vo_fault_inflation' = {self.vo_fault_inflation!r}: "
                              "must be a finite factor >= 1 (default 100)")

    @property
    def start_cov(self) -> np.ndarray:
        return np.diag([self.start_std_m ** 2, self.start_std_m ** 2, self.start_std_rad ** 2])


class DSLObserver:
    """DSL diagnoser beside any navigator (nav.types.Observer).

    vo, classifier: see `VisualOdometry`, `PlaceClassifier`. viewpoints: (n_cells, 2) or (n_cells, 3)
    mean training viewpoint per cell (x, y[, yaw]) in the world frame, m, NaN rows for cells without
    training images; only (x, y) is observed (h(x) = (x, y), DSL eq. (7)). start_pose (x, y, yaw)."""

    def __init__(self, vo: VisualOdometry, classifier: PlaceClassifier, viewpoints: np.ndarray,
                 grid: CellGrid, start_pose: np.ndarray, config: DSLConfig = DSLConfig()) -> None:
        vp = np.asarray(viewpoints, dtype=float)
        if vp.ndim != 2 or vp.shape[0] != grid.n_cells or vp.shape[1] not in (2, 3):
            raise ConfigError(
                f"DSL observer field 'viewpoints' has shape {vp.shape}, but the cell grid {grid.shape[0]} x "
                f"{grid.shape[1]} has {grid.n_cells} cells: pass one row (x, y[, yaw]) per cell of this grid, "
                f"shape ({grid.n_cells}, 2), NaN for cells without training images (or build the grid the "
                f"classifier was trained on)")
        self._vo, self._classifier, self.grid, self.config = vo, classifier, grid, config
        self._vp = vp[:, :2].copy()
        self._has_vp = np.all(np.isfinite(self._vp), axis=1)
        self._start = np.asarray(start_pose, dtype=float).reshape(-1)
        self._ekf = DSLFilter(config.ekf)
        self._ekf.reset(self._start, config.start_cov)  # ConfigError on a bad start pose
        self._diag = Diagnoser(config.diagnosis, config.ekf.R, grid)
        self._log: dict[str, list] = {"vo_increment": [], "vpr_xy": [], "ekf_x": [], "ekf_prior_x": [],
                                      "ekf_prior_P": [], "ekf_P_trace": []}
        self._k = 0
        self._last_vo = UNDETERMINED
        self._telemetry: dict[str, Any] = {}

    def _read_vo(self, frame: Frame) -> tuple[np.ndarray | None, bool]:
        """(increment or None, invalid?). None at the first frame is expected, not a fault."""
        out = self._vo(frame)
        if out is None:
            return None, self._k > 0
        u = np.asarray(out, dtype=float).reshape(-1)
        if u.shape != (3,) or not np.all(np.isfinite(u)):
            return None, self._k > 0
        return (u, False) if self._k > 0 else (None, False)  # the first frame's pose is the start pose

    def _read_vpr(self, frame: Frame) -> tuple[int, np.ndarray, str]:
        """(cell or -1, fix (x, y) or NaN, reason)."""
        cell, probs = self._classifier(frame)
        if probs is not None and np.ndim(probs) == 1 and len(probs) != self.grid.n_cells:
            raise ConfigError(f"DSL observer 'classifier' returned {len(probs)} class probabilities for a grid of "
                              f"{self.grid.n_cells} cells: use the classifier trained on this grid")
        if isinstance(cell, (bool, np.bool_)) or not isinstance(cell, (int, np.integer)):
            return -1, np.full(2, np.nan), "cell_not_an_integer"
        if not 0 <= cell < self.grid.n_cells:
            return -1, np.full(2, np.nan), "cell_outside_grid"
        if not self._has_vp[cell]:
            return -1, np.full(2, np.nan), "cell_without_viewpoints"
        return int(cell), self._vp[cell], "ok"

    def observe(self, frame: Frame) -> None:
        u, vo_invalid = self._read_vo(frame)
        if u is not None and not self._ekf.predict(u):  # DSL eqs. (8)-(9)
            u, vo_invalid = None, True
        x, P = self._ekf.x, self._ekf.P  # the prior: Sigma of eq. (12) (see nav.diagnosis)
        cell, z, reason = self._read_vpr(frame)
        flags = self._diag.step(u, cell, z, x, P, vo_invalid=vo_invalid)
        if cell >= 0 and not (self.config.gate_updates and flags.vpr_fault):
            self._ekf.update(z)  # DSL eqs. (10)-(11)
        if flags.vo_decisions:
            self._last_vo = int(self._diag.vo_state(flags.vo_decisions[-1].last))
        post = self._ekf.x
        log = self._log
        log["vo_increment"].append(u if u is not None else np.full(3, np.nan))
        log["vpr_xy"].append(z)
        log["ekf_x"].append(post)
        log["ekf_prior_x"].append(x)
        log["ekf_prior_P"].append(P)
        trace = float(np.trace(self._ekf.P))
        log["ekf_P_trace"].append(trace)
        self._telemetry = {
            "step": self._k, "x": float(post[0]), "y": float(post[1]), "yaw": float(post[2]), "P_trace": trace,
            "vpr_cell": cell, "vpr_reason": reason, "d_vpr": flags.d_vpr, "vpr_fault": flags.vpr_fault,
            "vpr_invalid": flags.vpr_invalid, "vo_invalid": flags.vo_invalid, "vo_fault": self._last_vo == FAULT,
            "vo_decided": bool(flags.vo_decisions), "fault": flags.vpr_fault or flags.vo_invalid,
        }
        self._k += 1

    def telemetry(self) -> dict[str, Any]:
        """The latest frame: EKF pose (x, y m, yaw rad) and P trace, VPR cell / reason / distance /
        fault, VO invalid, the latest decided VO verdict, and whether a VO window closed now."""
        return dict(self._telemetry)

    def finish(self) -> dict[str, Any]:
        """The DSL map (nav.diagnosis.DSLMap) and per-step arrays: "ekf_x" (online, vanilla unless
        gate_updates), "with_dsl_x" (the replay), the diagnosis records, the logged inputs."""
        rec = self._diag.records()
        cfg = self.config
        cells = map_cells(rec, self.grid, cfg.diagnosis)
        out: dict[str, Any] = {"map": dsl_map(cells, rec["vo_state"], rec["vpr_fault"], self.grid.n_cells,
                                              cfg.diagnosis), "map_cell": cells}
        out.update(rec)
        n = self._k
        out["vo_increment"] = np.asarray(self._log["vo_increment"], dtype=float).reshape(n, 3)
        out["vpr_xy"] = np.asarray(self._log["vpr_xy"], dtype=float).reshape(n, 2)
        out["ekf_x"] = np.asarray(self._log["ekf_x"], dtype=float).reshape(n, 3)
        out["ekf_prior_x"] = np.asarray(self._log["ekf_prior_x"], dtype=float).reshape(n, 3)
        out["ekf_prior_P"] = np.asarray(self._log["ekf_prior_P"], dtype=float).reshape(n, 3, 3)
        out["ekf_P_trace"] = np.asarray(self._log["ekf_P_trace"], dtype=float)
        out["with_dsl_x"] = with_dsl_path(out["vo_increment"], out["vpr_xy"], rec["vo_state"], rec["vpr_fault"],
                                          self._start, cfg)
        return out


def with_dsl_path(increments: np.ndarray, fixes: np.ndarray, vo_state: np.ndarray, vpr_fault: np.ndarray,
                  start_pose: np.ndarray, config: DSLConfig = DSLConfig()) -> np.ndarray:
    """The "with DSL" path (N, 3): the EKF replayed without the VPR fixes diagnosed faulty and with
    VO-faulty increments' covariance inflated (see the module note; an interpretation of DSL Sec. III)."""
    scale = np.where(np.asarray(vo_state) == FAULT, config.vo_fault_inflation, 1.0)
    xs, _ = run_filter(increments, fixes, start_pose, config.start_cov, config.ekf, vo_cov_scale=scale,
                       use_fix=~np.asarray(vpr_fault, dtype=bool))
    return xs
