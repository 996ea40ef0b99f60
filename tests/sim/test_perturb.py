"""Perturbations do what they say, by measurement: lighting levels, domain shift, camera effects,
odometry errors, sideways pushes, start poses and kidnaps (SSM-Nav Sec. IV-A)."""
from __future__ import annotations

import math
from functools import lru_cache

import mujoco
import numpy as np
import pytest

import scenes
from nav.errors import ConfigError
from nav.types import Command, Frame, Odometry, Pose2D
from scenes.route import RouteProgress
from sim.perturb import (PERTURBATIONS, TORCH_LIGHT, CameraEffects, CellShift, DomainShift, Kidnap, Lighting, LightingChange,
                         OdometryError,
                         SidewaysPush, StartPose, robot_collides)
from sim.robot import CameraConfig
from sim.world import World

SMALL = CameraConfig(width=64, height=48)
VIEW = CameraConfig(width=160, height=120)  # the trials' camera
# four views along the lab loop, each facing along the route
LOOP_VIEWS = (Pose2D(0.0, -3.25, 0.0), Pose2D(5.25, 0.0, math.pi / 2), Pose2D(-2.0, 3.25, math.pi),
              Pose2D(-5.25, 0.0, -math.pi / 2))
EAST_VIEW = Pose2D(5.25, -1.0, math.pi / 2)   # looks north along the east side: sees region "east"
WEST_VIEW = Pose2D(-5.25, 0.0, math.pi)        # faces the west wall: sees nothing of region "east"


def _world(*perturbations, camera: CameraConfig = SMALL, variant: str = "default", seed: int = 0, **kw) -> World:
    return World(scenes.build("lab", variant), camera=camera, seed=seed, perturbations=list(perturbations), **kw)


def _views(world: World, poses) -> list[np.ndarray]:
    out = []
    for p in poses:
        world.teleport(p)
        out.append(world.render()[0])
    return out


def _segmentation(world: World) -> np.ndarray:
    """Geom id per pixel (-1 where no geom) of the robot's camera."""
    r = world.renderer
    r.enable_segmentation_rendering()
    r.update_scene(world.data, camera=world._cam)
    seg = r.render().copy()
    r.disable_segmentation_rendering()
    return np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)


def _geoms(world: World, prefix: str) -> list[int]:
    m = world.model
    return [i for i in range(m.ngeom) if m.geom_bodyid[i] == 0 and m.geom(i).name.startswith(prefix)]


# --- lighting ---------------------------------------------------------------------------------------

@lru_cache(maxsize=None)
def _brightness(level, torch: bool | None = None) -> tuple[float, ...]:
    """Mean image brightness (0-255) at LOOP_VIEWS with the trials' camera, per lighting level."""
    world = _world(Lighting(level, torch=torch), camera=VIEW)
    out = tuple(float(im.mean()) for im in _views(world, LOOP_VIEWS))
    world.close()
    return out


def test_bright_is_the_lab_as_built():
    plain, lit = _world(camera=VIEW), _world(Lighting("bright"), camera=VIEW)
    for a, b in zip(_views(plain, LOOP_VIEWS), _views(lit, LOOP_VIEWS)):
        assert np.array_equal(a, b)


def test_dark_is_over_4x_darker_than_bright_and_very_dark_over_2x_darker_still():
    bright, dark, very_dark = (np.mean(_brightness(lv)) for lv in ("bright", "dark", "very-dark"))
    # measured 153.2 / 26.6 / 10.0 (ratios 5.8 and 2.7)
    assert dark <= bright / 4.0
    assert very_dark <= dark / 2.0
    assert very_dark > 3.0  # the torch keeps the very dark room visible


def test_very_dark_room_is_lit_by_the_torch():
    world = _world(Lighting("very-dark"), camera=VIEW)
    with_torch = np.mean([im.mean() for im in _views(world, LOOP_VIEWS)])
    world.model.light_active[world.model.light(f"husky_like/{TORCH_LIGHT}").id] = 0
    without = np.mean([im.mean() for im in _views(world, LOOP_VIEWS)])
    assert with_torch >= 3.0 * without  # measured 10.0 vs 1.8
    assert without < 4.0  # "as dark as possible": near black without the torch
    assert Lighting(0.0).torch_on is False and Lighting("very-dark").torch_on is True


