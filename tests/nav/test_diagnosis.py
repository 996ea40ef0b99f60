"""DSL Sec. II-D diagnosis: the sub-trajectory scores by hand, the streaming windows, and detection
of injected VO drift and wrong VPR cells on a synthetic 600 m loop. `loop`, `increments`,
`viewpoints` and `drive` are the synthetic drive the DSL observer's tests share."""
import math
from dataclasses import replace

import numpy as np
import pytest

from nav.cells import CellGrid
from nav.diagnosis import (FAULT, OK, UNDETERMINED, Diagnoser, DiagnosisConfig, VODiagnoser, diagnose,
                           distance_outside, dsl_map, segment_decisions, slack_for, vo_diagnose_log, waypoint_scores)
from nav.ekf import DSLFilter, EKFConfig
from nav.errors import ConfigError

STEP_M = 0.3  # 5 Hz observers at 1.5 m/s


def loop(width: float = 200.0, height: float = 100.0, step: float = STEP_M) -> tuple[np.ndarray, np.ndarray]:
    """A rectangular loop from (0, 0), counter-clockwise: distance (N,) m and true poses (N, 3)."""
    corners = np.array([[0, 0], [width, 0], [width, height], [0, height], [0, 0]], dtype=float)
    seg = np.diff(corners, axis=0)
    length = np.hypot(*seg.T)
    cum = np.r_[0.0, np.cumsum(length)]
    s = np.arange(0.0, cum[-1], step)
    i = np.searchsorted(cum, s, side="right") - 1
    xy = corners[i] + (s - cum[i])[:, None] * seg[i] / length[i, None]
    return s, np.c_[xy, np.arctan2(seg[i, 1], seg[i, 0])]


def increments(pose: np.ndarray) -> np.ndarray:
    """True VO increments (N, 3), robot frame at the previous pose; row 0 NaN (no previous frame)."""
    d = np.diff(pose, axis=0)
    c, s = np.cos(pose[:-1, 2]), np.sin(pose[:-1, 2])
    dyaw = (d[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return np.r_[np.full((1, 3), np.nan), np.c_[c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], dyaw]]


def viewpoints(grid: CellGrid, xy: np.ndarray) -> np.ndarray:
    """Mean training viewpoint per cell (n_cells, 2), NaN for cells the training drive never entered."""
    cells = grid.cell_of(xy)
    out = np.full((grid.n_cells, 2), np.nan)
    for c in np.unique(cells[cells >= 0]):
        out[c] = xy[cells == c].mean(axis=0)
    return out


def grid_for(size: float) -> CellGrid:
    n = int(math.ceil(260.0 / size))
    return CellGrid((-15.0, -15.0), (n, n), size)


def drive(seed: int, size: float = 30.0, drift: tuple[float, float] | None = None, scale: float = 1.5,
          wrong: tuple[int, int] | None = None, wrong_dx_cells: int = 3) -> dict:
    """The loop seen by a VO (truth + 1 cm / 0.002 rad noise, `scale` x its translation over the
    `drift` stretch of distance) and a classifier (the true cell, but `wrong_dx_cells` cells to the
    +x over steps `wrong` = [a, b))."""
    rng = np.random.default_rng(seed)
    s, pose = loop()
    grid = grid_for(size)
    inc = increments(pose)
    vo = inc.copy()
    if drift is not None:
        vo[1:, :2] *= np.where((s[1:] >= drift[0]) & (s[1:] < drift[1]), scale, 1.0)[:, None]
    vo[1:, :2] += rng.normal(0, 0.01, (len(s) - 1, 2))
    vo[1:, 2] += rng.normal(0, 0.002, len(s) - 1)
    table = viewpoints(grid, pose[:, :2])
    cells = grid.cell_of(pose[:, :2])
    if wrong is not None:
        cells[wrong[0]:wrong[1]] += wrong_dx_cells  # stays in the same row of the grid
    return {"s": s, "pose": pose, "grid": grid, "vo": vo, "cells": cells, "table": table, "fix": table[cells]}


def run_online(d: dict, config: DiagnosisConfig) -> tuple[Diagnoser, dict]:
    """EKF + Diagnoser over a synthetic drive, as the DSL observer runs them; also logs the priors."""
    ekf_cfg = EKFConfig(vpr_std_m=d["grid"].size / math.sqrt(12))
    ekf = DSLFilter(ekf_cfg)
    ekf.reset(d["pose"][0], np.diag([1.0, 1.0, 0.0025]))
    diag = Diagnoser(config, ekf_cfg.R)
    log = {"vo_increment": d["vo"], "vpr_cell": d["cells"], "vpr_xy": d["fix"], "ekf_x": [], "ekf_P": []}
    for k in range(len(d["s"])):
        if k:
            ekf.predict(d["vo"][k])
        log["ekf_x"].append(ekf.x)
        log["ekf_P"].append(ekf.P)
        diag.step(d["vo"][k] if k else None, int(d["cells"][k]), d["fix"][k], ekf.x, ekf.P)
        ekf.update(d["fix"][k])
    return diag, {k: np.asarray(v) for k, v in log.items()}


def test_waypoint_scores_match_the_hand_computation():
    vo = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])
    ref = np.array([[0.0, 0.0], [10.0, 0.0], [30.0, 0.0]])
    # pairs (0,1): |10 - 10| = 0; (0,2): |20 - 30| = 10; (1,2): |10 - 20| = 10
    np.testing.assert_allclose(waypoint_scores(vo, ref, None, "inside"), [5.0, 10.0, 10.0])
    np.testing.assert_allclose(waypoint_scores(vo, ref, None, "endpoints"), [5.0, 5.0, 10.0])
    # same cell at both ends of (0,1): skipped
    np.testing.assert_allclose(waypoint_scores(vo, ref, np.array([4, 4, 7]), "inside"), [10.0, 10.0, 10.0])
    # every pair non-informative: undetermined
    assert np.all(np.isnan(waypoint_scores(vo, ref, np.array([4, 4, 4]), "inside")))
    # an unusable fix drops its pairs: only (0,1) is left
    ref_nan = ref.copy()
    ref_nan[2] = np.nan
    scores = waypoint_scores(vo, ref_nan, None, "endpoints")
    np.testing.assert_allclose(scores[:2], [0.0, 0.0])
    assert np.isnan(scores[2])


