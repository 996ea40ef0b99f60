"""DSL fault diagnosis (DSL Sec. II-D), online: VPR by a distance gate (eq. (12)), VO by sub-trajectories.

Positions are metres in the world frame; "VO distance" is the distance the VO itself reports
travelled (the sum of its increments' lengths), the only odometer a black-box deep SLAM has.

VPR diagnosis, every step with a VPR fix: d = distance between the fix and the EKF prior; a fault
if d > K_d. VO diagnosis, every K_t m of VO distance: K_w + 1 waypoints evenly spaced (in VO
distance) along the last K_t m; for each waypoint pair (i < j) the inconsistency
|d_VO(i, j) - d_VPR(i, j)| of the start-to-goal Euclidean distances, d_VO from VO dead reckoning
(integrated increments, not the EKF) and d_VPR between the VPR fixes; pairs whose ends VPR puts in
the same cell are skipped (non-informative); each waypoint's score is the median over the kept
pairs it belongs to; a fault if the score > K_d.

Readings of the paper, each marked at its line:
  * eq. (12) prints u_k (the VO output) where the text means the VPR fix, and says "the VO at
    time t" where it means the VPR: we gate the VPR fix.
  * Sigma = P: the covariance before the update (the EKF prior at this step).
  * K_d = 5 "(m)" on a unitless Mahalanobis distance: see `DiagnosisConfig.vpr_gate`.
  * "belongs to": a waypoint belongs to every pair whose sub-trajectory contains it (i <= w <= j,
    the Fig. 5 reading), or with `membership = "endpoints"` only to pairs it ends.
  * Windows are consecutive and do not overlap (triggered every K_t m, each K_t m long), so the
    waypoints lie on a fixed lattice of spacing K_t / K_w in VO distance: each is picked the step
    it is passed (O(1) per step, no trajectory buffer). A waypoint is the step nearest its lattice
    distance; its VPR fix is that step's (an invalid fix drops the waypoint's pairs).
  * Steps after the last complete window stay undetermined (the paper triggers only every K_t m).
  * The VO diagnosis uses the raw VPR fixes, including those the VPR diagnosis flags (the paper
    says nothing; dropping them would remove the reference exactly where a drifting VO makes the
    fixes look inconsistent). So a run of wrong fixes also makes the VO look faulty there.
  * Measured limit (tests/nav/test_diagnosis.py): with the paper's 30 m cells a cell-mean fix is up
    to ~15 m from the robot, more than K_d = 5 m, and the VO diagnosis flags ~88 % of the steps of a
    clean VO; with 10 m cells it flags none and finds a 1.5x drift. With 30 m cells, a slack for
    the fixes' resolution (`vo_slack_m`, not the paper's) over longer windows (K_t = 200 m) flags
    none of a clean VO and finds a 1.5x drift: the experiments' setting.
The diagnoser does not own the EKF (ARCHITECTURE.md's step(vo, vpr) -> (state, cov, flags)): the
DSL observer (nav/dsl.py) runs the EKF and hands the diagnoser its prior each step.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields
from functools import lru_cache
from typing import Literal, Mapping, get_args

import numpy as np

from nav.cells import CellGrid
from nav.ekf import mahalanobis, motion
from nav.errors import ConfigError

VprGate = Literal["mahalanobis", "euclidean", "innovation", "consensus", "cell"]
VoReference = Literal["all", "accepted"]
Membership = Literal["inside", "endpoints"]
StepRule = Literal["any", "both"]
MapCell = Literal["ekf", "vpr"]

UNDETERMINED, OK, FAULT = -1, 0, 1
"""A VO decision per waypoint / step: no informative pair, consistent, faulty."""


@dataclass(frozen=True)
class DiagnosisConfig:
    """DSL Sec. II-D parameters (K_d, K_t, K_w are the paper's) and the DSL map's thresholds."""

    K_d: float = 5.0
    """Fault threshold (DSL: "K_d = 5 (m)"), for the VPR gate (in the gate's units) and the VO score (m)."""
    vpr_gate: VprGate = "mahalanobis"
    """DSL eq. (12) states a Mahalanobis distance (unitless) and a threshold in metres; both can't hold.
    "mahalanobis" (default, eq. (12) literally): sqrt(r^T P_xy^-1 r), r = fix - EKF position, P_xy
    the prior's position block, against K_d unitless. With a confident filter (P_xy << R) this
    flags most clean fixes. "euclidean": |r| in metres against K_d m (the "(m)" reading).
    "innovation" (not the paper's): sqrt(r^T (P_xy + R)^-1 r), the standard chi gate, against K_d.
    "consensus" (not the paper's): sqrt(r^T R^-1 r) with r = fix - the median of the fixes of the
    last `consensus_m` m carried to this step by the VO (`ConsensusGate`), against K_d: the same
    5-sigma test, but against a reference the EKF's own errors cannot move. Gated against the EKF,
    a run of wrong fixes that the filter once followed makes every later right fix look wrong and
    the gated EKF never recovers (measured: test-2, 200 m off for the last 1.5 km).
    "cell" (not the paper's): the same consensus reference, and the fix is wrong when that
    reference lies more than K_d metres outside the square of the cell the classifier named
    (0 inside it): the fix is a cell, so it is tested as a cell, with K_d in metres as printed.
    The point gates above test the cell's mean with R = (30 m / sqrt(12))^2, so their 5-sigma
    radius (43 m) passes every confusion with a neighbouring cell (30 m, or 42 m diagonally),
    the most common confusion (measured: a cell whose frames the classifier got 8 % right had
    58 % of its wrong answers in such neighbours, and only 44 % of its steps were flagged). Needs
    the cell grid (`Diagnoser(cells=...)`)."""
    consensus_m: float = 50.0
    """The window of the "consensus" and "cell" gates' reference, m of VO distance (the paper's
    K_t: one sub-trajectory)."""
    consensus_min: int = 20
    """Fixes the "consensus" and "cell" gates need in their window; with fewer they gate like "innovation"."""
    vo_reference: VoReference = "all"
    """Which fixes the VO diagnosis compares the VO with: "all" valid fixes (default: the paper says
    nothing) or only those the VPR diagnosis "accepted" (not the paper's: a fix already diagnosed
    wrong is no reference; with "all", a shifted cell's wrong fixes make a healthy VO look faulty)."""
    K_t: float = 50.0
    """VO diagnosis period and sub-trajectory length, m of VO distance (DSL: K_t = 50 m)."""
    K_w: int = 10
    """Waypoint intervals per sub-trajectory; K_w + 1 waypoints (DSL: K_w = 10)."""
    membership: Membership = "inside"
    """Which pairs a waypoint's median runs over: "inside" = every pair i <= w <= j (Fig. 5),
    "endpoints" = pairs with i == w or j == w."""
    step_rule: StepRule = "any"
    """A step between waypoints w and w + 1 is a VO fault when "any" decided one of the two is
    (a drift entering between waypoints is caught from either side: recall first) or when "both"
    decided ones are (precision first). Two undetermined waypoints leave the step undetermined."""
    skip_same_cell: bool = True
    """DSL Sec. II-D: skip pairs whose ends VPR classifies into the same cell (non-informative)."""
    shift_fraction: float = 0.5
    """A cell is declared shifted when at least this fraction of its decided steps is faulty: a
    majority vote, so isolated false alarms in a healthy cell do not mark it (the paper gives none)."""
    min_steps: int = 10
    """Decided steps a cell needs before it can be declared shifted (a cell merely grazed is not judged)."""
    vo_slack_m: float = 0.0
    """Metres of each pair's inconsistency |d_VO - d_VPR| that the VPR fixes' own resolution explains,
    subtracted (floored at 0) before the median: score = median(max(0, |d_VO - d_VPR| - vo_slack_m)).
    0 (default) is DSL Sec. II-D as printed. Not the paper's: with 30 m cells a cell-mean fix is a
    ~8.7 m-std estimate of the position (EKFConfig.vpr_std_m = 30 / sqrt(12)), so d_VPR of a pair
    is off by ~sqrt(2) x 8.7 = 12.2 m rms for a perfect VO, and with slack 0 a perfect VO is
    flagged on most of its steps. `slack_for(vpr_std_m, z)` gives z standard deviations of that error."""
    map_cell: MapCell = "ekf"
    """Which cell a step is charged to: "ekf" (the prior estimate's cell: where the robot is, as
    DSL localises the region the robot drives through, and independent of the VPR under test) or
    "vpr" (the classifier's cell)."""

    def __post_init__(self) -> None:
        for name, kind in (("vpr_gate", VprGate), ("membership", Membership), ("step_rule", StepRule),
                           ("map_cell", MapCell), ("vo_reference", VoReference)):
            if getattr(self, name) not in get_args(kind):
                raise ConfigError(f"diagnosis field '{name}' = {getattr(self, name)!r}: use one of {get_args(kind)}")
        for name in ("K_d", "K_t"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
                raise ConfigError(f"diagnosis field '{name}' = {v!r}: must be a finite number > 0 (paper: 5, 50)")
        if not (isinstance(self.vo_slack_m, (int, float)) and math.isfinite(self.vo_slack_m) and self.vo_slack_m >= 0):
            raise ConfigError(f"diagnosis field 'vo_slack_m' = {self.vo_slack_m!r}: must be a finite number >= 0 m "
                              "(0: the paper's)")
        if not (isinstance(self.consensus_m, (int, float)) and math.isfinite(self.consensus_m) and self.consensus_m > 0):
            raise ConfigError(f"diagnosis field 'consensus_m' = {self.consensus_m!r}: must be a finite number > 0 m")
        for name, lo in (("K_w", 1), ("min_steps", 0), ("consensus_min", 1)):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= lo):
                raise ConfigError(f"diagnosis field '{name}' = {v!r}: must be an integer >= {lo}")
        if not (isinstance(self.shift_fraction, (int, float)) and 0 < self.shift_fraction <= 1):
            raise ConfigError(f"diagnosis field 'shift_fraction' = {self.shift_fraction!r}: must be in (0, 1]")


def slack_for(vpr_std_m: float, z: float = 2.0) -> float:
    """`DiagnosisConfig.vo_slack_m` for VPR fixes of isotropic std `vpr_std_m` (m): z standard
    deviations of the error of a distance between two independent fixes, z sqrt(2) vpr_std_m."""
    return float(z * math.sqrt(2.0) * vpr_std_m)


def vpr_distance(z: np.ndarray, x: np.ndarray, P: np.ndarray, R: np.ndarray | None, gate: VprGate) -> float:
    """Distance of the VPR fix z (x, y) from the EKF prior (x (3,), P (3, 3)) for `gate` (see
    `DiagnosisConfig.vpr_gate`); NaN when z is not finite."""
    z = np.asarray(z, dtype=float)
    if not np.all(np.isfinite(z)):
        return math.nan
    if gate == "euclidean":
        return float(math.hypot(z[0] - x[0], z[1] - x[1]))
    if gate == "consensus":  # the reference x is the consensus (ConsensusGate): only R weighs the residual
        return mahalanobis(z, x[:2], R)
    if gate == "mahalanobis":
        return mahalanobis(z, x[:2], P[:2, :2])  # DSL eq. (12), Sigma = P (prior)
    return mahalanobis(z, x[:2], P[:2, :2] + R)


def distance_outside(rect: tuple[float, float, float, float], xy: np.ndarray) -> float:
    """Distance (m) from the point xy to the rectangle (x0, y0, x1, y1); 0 inside it."""
    x0, y0, x1, y1 = rect
    dx = max(x0 - float(xy[0]), 0.0, float(xy[0]) - x1)
    dy = max(y0 - float(xy[1]), 0.0, float(xy[1]) - y1)
    return float(math.hypot(dx, dy))


@lru_cache(maxsize=8)
def _pairs(K_w: int, membership: Membership) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Waypoint pairs (i < j) of one window and the (K_w + 1, n_pairs) membership matrix."""
    i, j = np.triu_indices(K_w + 1, k=1)  # (K_w + 1) K_w / 2 sub-trajectories (DSL Sec. II-D)
    w = np.arange(K_w + 1)[:, None]
    member = (w >= i) & (w <= j) if membership == "inside" else (w == i) | (w == j)
    return i, j, member


def waypoint_scores(vo_xy: np.ndarray, ref_xy: np.ndarray, ref_cell: np.ndarray | None,
                    membership: Membership = "inside", slack_m: float = 0.0) -> np.ndarray:
    """Score (m) of each of the K_w + 1 waypoints of one window: the median of
    max(0, |d_VO - d_ref| - slack_m) over the informative pairs it belongs to; NaN when it belongs
    to none (undetermined).

    vo_xy, ref_xy: (K_w + 1, 2) VO dead-reckoning and reference (VPR) positions, m; a NaN ref row
    drops its pairs. ref_cell: (K_w + 1,) cells; pairs with equal cells >= 0 are skipped; None: no skip."""
    vo_xy, ref_xy = np.asarray(vo_xy, dtype=float), np.asarray(ref_xy, dtype=float)
    i, j, member = _pairs(len(vo_xy) - 1, membership)
    d_vo = np.hypot(*(vo_xy[j] - vo_xy[i]).T)  # start-to-goal distance by VO
    d_ref = np.hypot(*(ref_xy[j] - ref_xy[i]).T)  # ... and by VPR
    bad = ~np.isfinite(d_ref)
    if ref_cell is not None:
        c = np.asarray(ref_cell)
        bad |= (c[i] == c[j]) & (c[i] >= 0)  # DSL Sec. II-D: same place class at both ends
    incons = np.where(member & ~bad, np.maximum(np.abs(d_vo - d_ref) - slack_m, 0.0), np.nan)
    # A median per row ignoring NaN without np.nanmedian's all-NaN warnings: NaN sorts last.
    srt = np.sort(incons, axis=1)
    n = np.sum(np.isfinite(srt), axis=1)
    rows = np.arange(len(srt))
    a = srt[rows, np.maximum((n - 1) // 2, 0)]
    b = srt[rows, np.minimum(n // 2, srt.shape[1] - 1)]
    med = np.where(n % 2 == 1, a, 0.5 * (a + b))
    return np.where(n > 0, med, np.nan)


def segment_decisions(scores: np.ndarray, K_d: float, rule: StepRule) -> np.ndarray:
    """Decision (FAULT / OK / UNDETERMINED) of each of the K_w segments between consecutive waypoints."""
    dec = np.where(np.isnan(scores), UNDETERMINED, np.where(scores > K_d, FAULT, OK))  # DSL: score > K_d
    a, b = dec[:-1], dec[1:]
    known_a, known_b = a != UNDETERMINED, b != UNDETERMINED
    if rule == "any":
        fault = (a == FAULT) | (b == FAULT)
    else:
        fault = ((a == FAULT) | ~known_a) & ((b == FAULT) | ~known_b) & (known_a | known_b)
    return np.where(fault, FAULT, np.where(known_a | known_b, OK, UNDETERMINED)).astype(np.int8)


@dataclass(frozen=True)
class VODecision:
    """A window's verdict: steps first..last (inclusive, step indices) get `steps` (FAULT / OK /
    UNDETERMINED each); `scores` (K_w + 1,) m and `waypoint_steps` (K_w + 1,) for inspection."""

    first: int
    last: int
    steps: np.ndarray
    scores: np.ndarray
    waypoint_steps: np.ndarray


class VODiagnoser:
    """DSL Sec. II-D VO diagnosis as a stream: feed each step's VO increment and reference fix;
    a `VODecision` comes back each time a K_t m window completes. O(K_w) memory; no per-step buffer."""

    def __init__(self, config: DiagnosisConfig = DiagnosisConfig()) -> None:
        self.config = config
        self._spacing = config.K_t / config.K_w
        self._k = 0  # index of the next step
        self._s = 0.0  # VO distance, m
        self._pose = np.zeros(3)  # VO dead reckoning from its own start pose (distances are all we use)
        self._m = 1  # index of the next lattice point (distance m * spacing)
        self._prev: tuple | None = None
        self._wps: list[tuple] = []
        self._first_undecided = 0

    def step(self, increment: np.ndarray | None, ref_xy: np.ndarray, ref_cell: int | None) -> list[VODecision]:
        """increment: VO (dx, dy, dyaw) into this step (robot frame; None / non-finite: no motion
        known); ref_xy: the step's VPR fix (x, y) m, NaN if none; ref_cell: its cell (None: no
        same-cell skip). Returns the windows completed by this step (usually none, at most one
        unless a single step spans more than K_t / K_w m)."""
        if increment is not None:
            u = np.asarray(increment, dtype=float)
            if np.all(np.isfinite(u)):
                self._pose = motion(self._pose, u)  # VO dead reckoning, the EKF's f without its fusion
                self._s += math.hypot(float(u[0]), float(u[1]))
        rec = (self._k, self._s, self._pose[:2], np.asarray(ref_xy, dtype=float),
               -1 if ref_cell is None else int(ref_cell))
        self._k += 1
        out: list[VODecision] = []
        if self._prev is None:
            self._wps = [rec]  # the first waypoint: the first step, at VO distance 0
        else:
            while self._s >= self._m * self._spacing:
                target = self._m * self._spacing
                self._wps.append(self._prev if target - self._prev[1] < self._s - target else rec)
                self._m += 1
                if len(self._wps) == self.config.K_w + 1:
                    out.append(self._decide())
                    self._wps = [self._wps[-1]]
        self._prev = rec
        return out

    def _decide(self) -> VODecision:
        cfg = self.config
        wp_steps = np.array([w[0] for w in self._wps])
        cells = np.array([w[4] for w in self._wps]) if cfg.skip_same_cell else None
        scores = waypoint_scores(np.array([w[2] for w in self._wps]), np.array([w[3] for w in self._wps]),
                                 cells, cfg.membership, cfg.vo_slack_m)
        seg = segment_decisions(scores, cfg.K_d, cfg.step_rule)
        first, last = self._first_undecided, int(wp_steps[-1])
        # step k in (wp_j, wp_j+1] belongs to segment j; the run's first step to segment 0
        j = np.clip(np.searchsorted(wp_steps, np.arange(first, last + 1), side="left") - 1, 0, cfg.K_w - 1)
        self._first_undecided = last + 1
        return VODecision(first, last, seg[j], scores, wp_steps)


def vo_diagnose_log(increments: np.ndarray, ref_xy: np.ndarray, ref_cell: np.ndarray | None,
                    config: DiagnosisConfig = DiagnosisConfig()) -> np.ndarray:
    """VO decision (FAULT / OK / UNDETERMINED) of every step of a logged run: increments (N, 3)
    (row 0 ignored; a NaN row later is a VO failure, FAULT), reference fixes (N, 2) m, their cells
    (N,) or None (no same-cell skip). With ref_xy = the true positions this is DSL Sec. III's
    ground truth for the VO diagnosis."""
    inc, ref = np.asarray(increments, dtype=float), np.asarray(ref_xy, dtype=float)
    n = len(inc)
    if inc.shape != (n, 3) or ref.shape != (n, 2) or (ref_cell is not None and np.shape(ref_cell) != (n,)):
        raise ConfigError(f"vo_diagnose_log: increments must be (N, 3), ref_xy (N, 2), ref_cell (N,) or None; "
                          f"got {inc.shape}, {ref.shape}, {None if ref_cell is None else np.shape(ref_cell)}")
    invalid = ~np.all(np.isfinite(inc), axis=1)
    invalid[:1] = False
    state = np.full(n, UNDETERMINED, dtype=np.int8)
    vo = VODiagnoser(config)
    for k in range(n):
        for dec in vo.step(inc[k] if k > 0 else None, ref[k], None if ref_cell is None else int(ref_cell[k])):
            state[dec.first:dec.last + 1] = dec.steps
    state[invalid] = FAULT
    return state


@dataclass(frozen=True)
class StepFlags:
    """The diagnosis of one step. d_vpr in the gate's units (NaN without a valid fix)."""

    d_vpr: float
    vpr_fault: bool
    vpr_invalid: bool
    vo_invalid: bool
    vo_decisions: list[VODecision]