def test_continuous_level_brightens_monotonically_through_the_named_levels():
    levels = (0.0, 0.25, 0.5, 0.75, 1.0)
    means = [np.mean(_brightness(lv)) for lv in levels]
    # measured 1.8, 14.2, 26.6, 127.6, 153.2: each step at least 10 % brighter (the least, 0.75 -> 1, is 20 %)
    assert all(b >= 1.1 * a for a, b in zip(means, means[1:])), means
    assert _brightness(0.5) == _brightness("dark")
    assert _brightness(1.0) == _brightness("bright")
    assert _brightness(0.0, torch=True) == _brightness("very-dark")


def test_torch_beside_all_room_lights_is_refused_naming_the_field():
    with pytest.raises(ConfigError, match=r"lighting\.torch .*8"):
        _world(Lighting(1.0, torch=True))


# --- domain shift ------------------------------------------------------------------------------------

def test_shift_in_a_region_changes_only_views_of_that_region():
    shift = DomainShift(regions=("east",), posters="new", floor="snow", move=0.4, recolour=0.8)
    plain, shifted = _world(camera=VIEW), _world(shift, camera=VIEW)
    (west0, east0), (west1, east1) = _views(plain, (WEST_VIEW, EAST_VIEW)), _views(shifted, (WEST_VIEW, EAST_VIEW))
    assert np.array_equal(west0, west1)
    changed = np.any(east0 != east1, axis=2).mean()
    assert changed >= 0.10  # measured 0.24 of the pixels (the snow patch, a new poster)


def test_swapped_posters_change_the_image_on_posters_only():
    plain, shifted = _world(camera=VIEW), _world(DomainShift(posters="swap"), camera=VIEW)
    posters = _geoms(plain, "poster")
    assert np.all(plain.model.geom_matid[posters] != shifted.model.geom_matid[posters])  # none keeps its own
    assert sorted(plain.model.geom_matid[posters]) == sorted(shifted.model.geom_matid[posters])  # a permutation
    for pose in LOOP_VIEWS[:2]:
        (a,), (b,) = _views(plain, [pose]), _views(shifted, [pose])
        on_poster = np.isin(_segmentation(plain), posters)
        diff = np.any(a != b, axis=2)
        assert diff.sum() >= 100 and not diff[~on_poster].any()


def test_removed_objects_are_invisible_and_intangible():
    cam = CameraConfig(width=64, height=48, depth=True)
    plain, shifted = _world(camera=cam), _world(DomainShift(kinds=("crate",), remove_fraction=1.0), camera=cam)
    pose = Pose2D(1.75, -3.0, -math.pi / 2)  # looks south at the crate at (1.75, -4.5)
    crates = _geoms(plain, "crate")
    plain.teleport(pose)
    shifted.teleport(pose)
    seen = np.isin(_segmentation(plain), crates)
    assert seen.sum() >= 50
    assert not np.isin(_segmentation(shifted), crates).any()
    (_, d0), (_, d1) = plain.render(), shifted.render()
    assert np.all(d1[seen] > d0[seen] + 0.3)  # depth rays now pass where the crate was
    # and the robot can stand where a crate stands (no contact)
    assert robot_collides(plain, Pose2D(1.75, -4.5, 0.0)) and not robot_collides(shifted, Pose2D(1.75, -4.5, 0.0))


def test_new_floor_changes_floor_pixels_only():
    plain, shifted = _world(camera=VIEW), _world(DomainShift(floor="snow"), camera=VIEW)
    pose = LOOP_VIEWS[0]
    (a,), (b,) = _views(plain, [pose]), _views(shifted, [pose])
    floor = _segmentation(plain) == plain.model.geom("floor").id
    assert floor.mean() >= 0.2
    assert not np.any(a[~floor] != b[~floor])
    assert b[floor].mean() >= a[floor].mean() + 40  # snow is near white: measured +88