def test_segment_decisions_follow_the_step_rule():
    scores = np.array([np.nan, 6.0, 1.0, np.nan, np.nan])  # U, F, O, U, U against K_d = 5
    np.testing.assert_array_equal(segment_decisions(scores, 5.0, "any"), [FAULT, FAULT, OK, UNDETERMINED])
    np.testing.assert_array_equal(segment_decisions(scores, 5.0, "both"), [FAULT, OK, OK, UNDETERMINED])


def test_windows_close_every_K_t_metres_of_vo_distance_and_decide_each_step_once():
    vo = VODiagnoser(DiagnosisConfig())
    n = 700  # 0.3 m steps: 209.7 m, four windows
    decided = []
    for k in range(n):
        inc = None if k == 0 else np.array([STEP_M, 0.0, 0.0])
        for dec in vo.step(inc, np.array([k * STEP_M, 0.0]), k // 100):
            decided.append(dec)
            gaps = np.diff(dec.waypoint_steps) * STEP_M
            assert np.all(np.abs(gaps - 5.0) <= STEP_M)  # K_t / K_w = 5 m apart
            assert dec.last == k or dec.last == k - 1  # decided when the window's last waypoint is passed
    assert len(decided) == 4
    covered = np.concatenate([np.arange(d.first, d.last + 1) for d in decided])
    np.testing.assert_array_equal(covered, np.arange(len(covered)))
    assert covered[-1] * STEP_M == pytest.approx(200.0, abs=STEP_M)
    assert all(np.all(d.steps == OK) for d in decided)  # VO = truth: consistent everywhere


def test_vo_diagnosis_flags_an_injected_drift_and_nothing_else():
    """VO 1.5x long over [265, 365) m of a 600 m loop, VPR resolving 10 m cells. Tolerance: >= 80 % of
    the drift's steps flagged, no flag further than K_t = 50 m outside it. (With the paper's 30 m
    cells, cell-mean fixes are off by up to 15 m > K_d: see the next test.)"""
    for seed in range(3):
        d = drive(seed, size=10.0, drift=(265.0, 365.0))
        diag, _ = run_online(d, DiagnosisConfig(vpr_gate="innovation"))
        state, s = diag.records()["vo_state"], d["s"]
        in_drift = (s >= 265.0) & (s < 365.0)
        assert np.mean(state[in_drift] == FAULT) >= 0.8
        flagged = s[state == FAULT]
        assert flagged.min() >= 265.0 - 50.0 and flagged.max() < 365.0 + 50.0
        assert np.mean(state[s < 550.0] == UNDETERMINED) == 0.0  # every complete window decides


def test_vo_diagnosis_with_30m_cells_cannot_tell_a_clean_vo_from_a_drift():
    """A measured limit of the paper's parameters: 30 m cells quantise the fixes by up to +-15 m, so
    |d_VO - d_VPR| exceeds K_d = 5 m on most clean sub-trajectories (~88 % of clean steps flagged)."""
    d = drive(0, size=30.0)
    diag, _ = run_online(d, DiagnosisConfig(vpr_gate="innovation"))
    assert np.mean(diag.records()["vo_state"][d["s"] < 550.0] == FAULT) > 0.5


def test_slack_is_subtracted_from_each_pair_before_the_median():
    vo = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])
    ref = np.array([[0.0, 0.0], [10.0, 0.0], [30.0, 0.0]])
    # pairs |d_VO - d_ref| = 0, 10, 10; slack 4: 0, 6, 6; slack 12: all 0
    np.testing.assert_allclose(waypoint_scores(vo, ref, None, "inside", slack_m=4.0), [3.0, 6.0, 6.0])
    np.testing.assert_allclose(waypoint_scores(vo, ref, None, "inside", slack_m=12.0), [0.0, 0.0, 0.0])
    assert slack_for(30.0 / math.sqrt(12.0), 1.0) == pytest.approx(12.247, abs=1e-3)


