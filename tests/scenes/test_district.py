"""The district: 30 m place cells (DSL Sec. III) visited by training and test routes, clear of every
object, each cell looking unlike the others, drivable by the teleoperator."""
import math

import cv2
import mujoco
import numpy as np
import pytest

import scenes
from nav.types import Pose2D
from scenes import district
from scenes.placement import ROUTE_CLEARANCE, geom_footprint
from scenes.route import RouteProgress
from sim.robot import CameraConfig
from sim.teleop import PurePursuit, PursuitConfig
from sim.world import World

GROUND = ("ground_plane", "outer_field")
LOW_M = 1.0  # parts lower than this are in the robot's way (its camera is 0.55 m up)
_TYPES = {int(mujoco.mjtGeom.mjGEOM_BOX): "box", int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
          int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid", int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere"}


@pytest.fixture(scope="module")
def world():
    w = World(scenes.build("district", "train-1", offscreen=(160, 120)), camera=CameraConfig(160, 120))
    yield w
    w.close()


def _cells_visited(route, grid, step: float = 1.0) -> set[int]:
    pts = route.point_at(np.arange(0.0, route.length, step))
    return set(int(c) for c in grid.cell_of(pts)) - {-1}


def test_scene_has_the_papers_cells_as_regions(world):
    grid = world.scene.cells
    assert grid is not None and grid.size == 30.0 and grid.n_cells >= 20
    assert set(world.scene.regions) == {f"cell{i:02d}" for i in range(grid.n_cells)}
    for i in range(grid.n_cells):
        assert world.scene.regions[f"cell{i:02d}"] == pytest.approx(grid.rect(i))
    assert scenes.build("lab").cells is None  # other scenes keep the default


def test_routes_visit_at_least_20_cells_and_training_covers_them_all():
    routes = district.all_routes()
    visited = set().union(*(_cells_visited(r, district.GRID) for r in routes.values()))
    trained = set().union(*(_cells_visited(routes[n], district.GRID) for n in district.TRAINING))
    assert len(visited) >= 20
    assert visited <= trained, f"cells only test routes visit: {sorted(visited - trained)}"
    assert len(district.TRAINING) >= 3 and len(district.TESTING) >= 2


def _farthest_gap(route, other, step: float = 2.0) -> float:
    """Largest distance (m) from a point of `route` to the polyline `other`."""
    pts = route.point_at(np.arange(0.0, route.length, step))
    return float(np.abs(other.project(pts)[1]).max())


def test_test_routes_are_over_a_km_and_differ_from_every_training_route():
    routes = district.all_routes()
    for t in district.TESTING:
        assert routes[t].length >= 1000.0, (t, routes[t].length)
        for n in district.TRAINING:
            # some stretch of the test route runs on roads more than 10 m from the training route
            assert _farthest_gap(routes[t], routes[n]) > 10.0, (t, n)
    assert _farthest_gap(routes["test-1"], routes["test-2"]) > 10.0
    assert scenes.build("district").route.length == pytest.approx(routes[district.TRAINING[2]].length)


def test_no_route_crosses_itself():
    """RouteProgress projects poses onto the route: a route that met itself would make it jump."""
    for name, r in district.all_routes().items():
        s = np.arange(0.0, r.length, 1.0)
        pts = r.point_at(s)
        far = np.abs(s[:, None] - s[None]) > 40.0  # 40 m apart along the route: 15 m apart in space
        if r.closed:
            far &= np.abs(s[:, None] - s[None]) < r.length - 40.0
        d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
        assert d[far].min() > 15.0, name


def test_every_route_keeps_clear_of_every_solid_object(world):
    """Every static geom part below LOW_M (trunks, cars, hedges, posts, low conifer skirts) keeps the
    robot's half-width + 0.5 m from every route: distances from points every 0.1 m of each route."""
    m, d = world.model, world.data
    rects = []
    for i in range(m.ngeom):
        name = m.geom(i).name
        if m.geom_bodyid[i] != 0 or name.startswith(GROUND) or name.endswith("_ground"):
            continue
        fp = geom_footprint(_TYPES[int(m.geom_type[i])], d.geom_xpos[i], m.geom_size[i], d.geom_xmat[i].reshape(3, 3))
        if fp.z0 < LOW_M:
            rects.append((name, fp.rect))
    assert len(rects) > 500
    for rname, r in district.all_routes().items():
        pts = r.point_at(np.arange(0.0, r.length, 0.1))
        for name, (x0, y0, x1, y1) in rects:
            dx = np.maximum(np.maximum(x0 - pts[:, 0], pts[:, 0] - x1), 0.0)
            dy = np.maximum(np.maximum(y0 - pts[:, 1], pts[:, 1] - y1), 0.0)
            assert np.hypot(dx, dy).min() >= ROUTE_CLEARANCE, (rname, name)