def test_moved_props_keep_their_shape_move_the_stated_distance_and_collide_there():
    move, regions = 1.5, ("west", "centre")
    plain, shifted = _world(), _world(DomainShift(regions=regions, move=move, kinds=("table", "crate", "cabinet")))
    m = plain.model
    d = shifted.model.geom_pos - m.geom_pos
    moved = set(np.flatnonzero(np.linalg.norm(d, axis=1) > 1e-9))
    np.testing.assert_allclose(np.linalg.norm(d[sorted(moved), :2], axis=1), move, atol=1e-9)
    assert np.all(d[:, 2] == 0)
    rects = [scenes.build("lab").regions[r] for r in regions]

    def inside(i: int) -> bool:
        x, y = m.geom_pos[i, :2]
        return any(x0 <= x <= x1 and y0 <= y <= y1 for x0, y0, x1, y1 in rects)

    names = {i: m.geom(i).name for i in np.flatnonzero(m.geom_bodyid == 0)}
    tops = [i for i, n in names.items() if n.startswith("table") and m.geom_size[i, 2] == 0.02]
    for top in tops:  # props.table adds a top, then its four legs: they move as one, by the top's centre
        table = list(range(top, top + 5))
        assert all((i in moved) == inside(top) for i in table), names[top]
        assert np.ptp(d[table], axis=0).max() < 1e-12
    assert any(top in moved for top in tops) and not all(top in moved for top in tops)
    for i, name in names.items():
        if not name.startswith("table"):
            assert (i in moved) == (inside(i) and name.startswith(("crate", "cabinet"))), name
    crate = next(i for i in moved if m.geom(i).name.startswith("crate"))
    new_xy = shifted.model.geom_pos[crate, :2]
    # the midphase would miss a geom moved after compilation: the robot must touch it at its new place
    assert robot_collides(shifted, Pose2D(*map(float, new_xy), 0.0))
    assert not robot_collides(shifted, Pose2D(0.0, -3.25, 0.0))  # and not everywhere: the route's start is free


def test_moved_props_land_inside_the_lab_clear_of_the_walls_and_the_route():
    plain, shifted = _world(), _world(DomainShift(move=1.0, seed=3))
    m, ms = plain.model, shifted.model
    moved = np.flatnonzero(np.linalg.norm(ms.geom_pos - m.geom_pos, axis=1) > 1e-9)
    assert len(moved) >= 10  # measured: 14 geoms (10 props) of the lab's props find a free spot 1 m away
    half = 7.01, 5.01  # the lab's inner walls (14 m x 10 m), and the overlap check's 1 cm
    route = shifted.scene.route.point_at(np.arange(0.0, shifted.scene.route.length, 0.05))
    for i in moved:
        ext = np.abs(shifted.data.geom_xmat[i].reshape(3, 3)) @ ms.geom_size[i]
        lo, hi = ms.geom_pos[i, :2] - ext[:2], ms.geom_pos[i, :2] + ext[:2]
        assert np.all(np.abs(lo) <= half) and np.all(np.abs(hi) <= half), m.geom(i).name
        gap = np.maximum(np.maximum(lo - route, route - hi), 0.0)
        assert np.linalg.norm(gap, axis=1).min() >= 0.335, m.geom(i).name  # the robot's half-width
    # the robot still drives the route: nothing landed on it
    assert not any(robot_collides(shifted, Pose2D(*map(float, p), 0.0)) for p in route[::20])


def test_changed_rects_are_the_shifted_regions_or_the_changed_footprints():
    lab = scenes.build("lab")
    world = _world(DomainShift(regions=("east",), floor="snow"))
    assert world.perturbations[0].changed_rects(world) == [tuple(map(float, lab.regions["east"]))]
    assert _world(DomainShift(regions=("east",))).perturbations[0].changed_rects(world) == []  # changes nothing
    added = _world(DomainShift(add=((1.5, -2.0),), add_size=0.5))
    (x0, y0, x1, y1), = added.perturbations[0].changed_rects(added)
    assert x0 <= 1.5 <= x1 and y0 <= -2.0 <= y1 and 0.5 <= x1 - x0 <= 0.71  # the box's footprint, yaw drawn
    assert DomainShift().changed_rects(world) == []  # a perturbation of another world knows nothing of this one