class ConsensusGate:
    """The reference of the "consensus" and "cell" VPR gates: the fixes of the last `window_m` m of VO distance,
    each carried to the current step by the VO's own motion since it was taken (dead reckoning,
    rotated into the world by the EKF heading), and their coordinate-wise median. Every valid fix
    enters, whatever its verdict, so the reference never depends on earlier decisions."""

    def __init__(self, window_m: float, min_fixes: int) -> None:
        self.window_m, self.min_fixes = window_m, min_fixes
        self._pose = np.zeros(3)  # VO dead reckoning in its own frame
        self._s = 0.0
        self._fixes: deque[tuple[float, np.ndarray, np.ndarray]] = deque()  # (VO distance, VO xy, fix xy)

    def step(self, increment: np.ndarray | None) -> None:
        """Advance by the VO increment into this step (None: no motion known)."""
        if increment is not None:
            u = np.asarray(increment, dtype=float)
            if np.all(np.isfinite(u)):
                self._pose = motion(self._pose, u)
                self._s += math.hypot(float(u[0]), float(u[1]))
        while self._fixes and self._s - self._fixes[0][0] > self.window_m:
            self._fixes.popleft()

    def reference(self, world_yaw: float) -> np.ndarray | None:
        """The median carried fix (x, y) m for the robot now, or None with fewer than min_fixes."""
        if len(self._fixes) < self.min_fixes:
            return None
        rot = float(world_yaw) - float(self._pose[2])  # VO frame -> world
        c, s = math.cos(rot), math.sin(rot)
        d = self._pose[:2] - np.array([f[1] for f in self._fixes])  # VO displacement since each fix
        carried = np.array([f[2] for f in self._fixes]) + d @ np.array([[c, s], [-s, c]])
        return np.median(carried, axis=0)

    def add(self, fix: np.ndarray) -> None:
        """Remember this step's valid fix (after it was judged)."""
        self._fixes.append((self._s, self._pose[:2].copy(), np.asarray(fix, dtype=float).copy()))