def test_ground_tiles_are_flush_and_do_not_overlap(world):
    """No z-fighting by construction: the collision plane is never drawn, each tile's top is at
    z = 0 exactly (where the robot stands), and no two tiles share any area."""
    m = world.model
    plane = m.geom("ground_plane").id
    assert m.geom_group[plane] > 2  # the renderer draws groups 0-2 only
    tiles = [m.geom(f"cell{i:02d}_ground").id for i in range(district.GRID.n_cells)]
    tops = [m.geom_pos[t][2] + m.geom_size[t][2] for t in tiles]
    assert np.allclose(tops, 0.0, atol=1e-9)
    assert all(m.geom_contype[t] == 0 and m.geom_conaffinity[t] == 0 for t in tiles)
    lo = np.array([m.geom_pos[t][:2] - m.geom_size[t][:2] for t in tiles])
    hi = np.array([m.geom_pos[t][:2] + m.geom_size[t][:2] for t in tiles])
    ov = np.clip(np.minimum(hi[:, None], hi[None]) - np.maximum(lo[:, None], lo[None]), 0, None).prod(-1)
    np.fill_diagonal(ov, 0.0)
    assert ov.max() < 1e-9
    assert world._ground_z(*world.scene.route.point_at(100.0)) == pytest.approx(0.0)


def test_layout_is_the_same_in_every_build():
    a, b = scenes.build("district", "test-2"), scenes.build("district", "test-2")
    assert a.mjcf.to_xml_string() == b.mjcf.to_xml_string()


THUMB = (8, 6)
MIN_THUMB_MAD = 8.0
"""Least mean absolute difference (0-255) between the 8 x 6 colour thumbnails of any two cells'
views (measured 12.5 for the closest pair, 42 median; two views 3 m apart in one cell differ by
~13): no two cells look alike from their centres. A cheap statistic, not proof that a CNN will
separate them."""


def test_every_cell_looks_different_from_every_other(world):
    r, grid = world.scene.route, world.scene.cells
    s_all = np.arange(0.0, r.length, 0.5)
    pts = r.point_at(s_all)
    cells = grid.cell_of(pts)
    thumbs = []
    for k in range(grid.n_cells):
        idx = np.flatnonzero(cells == k)
        s = float(s_all[idx[np.argmin(np.linalg.norm(pts[idx] - grid.centre(k), axis=1))]])
        x, y = r.point_at(s)
        world.teleport(Pose2D(float(x), float(y), r.heading_at(s)))
        thumbs.append(cv2.resize(world.render()[0], THUMB, interpolation=cv2.INTER_AREA).astype(float))
    t = np.array(thumbs)
    mad = np.abs(t[:, None] - t[None]).mean(axis=(2, 3, 4))
    np.fill_diagonal(mad, np.inf)
    i, j = np.unravel_index(np.argmin(mad), mad.shape)
    assert mad.min() >= MIN_THUMB_MAD, f"cells {i} and {j} look alike: {mad.min():.1f}"


def test_robot_settles_at_every_route_start():
    for name in ("train-2", "test-1"):
        w = World(scenes.build("district", name, offscreen=(64, 48)), camera=CameraConfig(64, 48))
        try:
            p = w.pose()
            assert math.hypot(p.x - w.scene.start.x, p.y - w.scene.start.y) < 0.02
            assert abs(p.yaw - w.scene.start.yaw) < 0.01
            w.advance(1.0)  # no command: it stays put
            q = w.pose()
            assert math.hypot(q.x - p.x, q.y - p.y) < 0.01
        finally:
            w.close()


def test_teleoperator_drives_round_a_corner_on_the_path(world):
    """Pure pursuit from 10 m before the first corner of train-1 to 25 m further, at 0.8 m/s: it
    arrives and stays within 0.3 m of the route (the narrowest path is 3 m wide)."""
    r = world.scene.route
    s0 = float(r.project(district.node(7, 0))[0][0]) - 10.0
    x, y = r.point_at(s0)
    world.reset(Pose2D(float(x), float(y), r.heading_at(s0)))
    pilot = PurePursuit(r, PursuitConfig(speed=0.8, lookahead=0.8))
    progress = RouteProgress(r, (x, y))
    worst = 0.0
    while world.t < 60.0 and progress.value < 25.0:
        world.apply(pilot.command(world.pose()))
        world.advance(0.05)
        p = world.pose()
        progress.update((p.x, p.y))
        worst = max(worst, abs(float(r.project(np.array([p.x, p.y]))[1][0])))
    assert progress.value >= 25.0, f"{progress.value:.1f} m in {world.t:.0f} s"
    assert worst < 0.3