def test_added_box_is_seen_and_blocks_the_robot():
    cam = CameraConfig(width=64, height=48, depth=True)
    world = _world(DomainShift(add=((1.5, -3.25),), add_size=0.5), camera=cam, variant="short")
    world.teleport(Pose2D(0.0, -3.25, 0.0))
    _, depth = world.render()
    # the camera is 0.45 m ahead of the base; the box's face is 0.25 (yaw 0) to 0.354 m (yaw 45 deg)
    # before its centre: 0.70 to 0.80 m from the camera (the box's yaw is drawn from the seed)
    assert 0.69 <= float(depth[36, 32]) <= 0.81
    world.apply(Command(0.35, 0.0))
    world.advance(6.0)  # 2.1 m of driving if nothing were in the way
    assert 0.5 <= world.pose().x <= 1.5 - 0.25 - 0.495 + 0.01  # stopped with the chassis' front at the box


def test_same_seed_same_shift_other_seed_other_shift():
    kw = dict(move=0.3, remove_fraction=0.5, recolour=0.5)
    a, b, c = (_world(DomainShift(seed=s, **kw)) for s in (3, 3, 4))
    for name in ("geom_pos", "geom_group", "mat_rgba", "geom_rgba"):
        assert np.array_equal(getattr(a.model, name), getattr(b.model, name))
    assert not np.array_equal(a.model.geom_pos, c.model.geom_pos)


def test_reset_gives_the_same_shift_again():
    world = _world(DomainShift(move=0.3, posters="swap", remove_fraction=0.3))
    before = world.model.geom_pos.copy(), world.model.geom_matid.copy(), world.model.geom_group.copy()
    world.reset()
    after = world.model.geom_pos, world.model.geom_matid, world.model.geom_group
    assert all(np.array_equal(x, y) for x, y in zip(before, after))


# --- camera ------------------------------------------------------------------------------------------

def _frame(image: np.ndarray) -> Frame:
    return Frame(0.0, image, None, Odometry(0.0, 0.0, 0.0, 0.0))


def test_camera_noise_has_the_stated_std_and_is_seeded():
    flat = np.full((120, 160, 3), 128, np.uint8)
    cam = CameraEffects(noise_std=8.0)
    out = cam.on_observe(_frame(flat), np.random.default_rng(1)).image
    assert out.astype(float).std() == pytest.approx(8.0, rel=0.10)
    assert abs(out.astype(float).mean() - 128) < 0.2  # zero mean
    assert np.array_equal(out, cam.on_observe(_frame(flat), np.random.default_rng(1)).image)
    assert not np.array_equal(out, cam.on_observe(_frame(flat), np.random.default_rng(2)).image)


def test_exposure_scales_the_mean_of_the_observed_image():
    plain, dim = _world(camera=VIEW), _world(CameraEffects(exposure=0.5), camera=VIEW)
    a, b = plain.observe().image.astype(float), dim.observe().image.astype(float)
    assert b.mean() == pytest.approx(0.5 * a.mean(), rel=0.01)


def test_gamma_above_one_darkens_mid_tones():
    mid = np.full((8, 8, 3), 128, np.uint8)
    out = CameraEffects(gamma=2.0).apply(mid, np.random.default_rng(0))
    assert int(out[0, 0, 0]) == round(255 * (128 / 255) ** 2)


def test_motion_blur_cuts_horizontal_gradient_energy():
    world = _world(camera=VIEW)
    image = world.render()[0]
    blurred = CameraEffects(blur_px=9).apply(image, np.random.default_rng(0)).astype(float)
    img = image.astype(float)

    def energy(x: np.ndarray, axis: int) -> float:
        return float((np.diff(x, axis=axis) ** 2).sum())

    assert energy(blurred, 1) <= 0.3 * energy(img, 1)  # horizontal: measured 0.06
    assert energy(blurred, 0) >= 0.5 * energy(img, 0)  # vertical: measured 0.75 (edges across rows survive)


