"""SSM-Nav while lost: the tracking-lost check and the "scan" search (nav.ssm_nav), driven by
synthetic frames whose odometry integrates the commands (no simulator)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from nav.errors import ConfigError
from nav.ssm_nav import SSMNav, SSMNavConfig, _Scan
from nav.types import Frame, Odometry

DT = 0.2  # the closed loop's 5 Hz


class _Robot:
    """Integrates (v, omega) commands into odometry, one control period at a time."""

    def __init__(self) -> None:
        self.t, self.heading, self.distance = 0.0, 0.0, 0.0
        self.d_h = self.d_s = 0.0

    def frame(self) -> Frame:
        return Frame(self.t, np.zeros((2, 2, 3), np.uint8), None,
                     Odometry(self.distance, self.heading, self.d_s, self.d_h))

    def drive(self, v: float, omega: float) -> None:
        self.t += DT
        self.d_s, self.d_h = v * DT, omega * DT
        self.distance += self.d_s
        self.heading += self.d_h


def _run_scan(config: SSMNavConfig, score_at, seconds: float):
    robot, scan = _Robot(), _Scan(config, 0.0)
    trace = []
    while robot.t < seconds:
        v, omega = scan.step(robot.frame(), score_at(robot.heading))
        trace.append((robot.t, robot.heading, robot.distance, v, omega, scan.phase))
        robot.drive(v, omega)
    return trace


def test_scan_looks_round_a_full_turn_then_faces_the_best_heading_and_drives():
    c = SSMNavConfig()
    best = 2.0  # rad: the views that match lie this way

    def score(h):
        return 0.05 + 0.5 * math.exp(-((((h - best) + math.pi) % (2 * math.pi) - math.pi) / 0.4) ** 2)

    trace = _run_scan(c, score, 120.0)
    t, h, d, v, w = (np.array([r[i] for r in trace]) for i in range(5))
    phase = np.array([r[5] for r in trace])
    # stands still for the first, longer look
    first = t < c.scan_first_look_s - 1e-9
    assert np.all(v[first] == 0) and np.all(w[first] == 0)
    # turns only left, on the spot, until a full revolution is done
    turning = w != 0
    assert np.all(w[turning] > 0) and np.all(v[turning] == 0)
    drive = np.flatnonzero(phase == "drive")
    assert len(drive), "the scan never drove towards the best heading"
    i0 = drive[0]
    assert h[i0] >= 2 * math.pi + best - 0.5 * c.scan_step_rad - 0.05  # a full turn, then on to the best look
    assert abs(((h[i0] - best) + math.pi) % (2 * math.pi) - math.pi) <= 0.5 * c.scan_step_rad + 0.05
    # each look between turns lasts scan_dwell_s; turns are at most scan_step_rad
    looks = np.flatnonzero((phase[1:] == "look") & (phase[:-1] == "turn")) + 1
    assert len(looks) >= int(2 * math.pi / c.scan_step_rad)
    # drives scan_creep_m at scan_creep_speed, straight, then scans again from where it is
    driving = v > 0
    assert np.allclose(v[driving], c.scan_creep_speed) and np.all(w[driving] == 0)
    after = np.flatnonzero((phase == "look") & (np.arange(len(phase)) > i0))
    assert len(after), "no new scan after the drive"
    assert d[after[0]] == pytest.approx(c.scan_creep_m, abs=c.scan_creep_speed * DT + 1e-9)


class _Filter:
    def __init__(self) -> None:
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1


def _nav(**kw) -> SSMNav:
    nav = SSMNav(lambda im: (None, None), stride_px=8.0, fx_px=145.0, config=SSMNavConfig(**kw))
    nav._recent, nav._doubt_since, nav.resets, nav.pf = [], None, 0, _Filter()
    return nav


def test_a_peak_the_images_do_not_back_is_distrusted_then_the_filter_restarts():
    nav, c = _nav(), SSMNavConfig()
    trusted = []
    for k in range(100):  # 20 s with a peak: 10 s matching (0.5-0.9), then a kidnapped robot (0.01-0.03)
        t = k * DT
        score = 0.5 + 0.4 * (k % 2) if t < 10.0 - 1e-9 else 0.01 + 0.02 * (k % 2)
        trusted.append((t, nav._trusted(t, score, peak=True), nav.pf.resets))
    t, ok, resets = (np.array(v) for v in zip(*trusted))
    assert ok[t < 10.0 - 1e-9].all()
    first_bad = t[~ok][0]
    assert 10.0 <= first_bad <= 10.0 + c.confirm_s  # distrusted once most of the last second is bad
    restart = t[np.flatnonzero(resets)[0]]
    assert restart == pytest.approx(first_bad + c.lost_after_s, abs=DT + 1e-9)
    assert not ok[t >= first_bad].any()  # the garbage keeps it distrusted (the filter re-peaks on it)


def test_low_but_steady_scores_of_a_dark_repeat_are_trusted():
    nav = _nav()
    rng = np.random.default_rng(0)
    # very dark: median ~0.3, 10 % of steps under 0.1 (measured in the lab with the torch)
    scores = np.where(rng.random(500) < 0.1, rng.uniform(0.0, 0.1, 500), rng.uniform(0.15, 0.6, 500))
    assert all(nav._trusted(k * DT, float(s), peak=True) for k, s in enumerate(scores))
    assert nav.pf.resets == 0


def test_no_peak_is_never_trusted_and_the_check_can_be_turned_off():
    nav = _nav()
    assert not any(nav._trusted(k * DT, 0.9, peak=False) for k in range(20))
    off = _nav(lost_score=0.0)
    assert all(off._trusted(k * DT, 0.0, peak=True) for k in range(100)) and off.pf.resets == 0


@pytest.mark.parametrize("kw", [{"search": "spiral"}, {"scan_step_rad": 0.0}, {"lost_score": 1.5},
                                {"scan_first_look_s": -1.0}])
def test_bad_search_settings_are_named(kw):
    with pytest.raises(ConfigError, match=next(iter(kw))):
        SSMNavConfig(**kw)