class Diagnoser:
    """Both DSL diagnoses, step by step, and the per-step record the DSL map is built from.

    obs_cov: the EKF's R (2 x 2, m^2), needed by the "innovation", "consensus" and "cell" gates.
    cells: the place-cell grid, needed by the "cell" gate."""

    def __init__(self, config: DiagnosisConfig = DiagnosisConfig(), obs_cov: np.ndarray | None = None,
                 cells: CellGrid | None = None) -> None:
        if config.vpr_gate in ("innovation", "consensus", "cell") and obs_cov is None:
            raise ConfigError(f"diagnosis: vpr_gate {config.vpr_gate!r} needs the EKF's observation covariance: "
                              "pass obs_cov=EKFConfig(...).R")
        if config.vpr_gate == "cell" and cells is None:
            raise ConfigError("diagnosis: vpr_gate 'cell' needs the place-cell grid: pass cells=CellGrid(...)")
        self.config = config
        self._R = None if obs_cov is None else np.asarray(obs_cov, dtype=float)
        self._cells = cells
        self.vo = VODiagnoser(config)
        self._consensus = ConsensusGate(config.consensus_m, config.consensus_min) \
            if config.vpr_gate in ("consensus", "cell") else None
        self._rec: dict[str, list] = {k: [] for k in RECORD_KEYS}

    def step(self, vo_increment: np.ndarray | None, vpr_cell: int, vpr_xy: np.ndarray,
             ekf_state: np.ndarray, ekf_cov: np.ndarray, vo_invalid: bool = False) -> StepFlags:
        """One step: the VO increment into it (None at the first step), the classifier's cell
        (-1 when unusable) and fix (x, y) m (NaN when unusable), the EKF prior (3,), (3, 3) at this
        step, and whether the VO output was invalid (recorded as a VO fault of this step)."""
        cfg, rec = self.config, self._rec
        xy = np.asarray(vpr_xy, dtype=float)
        invalid = vpr_cell < 0 or not np.all(np.isfinite(xy))
        gate, ref = cfg.vpr_gate, np.asarray(ekf_state, dtype=float)
        if self._consensus is not None:
            self._consensus.step(None if vo_invalid else vo_increment)
            c = self._consensus.reference(float(ref[2]))
            if c is not None:
                ref = np.array([c[0], c[1], ref[2]])
            else:  # too few fixes in the window yet: gate against the EKF
                gate = "innovation"
        if invalid:
            d = math.nan
        elif gate == "cell":
            d = distance_outside(self._cells.rect(int(vpr_cell)), ref[:2])
        else:
            d = vpr_distance(xy, ref, ekf_cov, self._R, gate)
        fault = invalid or d > cfg.K_d  # DSL eq. (12): fault if d(k) > K_d; an unusable fix is a fault too
        if self._consensus is not None and not invalid:
            self._consensus.add(xy)
        use = not invalid and not (cfg.vo_reference == "accepted" and fault)
        decisions = self.vo.step(None if vo_invalid else vo_increment, xy if use else np.full(2, np.nan),
                                 vpr_cell if use else None)
        rec["d_vpr"].append(d)
        rec["vpr_fault"].append(fault)
        rec["vpr_invalid"].append(invalid)
        rec["vo_invalid"].append(bool(vo_invalid))
        rec["vo_state"].append(FAULT if vo_invalid else UNDETERMINED)
        rec["ekf_xy"].append((float(ekf_state[0]), float(ekf_state[1])))
        rec["vpr_cell"].append(int(vpr_cell))
        for dec in decisions:
            states = rec["vo_state"]
            for k, v in zip(range(dec.first, dec.last + 1), dec.steps.tolist()):
                if not rec["vo_invalid"][k]:
                    states[k] = v
        return StepFlags(d, fault, invalid, bool(vo_invalid), decisions)

    def vo_state(self, k: int) -> int:
        """The VO decision of step k so far (FAULT / OK / UNDETERMINED)."""
        return self._rec["vo_state"][k]

    def records(self) -> dict[str, np.ndarray]:
        """Per-step arrays (length = steps so far), keys `RECORD_KEYS`."""
        return {k: np.asarray(v) for k, v in self._rec.items()}