# --- odometry ----------------------------------------------------------------------------------------

def _straight_drive(*perturbations) -> tuple[float, float]:
    world = _world(*perturbations)
    world.apply(Command(0.35, 0.0))
    world.advance(1.0)
    d0, h0 = world.odometry.distance, world.odometry.heading
    world.advance(4.0)
    return world.odometry.distance - d0, world.odometry.heading - h0


def test_odometry_scale_error_drifts_heading_as_configured():
    scale, track = 0.02, 0.555
    d_ok, h_ok = _straight_drive()
    d_bad, h_bad = _straight_drive(OdometryError(scale_right=scale))
    # the right wheel reads 2 % long: heading drifts by scale * d / track, distance by scale / 2
    assert h_bad - h_ok == pytest.approx(scale * d_ok / track, rel=0.05)
    assert d_bad / d_ok == pytest.approx(1 + scale / 2, abs=0.002)


# --- displacements -----------------------------------------------------------------------------------

def _drive_with(world: World, seconds: float, dt: float = 0.2):
    """Drive straight as the closed loop steps (perturb, then act); per step: (t, s, pose before and
    after the perturbation, odometric distance before and after)."""
    tracker = RouteProgress(world.scene.route, (world.pose().x, world.pose().y))
    world.apply(Command(0.35, 0.0))
    steps = []
    while world.t < seconds:
        p0 = world.pose()
        s = tracker.update((p0.x, p0.y))
        d0 = world.odometry.distance
        world.perturb(s)
        steps.append((world.t, s, p0, world.pose(), d0, world.odometry.distance))
        world.advance(dt)
    return steps


def _jumps(steps, tol: float = 0.01) -> list[int]:
    return [k for k, (_, _, a, b, _, _) in enumerate(steps) if math.hypot(b.x - a.x, b.y - a.y) > tol]


@pytest.mark.parametrize("distance", [0.8, -0.5])
def test_sideways_push_moves_the_robot_once_perpendicular_to_its_heading(distance):
    at = 1.0
    world = _world(SidewaysPush(at_m=at, distance_m=distance), variant="short")
    steps = _drive_with(world, 6.0)
    jumps = _jumps(steps)
    assert len(jumps) == 1
    k = jumps[0]
    _, s, a, b, _, _ = steps[k]
    assert s >= at and steps[k - 1][1] < at  # at the first step that reached at_m
    dx, dy = b.x - a.x, b.y - a.y
    along = dx * math.cos(a.yaw) + dy * math.sin(a.yaw)
    left = -dx * math.sin(a.yaw) + dy * math.cos(a.yaw)
    assert abs(left - distance) <= 0.02 and abs(along) <= 0.02
    assert abs(b.yaw - a.yaw) <= 1e-6
    # it stays pushed: the robot drives on parallel to the route, `distance` to its left
    end = world.pose()
    lateral = world.scene.route.project(np.array([end.x, end.y]))[1][0]
    assert lateral == pytest.approx(distance, abs=0.02)


def test_start_pose_places_the_robot_at_the_stated_offset():
    sp = StartPose(lateral_m=0.6, along_m=-0.4, heading_rad=0.3, s_m=2.0)
    world = _world(sp)
    p = world.pose()  # after the reset's settling steps
    route = world.scene.route
    x, y = route.point_at(2.0)
    h = route.heading_at(2.0)  # the lab loop runs +x along y = -3.25 from (0, -3.25)
    ex, ey = x - 0.4 * math.cos(h) - 0.6 * math.sin(h), y - 0.4 * math.sin(h) + 0.6 * math.cos(h)
    assert math.hypot(p.x - ex, p.y - ey) <= 0.01
    assert abs((p.yaw - h - 0.3 + math.pi) % (2 * math.pi) - math.pi) <= 0.01
    assert (ex, ey) == pytest.approx((1.6, -2.65))


