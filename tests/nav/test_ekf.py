"""The DSL EKF (DSL eqs. (4)-(11)) against hand computation, and its covariance over long runs."""
import math

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from nav.ekf import DSLFilter, EKFConfig, motion, motion_jacobians, run_filter
from nav.errors import ConfigError


def test_predict_and_update_match_the_hand_computation():
    ekf = DSLFilter(EKFConfig())  # trans std 0.10 |step| + 0.01, yaw std 0.10 |dyaw| + 0.002, R = 75 I
    ekf.reset(np.array([2.0, 3.0, math.pi / 2]), np.diag([0.5, 0.2, 0.01]))
    assert ekf.predict(np.array([1.0, 0.0, 0.1]))
    # f: facing +y, 1 m forward -> (2, 4); yaw pi/2 + 0.1
    x_prior = np.array([2.0, 4.0, math.pi / 2 + 0.1])
    # A = [[1, 0, -sin(yaw) dx], [0, 1, cos(yaw) dx], [0, 0, 1]] = [[1, 0, -1], [0, 1, 0], [0, 0, 1]]
    # M = diag(0.11^2, 0.11^2, 0.012^2); J_u = rotation by pi/2, so Q = M (isotropic translation)
    # A P0 A^T = [[0.5 + 0.01, 0, -0.01], [0, 0.2, 0], [-0.01, 0, 0.01]]
    P_prior = np.array([[0.5221, 0.0, -0.01], [0.0, 0.2121, 0.0], [-0.01, 0.0, 0.010144]])
    np.testing.assert_allclose(ekf.x, x_prior, atol=1e-9)
    np.testing.assert_allclose(ekf.P, P_prior, atol=1e-9)

    z = np.array([3.0, 2.0])
    # eq. (12) gate before the update, Sigma = P_prior's position block: r = (1, -2)
    assert ekf.gate(z) == pytest.approx(math.sqrt(1 / 0.5221 + 4 / 0.2121), abs=1e-9)
    assert ekf.update(z)
    C = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    S = np.diag([0.5221 + 75.0, 0.2121 + 75.0])
    G = np.array([[0.5221 / 75.5221, 0.0], [0.0, 0.2121 / 75.2121], [-0.01 / 75.5221, 0.0]])  # eq. (10)
    np.testing.assert_allclose(G, P_prior @ C.T @ np.linalg.inv(S), atol=1e-15)
    x_post = x_prior + G @ (z - x_prior[:2])  # eq. (11), standard indices
    np.testing.assert_allclose(ekf.x, [2.0 + 0.5221 / 75.5221, 4.0 - 2 * 0.2121 / 75.2121,
                                       math.pi / 2 + 0.1 - 0.01 / 75.5221], atol=1e-9)
    np.testing.assert_allclose(ekf.x, x_post, atol=1e-12)
    np.testing.assert_allclose(ekf.P, (np.eye(3) - G @ C) @ P_prior, atol=1e-9)


def test_jacobians_match_finite_differences():
    x, u = np.array([1.0, -2.0, 0.7]), np.array([0.4, -0.1, 0.05])
    A, J = motion_jacobians(x, u)
    h = 1e-6
    for i in range(3):
        e = np.eye(3)[i] * h
        np.testing.assert_allclose((motion(x + e, u) - motion(x - e, u)) / (2 * h), A[:, i], atol=1e-8)
        np.testing.assert_allclose((motion(x, u + e) - motion(x, u - e)) / (2 * h), J[:, i], atol=1e-8)


def test_yaw_wraps_across_pi():
    assert motion(np.array([0.0, 0.0, math.pi - 0.05]), np.array([0.0, 0.0, 0.1]))[2] == pytest.approx(-math.pi + 0.05)


