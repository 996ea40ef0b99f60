"""The outdoor campus: a ~220 m loop with sharp corners over uneven ground (SSM-Nav Sec. IV-B)."""
import numpy as np
import pytest

import scenes
from nav.types import Command
from scenes import campus
from sim.robot import CameraConfig
from sim.world import World


@pytest.fixture(scope="module")
def world():
    w = World(scenes.build("campus"), camera=CameraConfig(64, 48))
    yield w
    w.close()


def test_loop_is_about_220_m_with_eight_checkpoints(world):
    route = world.scene.route
    assert route.closed and route.length == pytest.approx(220.0, abs=5.0)
    cps = campus.checkpoints(route)
    assert len(cps) == 8 and np.all(np.diff(cps) > 20.0)


def test_ground_is_uneven_along_the_route(world):
    route = world.scene.route
    z = np.array([world._ground_z(*route.point_at(s)) for s in np.arange(0.0, route.length, 2.0)])
    assert z.max() - z.min() > 0.03  # bumps of several centimetres
    assert np.abs(np.diff(z)).max() < 0.05  # but gentle: under 5 cm per 2 m


def test_robot_drives_over_the_bumps(world):
    world.reset()
    p0 = world.pose()
    world.apply(Command(0.5, 0.0))
    world.advance(6.0)
    p1 = world.pose()
    travelled = np.hypot(p1.x - p0.x, p1.y - p0.y)
    assert travelled > 0.8 * 0.5 * 6.0  # at least 80 % of the commanded 3 m, spin-up included
    assert abs(world.odometry.distance - travelled) / travelled < 0.1  # encoders within 10 % of truth


def test_buildings_stand_clear_of_the_paths(world):
    route = world.scene.route
    pts = np.array([route.point_at(s) for s in np.arange(0.0, route.length, 0.25)])
    for x0, y0, x1, y1 in campus.building_rects():
        dx = np.maximum(np.maximum(x0 - pts[:, 0], pts[:, 0] - x1), 0.0)
        dy = np.maximum(np.maximum(y0 - pts[:, 1], pts[:, 1] - y1), 0.0)
        assert np.hypot(dx, dy).min() >= 4.0, (x0, y0, x1, y1)


def test_teleoperator_drives_the_whole_loop_at_half_a_metre_per_second(world):
    """The teach run's driver goes round without getting stuck (physics only, no rendering): a
    building on the path once ended the teach run at 115 m of 220."""
    from sim.teleop import PursuitConfig, PurePursuit

    world.reset()
    route = world.scene.route
    pilot = PurePursuit(route, PursuitConfig(speed=0.5, lookahead=0.8))
    limit_s = 1.2 * route.length / 0.5
    while world.t < limit_s and pilot.progress < route.length:
        world.apply(pilot.command(world.pose()))
        world.advance(0.05)
    assert pilot.progress >= route.length, f"{pilot.progress:.1f} m of {route.length:.1f} m in {world.t:.0f} s"
