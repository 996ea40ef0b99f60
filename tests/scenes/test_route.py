"""Routes as polylines: arc length, interpolation, projection and lap-counting progress."""
from __future__ import annotations

import numpy as np
import pytest

from scenes.route import Route, RouteProgress

# A 4 m x 3 m rectangle, counter-clockwise: the inside of the loop is on the left.
RECT = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])
RECT_LENGTH = 14.0
EXACT = 1e-9  # metres: pure arithmetic on a polyline


def test_length_of_a_rectangle_is_its_perimeter_closed_and_three_sides_open():
    assert Route(RECT, closed=True).length == pytest.approx(RECT_LENGTH, abs=EXACT)
    assert Route(RECT, closed=False).length == pytest.approx(4.0 + 3.0 + 4.0, abs=EXACT)


def test_point_at_wraps_around_a_closed_route():
    route = Route(RECT, closed=True)
    s = np.array([1.0, 5.5, 9.0, 13.0])
    np.testing.assert_allclose(route.point_at(s + RECT_LENGTH), route.point_at(s), atol=EXACT)
    np.testing.assert_allclose(route.point_at(s - 2 * RECT_LENGTH), route.point_at(s), atol=EXACT)
    np.testing.assert_allclose(route.point_at(-1.0), [0.0, 1.0], atol=EXACT)  # 1 m before the seam
    np.testing.assert_allclose(route.point_at(5.5), [4.0, 1.5], atol=EXACT)


def test_point_at_clips_to_the_ends_of_an_open_route():
    route = Route(RECT, closed=False)
    np.testing.assert_allclose(route.point_at(-3.0), RECT[0], atol=EXACT)
    np.testing.assert_allclose(route.point_at(route.length + 5.0), RECT[-1], atol=EXACT)
    np.testing.assert_allclose(route.point_at(10.0), [1.0, 3.0], atol=EXACT)


@pytest.mark.parametrize("offset", [0.5, -0.3])
def test_project_gives_arc_length_and_signed_lateral_left_positive_beside_every_segment(offset):
    route = Route(RECT, closed=True)
    v, cum = route.vertices, route.cumulative
    mids, s_true = [], []
    for k in range(len(v) - 1):
        d = (v[k + 1] - v[k]) / np.linalg.norm(v[k + 1] - v[k])
        left = np.array([-d[1], d[0]])
        for t in (0.25, 0.5, 0.75):  # along the segment, away from the corners
            mids.append(v[k] + t * (v[k + 1] - v[k]) + offset * left)
            s_true.append(cum[k] + t * (cum[k + 1] - cum[k]))
    s, lateral = route.project(np.array(mids))
    np.testing.assert_allclose(s, s_true, atol=EXACT)
    np.testing.assert_allclose(lateral, offset, atol=EXACT)


def test_project_of_one_point_returns_length_one_arrays():
    s, lateral = Route(RECT, closed=True).project(np.array([2.0, -0.4]))  # 0.4 m right of the first side
    assert s.shape == lateral.shape == (1,)
    assert s[0] == pytest.approx(2.0, abs=EXACT)
    assert lateral[0] == pytest.approx(-0.4, abs=EXACT)


def _drive(route: Route, s: np.ndarray, lateral: float = 0.0) -> tuple[float, np.ndarray]:
    """Feed RouteProgress the route points at arc lengths `s` (shifted `lateral` m to the left)."""
    pts = route.point_at(s)
    heading = np.array([route.heading_at(float(si)) for si in s])
    pts = pts + lateral * np.stack([-np.sin(heading), np.cos(heading)], axis=1)
    progress = RouteProgress(route, pts[0])
    values = np.array([progress.update(p) for p in pts[1:]])
    return progress.value, values