RECORD_KEYS = ("d_vpr", "vpr_fault", "vpr_invalid", "vo_invalid", "vo_state", "ekf_xy", "vpr_cell")
"""What `Diagnoser.records` holds per step: the VPR distance, its fault and invalid flags, the VO
invalid flag, the VO decision (FAULT / OK / UNDETERMINED), the EKF prior position (m), the VPR cell."""


@dataclass(frozen=True)
class DSLMap:
    """Per cell (arrays indexed by cell): steps charged to it, decided steps and faulty fractions
    (NaN where nothing was decided) for VO, VPR and combined (over every step, as VPR decides each;
    faulty in either; an undetermined VO counts as not faulty), and the
    cells declared shifted (fraction >= shift_fraction with >= min_steps decided steps)."""

    n_steps: np.ndarray
    vo_decided: np.ndarray
    vo_fraction: np.ndarray
    vpr_decided: np.ndarray
    vpr_fraction: np.ndarray
    decided: np.ndarray
    fraction: np.ndarray
    shifted: np.ndarray
    shifted_vo: np.ndarray
    shifted_vpr: np.ndarray

    def as_dict(self) -> dict[str, list]:
        return {f.name: getattr(self, f.name).tolist() for f in fields(self)}


def dsl_map(cells: np.ndarray, vo_state: np.ndarray, vpr_fault: np.ndarray, n_cells: int,
            config: DiagnosisConfig = DiagnosisConfig()) -> DSLMap:
    """The DSL map from per-step cells (-1: outside the grid, not counted), VO decisions and VPR
    faults (every step has a VPR decision: an unusable fix is a fault)."""
    cells = np.asarray(cells, dtype=int)
    vo_state, vpr_fault = np.asarray(vo_state), np.asarray(vpr_fault, dtype=bool)
    inside = (cells >= 0) & (cells < n_cells)
    c = cells[inside]

    def count(mask: np.ndarray) -> np.ndarray:
        return np.bincount(c[mask[inside]], minlength=n_cells).astype(int)

    def frac(num: np.ndarray, den: np.ndarray) -> np.ndarray:
        return np.where(den > 0, num / np.maximum(den, 1), np.nan)

    ones = np.ones(len(cells), dtype=bool)
    vo_dec, vo_bad = count(vo_state != UNDETERMINED), count(vo_state == FAULT)
    vpr_dec, vpr_bad = count(ones), count(vpr_fault)
    bad = count(vpr_fault | (vo_state == FAULT))
    vo_f, vpr_f, f = frac(vo_bad, vo_dec), frac(vpr_bad, vpr_dec), frac(bad, vpr_dec)

    def shifted(fr: np.ndarray, dec: np.ndarray) -> np.ndarray:
        return (dec >= max(config.min_steps, 1)) & (np.nan_to_num(fr, nan=0.0) >= config.shift_fraction)

    return DSLMap(count(ones), vo_dec, vo_f, vpr_dec, vpr_f, vpr_dec, f,
                  shifted(f, vpr_dec), shifted(vo_f, vo_dec), shifted(vpr_f, vpr_dec))


