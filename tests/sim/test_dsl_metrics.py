"""DSL scoring: Umeyama alignment and ATE, Table I counts, ground-truth labels, the map against truth."""
import math

import numpy as np
import pytest

from nav.diagnosis import FAULT, OK, UNDETERMINED, DiagnosisConfig, vo_diagnose_log
from nav.errors import ConfigError
from sim.dsl_metrics import (ate_rmse, cell_scores, table1_counts, umeyama, vo_truth_states,
                             vpr_truth_faults)


def rot(theta: float) -> np.ndarray:
    return np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])


def test_umeyama_recovers_a_known_similarity_exactly():
    rng = np.random.default_rng(0)
    est = rng.uniform(-20, 20, (50, 2))
    R0, t0, s0 = rot(0.7), np.array([3.0, -4.0]), 1.3
    ref = s0 * est @ R0.T + t0
    R, t, s = umeyama(ref, est, with_scale=True)
    np.testing.assert_allclose(R, R0, atol=1e-9)
    np.testing.assert_allclose(t, t0, atol=1e-9)
    assert s == pytest.approx(s0, abs=1e-9)
    R, t, s = umeyama(ref / s0, est, with_scale=False)  # rigid case: no scale to find
    np.testing.assert_allclose(R, R0, atol=1e-9)
    assert s == 1.0


def test_umeyama_in_3d_and_never_returns_a_reflection():
    rng = np.random.default_rng(1)
    est = rng.normal(0, 5, (40, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R0 = q * np.sign(np.linalg.det(q))
    ref = 0.8 * est @ R0.T + np.array([1.0, 2.0, 3.0])
    R, t, s = umeyama(ref, est, True)
    np.testing.assert_allclose(R, R0, atol=1e-9)
    assert s == pytest.approx(0.8, abs=1e-9)
    mirrored = est * np.array([1.0, -1.0, 1.0])  # best fit would be a reflection
    R, _, _ = umeyama(mirrored, est, False)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)


def test_umeyama_with_noise_is_close_and_ate_reports_the_noise():
    rng = np.random.default_rng(2)
    est = rng.uniform(-50, 50, (500, 2))
    ref = est @ rot(-0.3).T + np.array([10.0, 5.0]) + rng.normal(0, 0.1, (500, 2))
    R, t, s = umeyama(ref, est, True)
    assert math.atan2(R[1, 0], R[0, 0]) == pytest.approx(-0.3, abs=1e-3)
    np.testing.assert_allclose(t, [10.0, 5.0], atol=0.02)
    assert s == pytest.approx(1.0, abs=1e-3)
    assert ate_rmse(ref, est, "se2") == pytest.approx(0.1 * math.sqrt(2), rel=0.1)  # 2-D noise, 0.1 m per axis
    assert ate_rmse(ref, est, "none") > 10.0


def test_ate_alignments_by_hand():
    ref = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    est = 0.5 * ref @ rot(1.0).T + 7.0
    assert ate_rmse(ref, est, "sim2") == pytest.approx(0.0, abs=1e-9)
    # rigid alignment cannot undo the half scale: residual = half the points' spread about the centroid
    assert ate_rmse(ref, est, "se2") == pytest.approx(0.5 * math.sqrt(50.0), abs=1e-9)
    assert ate_rmse(ref, ref + [3.0, 4.0], "none") == pytest.approx(5.0)
    ref_nan = ref.copy()
    ref_nan[0] = np.nan  # non-finite rows are left out
    assert ate_rmse(ref_nan, ref_nan + [3.0, 4.0], "none") == pytest.approx(5.0)
    with pytest.raises(ConfigError, match="align"):
        ate_rmse(ref, est, "se3")


def test_table1_counts_by_hand():
    pred = np.array([True, True, False, False, True])
    truth = np.array([True, False, False, True, True])
    c = table1_counts(pred, truth)
    assert (c["tp"], c["tn"], c["fp"], c["fn"], c["correct"], c["n"]) == (40.0, 20.0, 20.0, 20.0, 60.0, 5)
    states = np.array([FAULT, OK, UNDETERMINED, FAULT])
    truth_states = np.array([FAULT, FAULT, FAULT, UNDETERMINED])
    c = table1_counts(states, truth_states)  # only the first two are decided by both
    assert (c["tp"], c["fn"], c["n"]) == (50.0, 50.0, 2)


def test_vpr_ground_truth_is_the_fix_error_against_K_d():
    fix = np.array([[0.0, 0.0], [4.0, 3.0], [6.0, 0.0], [np.nan, 0.0]])
    np.testing.assert_array_equal(vpr_truth_faults(fix, np.zeros((4, 2))), [False, False, True, True])


def test_vo_ground_truth_flags_the_drift_and_is_the_diagnosers_procedure_on_true_positions():
    n = 2000  # 600 m straight, 0.3 m steps; VO 1.5x long over [265, 365) m
    s = np.arange(n) * 0.3
    true_xy = np.c_[s, np.zeros(n)]
    inc = np.c_[np.full(n, 0.3), np.zeros(n), np.zeros(n)]
    inc[0] = np.nan
    inc[(s >= 265.0) & (s < 365.0), 0] *= 1.5
    truth = vo_truth_states(inc, true_xy)
    drift = (s >= 265.0) & (s < 365.0)
    assert np.mean(truth[drift] == FAULT) >= 0.9
    vo_s = np.nancumsum(inc[:, 0])  # windows follow the VO's own distance, which runs ahead in the drift
    assert np.all(truth[vo_s < 215.0] == OK) and np.all(truth[(s > 415.0) & (vo_s < 600.0)] == OK)
    np.testing.assert_array_equal(truth, vo_diagnose_log(inc, true_xy, None, DiagnosisConfig()))


def test_cell_scores_count_only_visited_cells():
    c = cell_scores(found_cells=[1, 2, 9], true_cells=[2, 3, 8], visited_cells=[1, 2, 3, 4])
    # visited: found {1, 2}, true {2, 3}: one hit
    assert (c["precision"], c["recall"], c["f1"]) == (0.5, 0.5, 0.5)
    assert (c["n_shifted_true"], c["n_shifted_found"]) == (2, 2)
    nothing = cell_scores([], [3], [3, 4])
    assert (nothing["precision"], nothing["recall"], nothing["f1"]) == (1.0, 0.0, 0.0)
    masks = cell_scores(np.array([False, True, False]), np.array([False, True, True]), np.array([True, True, False]))
    assert (masks["precision"], masks["recall"]) == (1.0, 1.0)
