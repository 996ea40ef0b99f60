"""The user's own route (`[route]` in a scenario, sim.user_route) in closed loop: a figure-eight in
the lab, two laps, and an open route that doubles back 0.9 m beside itself. Before the windowed
progress (scenes.route.RouteProgress), a figure-eight's ground-truth progress jumped branches at
the crossing: a 2-lap run drove 5 laps and dropped 13 % of its samples from the lap metrics."""
import numpy as np
import pytest

from nav.errors import ConfigError
from sim.scenario import loads_scenario, save_scenario, load_scenario
from sim.trial import default_extractor, run_trial, trial_scene

FIGURE_EIGHT = """
scene = "lab"
[route]
waypoints = [[-5.5, -4.0], [-5.5, -1.0], [5.5, -4.0], [5.5, -1.0]]   # the diagonals cross at (0, -2.5)
corner_radius = 1.0
[repeat]
laps = 2
"""

HAIRPIN = """
scene = "lab"
[route]
waypoints = [[-4.0, -3.0], [4.0, -3.0], [4.0, -2.1], [-4.0, -2.1]]   # out, and back 0.9 m beside the way out
closed = false
corner_radius = 0.4
[repeat]
laps = 1
"""


def _run(text: str, tmp_path):
    config = loads_scenario(text, "route.toml")
    summary = run_trial(config, default_extractor(config), tmp_path, show_progress=False)
    log = np.load(tmp_path / "log.npz")
    return config, summary, log


def _driven(log) -> float:
    return float(np.sum(np.linalg.norm(np.diff(log["gt"][:, :2], axis=0), axis=1)))


def test_a_figure_eight_is_driven_two_laps_with_every_sample_in_a_lap(tmp_path):
    config, summary, log = _run(FIGURE_EIGHT, tmp_path)
    L = summary["route_length_m"]
    assert L == pytest.approx(trial_scene(config).route.length, rel=0.05)
    assert [lap["completion"] for lap in summary["laps"]] == [pytest.approx(1.0, abs=0.02)] * 2
    assert summary["max_lateral_error_m_avg"] < 0.3
    progress = log["progress"]
    assert np.all(progress >= -0.1) and np.all(progress < 2 * L)  # no sample outside both laps
    assert np.all(np.diff(progress) > -0.05)  # and none jumps back a branch
    assert _driven(log) == pytest.approx(2 * L, rel=0.1)  # two laps driven, not five


def test_a_route_that_doubles_back_beside_itself(tmp_path):
    _, summary, log = _run(HAIRPIN, tmp_path)
    assert summary["laps"][0]["completion"] >= 0.98
    assert summary["max_lateral_error_m_avg"] < 0.3
    progress = log["progress"]
    assert np.all(np.diff(progress) > -0.05)
    assert _driven(log) == pytest.approx(summary["route_length_m"], rel=0.1)


def test_a_route_scenario_round_trips_and_bad_routes_name_the_waypoint(tmp_path):
    config = loads_scenario(FIGURE_EIGHT, "route.toml")
    save_scenario(config, tmp_path / "s.toml")
    assert load_scenario(tmp_path / "s.toml").route == config.route
    start = trial_scene(config).start
    assert (start.x, start.y) == pytest.approx((-5.5, -4.0 + 1.31), abs=0.02)  # past waypoint 0's arc, facing [1]
    assert start.yaw == pytest.approx(np.pi / 2, abs=1e-6)
    through_pillar = FIGURE_EIGHT.replace("[5.5, -4.0], [5.5, -1.0]", "[5.5, 1.0], [5.5, -1.0]")
    with pytest.raises(ConfigError, match=r"route\.toml: route: the segment from waypoints\[1\] .* to \[2\] .* "
                                          r"passes through geom 'pillar"):
        loads_scenario(through_pillar, "route.toml")
    near_wall = FIGURE_EIGHT.replace("[-5.5, -4.0], [-5.5, -1.0]", "[-5.5, -4.8], [-5.5, -1.0]")
    with pytest.raises(ConfigError, match=r"waypoints\[3\] .* to \[0\] .* passes within 0.35 m of geom 'shelf_"):
        loads_scenario(near_wall, "route.toml")
    off_floor = FIGURE_EIGHT.replace("[-5.5, -4.0], [-5.5, -1.0]", "[-50.0, -4.0], [-5.5, -1.0]")
    with pytest.raises(ConfigError, match=r"waypoints\[0\] = \(-50, -4\) is off the scene's floor"):
        loads_scenario(off_floor, "route.toml")
    with pytest.raises(ConfigError, match=r"route\.corner_radius"):
        loads_scenario(FIGURE_EIGHT.replace("corner_radius = 1.0", "corner_radius = -1.0"), "route.toml")