def test_with_30m_cells_a_resolution_slack_and_long_windows_find_a_drift_and_nothing_else():
    """The experiments' departure (sim.dsl_experiments.EXPERIMENT_DIAGNOSIS): slack = 1 std of a
    two-fix distance, K_t = 200 m. VO 1.5x long over [200, 400) m of the 600 m loop: >= 80 % of the
    drift's steps flagged, none more than 100 m from it; a clean VO: no step flagged."""
    cfg = DiagnosisConfig(vpr_gate="innovation", K_t=200.0, vo_slack_m=slack_for(30.0 / math.sqrt(12.0), 1.0))
    for seed in range(3):
        d = drive(seed, size=30.0, drift=(200.0, 400.0))
        state, s = run_online(d, cfg)[0].records()["vo_state"], d["s"]
        assert np.mean(state[(s >= 200.0) & (s < 400.0)] == FAULT) >= 0.8
        assert not np.any(state[(s < 100.0) | (s >= 500.0)] == FAULT)
        clean = drive(seed, size=30.0)
        assert not np.any(run_online(clean, cfg)[0].records()["vo_state"] == FAULT)


def _gated_run(d: dict, config: DiagnosisConfig, start_offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An EKF that applies only the fixes the diagnosis accepts (DSLConfig.gate_updates), started
    `start_offset` m from the true start: (per-step faults, per-step position error m)."""
    ekf_cfg = EKFConfig(vpr_std_m=d["grid"].size / math.sqrt(12))
    ekf = DSLFilter(ekf_cfg)
    start = d["pose"][0].copy()
    start[:2] += start_offset
    ekf.reset(start, np.diag([1.0, 1.0, 0.0025]))
    diag = Diagnoser(config, ekf_cfg.R, d["grid"])
    err = []
    for k in range(len(d["s"])):
        if k:
            ekf.predict(d["vo"][k])
        if not diag.step(d["vo"][k] if k else None, int(d["cells"][k]), d["fix"][k], ekf.x, ekf.P).vpr_fault:
            ekf.update(d["fix"][k])
        err.append(float(np.hypot(*(ekf.x[:2] - d["pose"][k, :2]))))
    return diag.records()["vpr_fault"], np.asarray(err)


def test_consensus_gate_lets_a_lost_gated_filter_recover_where_the_innovation_gate_locks_it_out():
    """A gated EKF started 60 m from the robot (right fixes, 30 m cells): gated against the EKF
    (innovation) every right fix looks wrong until its own uncertainty has grown (measured: lost
    for ~170 m); gated against the fixes' own consensus it is within 15 m from 30 m on and within
    10 m from 150 m on."""
    d = drive(0, size=30.0)
    offset = np.array([0.0, 60.0])
    s = d["s"]
    faults, err = _gated_run(d, DiagnosisConfig(vpr_gate="innovation"), offset)
    assert np.min(err[s < 150.0]) > 50.0 and faults[s < 150.0].mean() > 0.95
    faults, err = _gated_run(d, DiagnosisConfig(vpr_gate="consensus"), offset)
    assert np.max(err[s >= 30.0]) < 15.0 and np.max(err[s >= 150.0]) < 10.0
    assert faults[s >= 150.0].mean() < 0.02


def test_consensus_gate_flags_a_wrong_cell_three_cells_away_and_nothing_else():
    d = drive(1, wrong=(100, 120))  # 20 steps (6 m), fixes 90 m off
    faults, err = _gated_run(d, DiagnosisConfig(vpr_gate="consensus"), np.zeros(2))
    assert np.all(faults[100:120])
    assert faults[:100].mean() == 0.0 and faults[120:].mean() == 0.0
    assert np.max(err) < 15.0


def test_cell_gate_flags_a_neighbouring_cell_that_the_point_gates_let_through():
    """Fixes one cell over (30 m) for 40 steps in the middle of a cell: inside the consensus gate's
    5-sigma radius (43 m with 30 m cells), so it lets most through (measured: flags 22-25 %); the
    cell gate, which asks whether the consensus lies more than K_d = 5 m outside the named cell,
    flags all of them, and neither raises a false alarm on the clean drive (seeds 0-2)."""
    for seed in range(3):
        d = drive(seed, wrong=(150, 190), wrong_dx_cells=1)  # s = 45-57 m: x 45-57 in [45, 75]
        point, _ = _gated_run(d, DiagnosisConfig(vpr_gate="consensus"), np.zeros(2))
        cell, err = _gated_run(d, DiagnosisConfig(vpr_gate="cell"), np.zeros(2))
        assert point[150:190].mean() < 0.5
        assert np.all(cell[150:190]) and not np.any(cell[:150]) and not np.any(cell[190:])
        clean, _ = _gated_run(drive(seed), DiagnosisConfig(vpr_gate="cell"), np.zeros(2))
        assert not np.any(clean) and np.max(err) < 10.0


def test_cell_gate_needs_the_grid_and_measures_the_distance_outside_the_square():
    with pytest.raises(ConfigError, match="cells=CellGrid"):
        Diagnoser(DiagnosisConfig(vpr_gate="cell"), EKFConfig().R)
    rect = (0.0, 0.0, 30.0, 30.0)
    assert distance_outside(rect, np.array([10.0, 20.0])) == 0.0
    assert distance_outside(rect, np.array([36.0, 10.0])) == pytest.approx(6.0)
    assert distance_outside(rect, np.array([-3.0, 34.0])) == pytest.approx(5.0)  # a corner: 3-4-5


def test_accepted_reference_keeps_wrong_fixes_out_of_the_vo_diagnosis():
    """Wrong fixes 90 m off over 60 m of a clean VO: with every fix as its reference the VO diagnosis
    blames the VO around them (measured: 10 % of the steps); with only the accepted fixes
    (vo_reference="accepted") it blames it nowhere."""
    d = drive(2, size=30.0, wrong=(600, 800), wrong_dx_cells=3)
    base = DiagnosisConfig(vpr_gate="consensus", K_t=200.0, vo_slack_m=slack_for(30.0 / math.sqrt(12.0), 1.0))
    states = {}
    for ref in ("all", "accepted"):
        diag = Diagnoser(replace(base, vo_reference=ref), EKFConfig(vpr_std_m=30.0 / math.sqrt(12)).R)
        ekf = DSLFilter(EKFConfig(vpr_std_m=30.0 / math.sqrt(12)))
        ekf.reset(d["pose"][0], np.diag([1.0, 1.0, 0.0025]))
        for k in range(len(d["s"])):
            if k:
                ekf.predict(d["vo"][k])
            if not diag.step(d["vo"][k] if k else None, int(d["cells"][k]), d["fix"][k], ekf.x, ekf.P).vpr_fault:
                ekf.update(d["fix"][k])
        states[ref] = diag.records()["vo_state"]
    assert np.mean(states["all"] == FAULT) > 0.05
    assert not np.any(states["accepted"] == FAULT)


@pytest.mark.parametrize("gate", ["mahalanobis", "euclidean", "innovation"])
def test_vpr_diagnosis_flags_a_wrong_cell_three_cells_away(gate):
    d = drive(1, wrong=(100, 120))  # 20 steps, fixes 90 m off
    diag, _ = run_online(d, DiagnosisConfig(vpr_gate=gate))
    rec = diag.records()
    assert not np.any(rec["vpr_invalid"][100:120])  # a real fix of a trained cell, just the wrong one
    assert np.all(rec["d_vpr"][100:120] > 5.0) and np.all(rec["vpr_fault"][100:120])


def test_innovation_gate_raises_no_false_alarm_on_a_clean_run():
    """Bound: < 1 % of clean fixes flagged (measured: 0 of 2000 for seeds 0-2)."""
    for seed in range(3):
        diag, _ = run_online(drive(seed), DiagnosisConfig(vpr_gate="innovation"))
        assert np.mean(diag.records()["vpr_fault"]) < 0.01


def test_literal_eq12_gate_flags_most_clean_fixes_of_a_confident_filter():
    """A measured consequence of eq. (12)'s Sigma = P: a cell-mean fix is ~8.7 m off while the
    filter's position std is under 1 m, so d >> K_d on clean data (also the Euclidean 5 m gate)."""
    for gate in ("mahalanobis", "euclidean"):
        diag, _ = run_online(drive(0), DiagnosisConfig(vpr_gate=gate))
        assert np.mean(diag.records()["vpr_fault"]) > 0.5


def test_offline_diagnosis_and_the_batch_vo_labels_reproduce_the_online_run():
    d = drive(2, size=10.0, drift=(265.0, 365.0), wrong=(1500, 1520))
    cfg = DiagnosisConfig(vpr_gate="innovation")
    diag, log = run_online(d, cfg)
    online = diag.records()
    rec, dmap = diagnose(log, d["grid"], cfg, EKFConfig(vpr_std_m=10.0 / math.sqrt(12)).R)
    for key in ("vo_state", "vpr_fault", "d_vpr"):
        np.testing.assert_array_equal(rec[key], online[key])
    np.testing.assert_array_equal(vo_diagnose_log(d["vo"], d["fix"], d["cells"], cfg), online["vo_state"])
    assert dmap.n_steps.sum() == len(d["s"])


def test_dsl_map_counts_and_thresholds_by_hand():
    cells = np.array([0] * 10 + [1] * 10 + [2] * 4 + [-1] * 3)
    vo = np.array([FAULT] * 6 + [OK] * 4 + [UNDETERMINED] * 10 + [FAULT] * 4 + [FAULT] * 3)
    vpr = np.array([False] * 10 + [True] * 4 + [False] * 6 + [True] * 4 + [True] * 3)
    m = dsl_map(cells, vo, vpr, 3, DiagnosisConfig(shift_fraction=0.5, min_steps=5))
    np.testing.assert_array_equal(m.n_steps, [10, 10, 4])
    np.testing.assert_array_equal(m.vo_decided, [10, 0, 4])
    np.testing.assert_allclose(m.vo_fraction, [0.6, np.nan, 1.0])
    np.testing.assert_allclose(m.vpr_fraction, [0.0, 0.4, 1.0])
    np.testing.assert_allclose(m.fraction, [0.6, 0.4, 1.0])
    np.testing.assert_array_equal(m.shifted, [True, False, False])  # cell 2: only 4 < min_steps steps
    np.testing.assert_array_equal(m.shifted_vo, [True, False, False])
    np.testing.assert_array_equal(m.shifted_vpr, [False, False, False])


def test_bad_diagnosis_config_is_a_config_error():
    with pytest.raises(ConfigError, match="vpr_gate"):
        DiagnosisConfig(vpr_gate="chi2")
    with pytest.raises(ConfigError, match="K_w"):
        DiagnosisConfig(K_w=0)
    with pytest.raises(ConfigError, match="vo_slack_m"):
        DiagnosisConfig(vo_slack_m=-1.0)
    with pytest.raises(ConfigError, match="obs_cov"):
        Diagnoser(DiagnosisConfig(vpr_gate="innovation"))