def test_covariance_stays_symmetric_positive_definite_over_20000_steps():
    rng = np.random.default_rng(3)
    ekf = DSLFilter()
    ekf.reset(np.zeros(3), np.diag([1.0, 1.0, 0.1]))
    truth = np.zeros(3)
    worst_eig, worst_asym, refused = np.inf, 0.0, 0
    for k in range(20000):
        u = np.array([rng.uniform(0, 0.5), rng.normal(0, 0.02), rng.normal(0, 0.1)])
        truth = motion(truth, u)
        if k % 997 == 0:
            u = np.array([np.nan, 0.0, 0.0])  # refused inputs
        refused += not ekf.predict(u)
        z = truth[:2] + rng.normal(0, 8.66, 2)
        if k % 13 == 0:
            z = np.array([np.inf, 1.0])
        if k % 5 != 0:  # fixes at 4 steps in 5, the rest run on VO alone
            refused += not ekf.update(z)
        P = ekf.P
        worst_eig = min(worst_eig, float(np.linalg.eigvalsh(P).min()))
        worst_asym = max(worst_asym, float(np.abs(P - P.T).max()))
    assert refused == ekf.n_refused > 0
    assert worst_eig > 0
    assert worst_asym < 1e-12
    assert np.all(np.isfinite(ekf.x)) and np.hypot(*(ekf.x[:2] - truth[:2])) < 30.0


def test_non_finite_input_is_refused_and_leaves_the_state_untouched():
    ekf = DSLFilter()
    ekf.reset(np.array([1.0, 2.0, 0.3]), np.eye(3) * 0.1)
    x0, P0 = ekf.x, ekf.P
    assert not ekf.predict(np.array([0.1, np.nan, 0.0]))
    assert not ekf.predict(np.array([0.1, 0.0, 0.0]), cov_u=np.full((3, 3), np.inf))
    assert not ekf.update(np.array([np.inf, 0.0]))
    assert math.isnan(ekf.gate(np.array([np.nan, 0.0])))
    assert ekf.n_refused == 3
    np.testing.assert_array_equal(ekf.x, x0)
    np.testing.assert_array_equal(ekf.P, P0)
    assert ekf.predict(np.array([0.1, 0.0, 0.0]))  # and it carries on


def test_gate_is_eq12_with_the_prior_not_filterpys_posterior_mahalanobis():
    ekf = DSLFilter()
    ekf.reset(np.zeros(3), np.diag([4.0, 1.0, 0.01]))
    z = np.array([2.0, 1.0])
    d = ekf.gate(z)
    assert d == pytest.approx(math.sqrt(2.0 ** 2 / 4.0 + 1.0 ** 2 / 1.0), abs=1e-12)
    kf = ExtendedKalmanFilter(3, 2)
    kf.x, kf.P, kf.R = np.zeros((3, 1)), np.diag([4.0, 1.0, 0.01]), ekf.config.R
    kf.update(z.reshape(2, 1), lambda x: np.eye(3)[:2], lambda x: x[:2])
    assert abs(kf.mahalanobis - d) > 1.0  # filterpy's uses S = P + R: a different quantity


def test_bad_config_and_reset_are_config_errors():
    with pytest.raises(ConfigError, match="vpr_std_m"):
        EKFConfig(vpr_std_m=0.0)
    with pytest.raises(ConfigError, match="vo_trans_frac"):
        EKFConfig(vo_trans_frac=float("nan"))
    with pytest.raises(ConfigError, match="positive definite"):
        DSLFilter().reset(np.zeros(3), np.diag([1.0, -1.0, 1.0]))


def test_run_filter_replays_the_step_by_step_filter_and_inflation_lets_fixes_dominate():
    rng = np.random.default_rng(0)
    n = 300
    inc = np.c_[np.full(n, 0.3), np.zeros(n), np.zeros(n)]
    inc[0] = np.nan
    truth = np.c_[np.arange(n) * 0.3, np.zeros(n)]
    fixes = truth + rng.normal(0, 8.66, (n, 2))
    bad_vo = inc.copy()
    bad_vo[1:, 0] *= 1.5  # VO 50 % long
    ekf = DSLFilter()
    ekf.reset(np.zeros(3), np.eye(3) * 0.01)
    xs_manual = []
    for k in range(n):
        if k:
            ekf.predict(bad_vo[k])
        ekf.update(fixes[k])
        xs_manual.append(ekf.x)
    xs, Ps = run_filter(bad_vo, fixes, np.zeros(3), np.eye(3) * 0.01)
    np.testing.assert_allclose(xs, xs_manual, atol=1e-12)
    assert Ps.shape == (n, 3, 3)
    inflated, _ = run_filter(bad_vo, fixes, np.zeros(3), np.eye(3) * 0.01, vo_cov_scale=np.full(n, 100.0))
    err = np.abs(xs[-100:, 0] - truth[-100:, 0]).mean()
    err_inflated = np.abs(inflated[-100:, 0] - truth[-100:, 0]).mean()
    assert err_inflated < 0.5 * err
