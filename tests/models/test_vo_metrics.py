"""Planar odometry metrics: composing increments and KITTI-style segment errors on known drifts."""
from __future__ import annotations

import numpy as np
import pytest

from models import vo_metrics as vm

STEP = 0.25  # m per frame, as the recorded drives


def straight(metres: float = 100.0) -> np.ndarray:
    n = int(round(metres / STEP)) + 1
    return np.stack([np.arange(n) * STEP, np.zeros(n), np.zeros(n)], 1)


def wiggly(n: int = 1200, seed: int = 0) -> np.ndarray:
    """A drive of n frames: 0.25 m steps, heading wandering smoothly (turns up to ~6 deg a frame)."""
    rng = np.random.default_rng(seed)
    dyaw = np.convolve(rng.normal(0, 0.03, n + 40), np.ones(40) / 8, "valid")[: n - 1]
    incs = np.stack([np.full(n - 1, STEP), np.zeros(n - 1), dyaw], 1)
    return vm.compose(incs, (3.0, -2.0, 0.7))


def test_compose_inverts_increments_on_a_curved_drive():
    gt = wiggly()
    back = vm.compose(vm.increments(gt), gt[0])
    np.testing.assert_allclose(back[:, :2], gt[:, :2], atol=1e-9)
    np.testing.assert_allclose(vm.wrap(back[:, 2] - gt[:, 2]), 0.0, atol=1e-9)


def test_increments_are_in_the_previous_robot_frame():
    # facing +y, moving 1 m along +y and turning left 0.1 rad: 1 m forward, 0 left
    inc = vm.increments(np.array([[0.0, 0.0, np.pi / 2], [0.0, 1.0, np.pi / 2 + 0.1]]))
    np.testing.assert_allclose(inc, [[1.0, 0.0, 0.1]], atol=1e-12)


def test_segments_start_at_every_frame_with_50_m_of_travel_after_it():
    i, j = vm.segment_pairs(straight(100.0), 50.0)
    assert len(i) == 201  # frames 0..200 of 401 have a frame 200 steps (50 m) later
    assert np.all(j - i == 200)


def test_perfect_odometry_has_zero_error():
    gt = wiggly()
    assert vm.t_rel_pct(gt, gt.copy()) == pytest.approx(0.0, abs=1e-9)


def test_two_percent_scale_error_gives_two_percent_on_a_straight_line():
    gt = straight(200.0)
    est = vm.compose(vm.increments(gt) * [1.02, 1.0, 1.0], gt[0])
    assert vm.t_rel_pct(gt, est) == pytest.approx(2.0, abs=0.01)


def test_two_percent_scale_error_gives_at_most_two_percent_on_a_curved_drive():
    # a scaled copy of the path: the error is 2 % of each segment's chord, and chords are <= 50 m
    gt = wiggly()
    est = vm.compose(vm.increments(gt) * [1.02, 1.02, 1.0], gt[0])
    assert 1.5 < vm.t_rel_pct(gt, est) <= 2.0 * 50.25 / 50.0 + 1e-9


def test_constant_lateral_slip_gives_its_closed_form_error():
    # 0.01 m of spurious sideways motion per 0.25 m step: 200 steps per 50 m put the end 2 m to the side
    gt = straight(200.0)
    est = vm.compose(vm.increments(gt) + [0.0, 0.01, 0.0], gt[0])
    assert vm.t_rel_pct(gt, est) == pytest.approx(100.0 * 2.0 / 50.0, rel=1e-6)


def test_constant_velocity_prior_is_far_worse_than_a_good_estimate_on_a_curved_drive():
    gt = wiggly()
    incs = vm.increments(gt)
    noisy = incs + np.random.default_rng(1).normal(0, [0.005, 0.002, 0.002], incs.shape)
    fig = vm.odometry_figures(gt, noisy, incs.mean(0))
    assert fig["t_rel_pct"] < 5.0
    assert fig["t_rel_const_velocity_pct"] > 3 * fig["t_rel_pct"]
    assert fig["segments"] == len(vm.segment_pairs(gt)[0])


def test_a_drive_shorter_than_a_segment_has_no_figure():
    gt = straight(20.0)
    assert np.isnan(vm.t_rel_pct(gt, gt))