def test_progress_counts_two_and_a_half_laps_across_the_seam():
    route = Route(RECT, closed=True)
    start = 3.0  # not on the seam: the drive crosses it three times
    s = start + np.arange(0.0, 2.5 * RECT_LENGTH + 1e-9, 0.1)
    total, values = _drive(route, s, lateral=-0.2)  # 0.2 m outside the loop
    assert total == pytest.approx(2.5 * RECT_LENGTH, abs=0.01)
    assert np.all(np.diff(values) > 0.0)


def test_progress_decreases_when_driving_backwards():
    route = Route(RECT, closed=True)
    s = 5.0 - np.arange(0.0, 1.5 * RECT_LENGTH + 1e-9, 0.1)  # backwards across the seam
    total, values = _drive(route, s)
    assert total == pytest.approx(-1.5 * RECT_LENGTH, abs=0.01)
    assert np.all(np.diff(values) < 0.0)


def test_offset_route_keeps_its_distance_from_every_segment():
    square = Route(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]), closed=True)
    inner = square.offset(1.0)  # counter-clockwise: left is inside
    _, lateral = square.project(inner.point_at(np.arange(0.0, inner.length, 0.25)))
    np.testing.assert_allclose(lateral, 1.0, atol=1e-9)
    assert inner.length == pytest.approx(32.0)
    open_l = Route(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]), closed=False).offset(-1.0)
    np.testing.assert_allclose(open_l.points, [[0.0, -1.0], [11.0, -1.0], [11.0, 10.0]], atol=1e-12)


def _figure_eight(size: float = 5.0) -> Route:
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    return Route(np.c_[size * np.sin(t), size * np.sin(t) * np.cos(t)], closed=True)


def test_progress_stays_on_its_branch_through_a_figure_eights_crossing():
    """Issue 9: the projection onto the whole route jumped branches at the crossing (a 2-lap drive
    counted as 5); each position is now projected near the previous one. The global projection is
    30.6 m off on this drive (asserted: more than 10 m)."""
    route = _figure_eight()
    s = 2.0 + np.arange(0.0, 2 * route.length, 0.2)  # two laps, through the crossing four times
    rng = np.random.default_rng(0)
    pts = route.point_at(s) + rng.normal(0.0, 0.05, (len(s), 2))
    progress = RouteProgress(route, pts[0])
    values = 2.0 + np.array([progress.update(p) for p in pts])
    np.testing.assert_allclose(values, s, atol=0.25)  # the noise is 0.05 m per axis
    assert progress.value == pytest.approx(s[-1] - 2.0, abs=0.25)
    # the projection onto the whole route, as before, on the same drive: it jumps branches
    L, prev, total, naive = route.length, float(route.project(pts[0])[0][0]), 2.0, []
    for p in pts:
        cur = float(route.project(p)[0][0])
        total += (cur - prev + L / 2) % L - L / 2
        prev = cur
        naive.append(total)
    assert np.max(np.abs(np.array(naive) - s)) > 10.0


def test_progress_on_a_route_that_doubles_back_near_itself():
    """Out along y = 0 and back along y = 0.6 (a hairpin): positions on the way back are nearer the
    outbound lane at times, with 0.1 m of noise, but the progress keeps counting up."""
    route = Route(np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 0.6], [0.0, 0.6]]), closed=False)
    s = np.arange(0.5, route.length - 0.5, 0.2)
    rng = np.random.default_rng(1)
    pts = route.point_at(s) + rng.normal(0.0, 0.1, (len(s), 2))
    progress = RouteProgress(route, pts[0])
    values = s[0] + np.array([progress.update(p) for p in pts])
    np.testing.assert_allclose(values, s, atol=0.4)


def test_a_teleport_is_projected_onto_the_whole_route():
    route = Route(RECT, closed=True)
    progress = RouteProgress(route, route.point_at(1.0))
    progress.update(route.point_at(1.2))
    assert progress.update(route.point_at(6.2)) == pytest.approx(5.2, abs=1e-9)  # a kidnap 5 m ahead, 3.6 m away