def map_cells(records: Mapping[str, np.ndarray], grid: CellGrid, config: DiagnosisConfig) -> np.ndarray:
    """The cell each step is charged to (`DiagnosisConfig.map_cell`); -1 outside the grid."""
    if config.map_cell == "vpr":
        return np.asarray(records["vpr_cell"], dtype=int)
    return grid.cell_of(np.asarray(records["ekf_xy"], dtype=float).reshape(-1, 2))


def diagnose(log: Mapping[str, np.ndarray], grid: CellGrid, config: DiagnosisConfig = DiagnosisConfig(),
             obs_cov: np.ndarray | None = None) -> tuple[dict[str, np.ndarray], DSLMap]:
    """Offline DSL over a logged run: `log` holds per step "vo_increment" (N, 3; NaN rows: invalid,
    row 0 ignored), "vpr_cell" (N,), "vpr_xy" (N, 2) and the EKF prior "ekf_x" (N, 3), "ekf_P"
    (N, 3, 3). Returns the per-step records and the DSL map."""
    inc, cell = np.asarray(log["vo_increment"], dtype=float), np.asarray(log["vpr_cell"], dtype=int)
    xy, X, P = np.asarray(log["vpr_xy"], dtype=float), np.asarray(log["ekf_x"]), np.asarray(log["ekf_P"])
    n = len(inc)
    if inc.shape != (n, 3) or cell.shape != (n,) or xy.shape != (n, 2) or X.shape != (n, 3) or P.shape != (n, 3, 3):
        raise ConfigError("diagnose: log arrays must be vo_increment (N, 3), vpr_cell (N,), vpr_xy (N, 2), "
                          f"ekf_x (N, 3), ekf_P (N, 3, 3); got {inc.shape}, {cell.shape}, {xy.shape}, "
                          f"{X.shape}, {P.shape}")
    diag = Diagnoser(config, obs_cov, grid)
    for k in range(n):
        bad_vo = k > 0 and not np.all(np.isfinite(inc[k]))
        diag.step(inc[k] if k > 0 else None, int(cell[k]), xy[k], X[k], P[k], vo_invalid=bad_vo)
    rec = diag.records()
    return rec, dsl_map(map_cells(rec, grid, config), rec["vo_state"], rec["vpr_fault"], grid.n_cells, config)