def test_kidnap_teleports_to_the_given_pose_at_the_given_time_unknown_to_odometry():
    target = Pose2D(-1.0, -2.2, 1.0)  # a free spot between the pillar and the route
    world = _world(Kidnap(at_s=1.0, x=target.x, y=target.y, yaw=target.yaw))
    steps = _drive_with(world, 3.0)
    jumps = _jumps(steps)
    assert len(jumps) == 1
    t, _, _, b, d0, d1 = steps[jumps[0]]
    assert t >= 1.0 and steps[jumps[0] - 1][0] < 1.0
    assert math.hypot(b.x - target.x, b.y - target.y) <= 0.01 and abs(b.yaw - target.yaw) <= 0.01
    assert d1 == d0  # the odometry is not told


def test_random_kidnap_lands_on_free_floor_near_the_route_and_is_seeded():
    def landing(seed: int) -> Pose2D:
        world = _world(Kidnap(at_s=0.0, random=True, max_route_distance_m=1.0), seed=seed)
        world.perturb(0.0)
        p = world.pose()
        assert abs(world.scene.route.project(np.array([p.x, p.y]))[1][0]) <= 1.0
        assert not robot_collides(world, p)
        return p

    a, b, c = landing(5), landing(5), landing(6)
    assert a == b and a != c


# --- validation and registry -------------------------------------------------------------------------

@pytest.mark.parametrize("make, field", [
    (lambda: Lighting("dim"), "lighting.level"),
    (lambda: Lighting(1.5), "lighting.level"),
    (lambda: Lighting(torch_cutoff_deg=120), "lighting.torch_cutoff_deg"),
    (lambda: DomainShift(remove_fraction=2.0), "domain-shift.remove_fraction"),
    (lambda: DomainShift(floor="grass"), "domain-shift.floor"),
    (lambda: DomainShift(posters="shuffle"), "domain-shift.posters"),
    (lambda: DomainShift(add=((1.0,),)), "domain-shift.add"),
    (lambda: CameraEffects(noise_std=-1.0), "camera.noise_std"),
    (lambda: CameraEffects(blur_px=2.5), "camera.blur_px"),
    (lambda: OdometryError(slip=1.0), "odometry.slip"),
    (lambda: SidewaysPush(at_m=-1.0), "sideways-push.at_m"),
    (lambda: StartPose(lateral_m=float("nan")), "start-pose.lateral_m"),
    (lambda: Kidnap(), "kidnap.at_s"),
    (lambda: Kidnap(at_s=1.0, x=0.0, y=0.0), "kidnap.yaw"),
])
def test_bad_parameters_are_refused_naming_the_field(make, field):
    with pytest.raises(ConfigError, match=rf"^{field.replace('.', '[.]')} "):
        make()


def test_unknown_region_is_refused_listing_the_regions():
    with pytest.raises(ConfigError, match=r"domain-shift\.regions .*centre, east, north, south, west.*attic"):
        _world(DomainShift(regions=("attic",)))


def test_every_perturbation_is_registered_under_its_scenario_name():
    assert {k: v for k, v in PERTURBATIONS.items() if v.__module__.startswith("sim.perturb.")} == {
        "lighting": Lighting, "domain-shift": DomainShift, "camera": CameraEffects, "odometry": OdometryError,
        "sideways-push": SidewaysPush, "start-pose": StartPose, "kidnap": Kidnap, "cell-shift": CellShift,
        "lighting-change": LightingChange}


def test_a_wrong_region_name_fails_before_the_teach_run(tmp_path):
    from sim.trial import TrialConfig, run_trial

    config = TrialConfig(variant="short", repeat_conditions=(DomainShift(regions=("nowhere",), floor="snow"),))
    with pytest.raises(ConfigError, match="domain-shift.regions is not a region of scene 'lab'"):
        run_trial(config, extractor=None, out_dir=tmp_path / "run")  # no extractor: nothing may run
    assert not (tmp_path / "run").exists()
