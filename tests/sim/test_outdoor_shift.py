"""The outdoor cell shift does what it says, by measurement: each kind changes the pixels of its
cell and nothing outside the shifted cells; added objects keep clear of routes and objects; bad
configurations are errors that name the field (DSL Sec. I: snow, leaves, construction, moved objects)."""
from __future__ import annotations

import math
import re
from functools import lru_cache

import mujoco
import numpy as np
import pytest

import scenes
from nav.errors import ConfigError
from nav.types import Pose2D
from scenes import district
from scenes.placement import ROUTE_CLEARANCE, as_array, geom_footprint, overlapping
from sim.perturb import PERTURBATIONS, CellShift
from sim.perturb.base import changed_rects
from sim.robot import CameraConfig
from sim.world import World

CAM = CameraConfig(160, 120)
ROUTE = "train-1"  # runs along every east-west road: it enters every cell
# Each world shifts several cells, one kind per cell, in cells far apart; no cell of column 0
# (x < -90 m) is shifted, so a view there facing west sees nothing shifted.
GROUPS: tuple[dict[str, tuple[str, dict]], ...] = (
    {"snow": ("cell02", {"ground": "snow"}), "autumn": ("cell05", {"foliage": "autumn"}),
     "cars moved": ("cell21", {"cars_moved": 1.0}), "construction": ("cell12", {"construction": 1}),
     "dusk": ("cell38", {"dusk": 0.7})},
    {"leaves": ("cell13", {"ground": "leaves"}), "bare": ("cell06", {"foliage": "bare"}),
     "cars removed": ("cell21", {"cars_removed": 1.0}), "cars added": ("cell34", {"cars_added": 4}),
     "hedges cut": ("cell30", {"hedges": "cut"})},
    {"wet": ("cell17", {"ground": "wet"}), "trees removed": ("cell05", {"foliage": "removed"}),
     "hedges removed": ("cell12", {"hedges": "removed"})},
)
LEAST_CHANGED = {"snow": 0.3, "leaves": 0.3, "wet": 0.3, "dusk": 0.3, "autumn": 0.1, "bare": 0.04,
                 "trees removed": 0.1, "construction": 0.05, "cars moved": 0.03, "cars removed": 0.015,
                 "cars added": 0.025, "hedges cut": 0.015, "hedges removed": 0.025}
"""Least fraction of the pixels (changed by more than 20 in a channel, and showing a geom of the
shifted cell before or after) that each kind changes in the view 3 m into its cell along the
route: about half of what was measured (snow 46 %, leaves 46, wet 47, dusk 0.7 59, autumn 21,
bare 7.8, trees removed 21, construction 11, cars moved 7.0, removed 3.3, added 5.1, hedges cut
2.9, removed 5.3)."""
AWAY = Pose2D(-112.0, district.ROAD_Y[3], math.pi)  # in cell 24, facing west, out of the district


def _route_pose(cell: str, ahead: float = 3.0) -> Pose2D:
    """The pose `ahead` m after ROUTE enters `cell`, facing along the route."""
    r = district.route_of(ROUTE)
    s = np.arange(0.0, r.length, 0.25)
    s_in = float(s[np.flatnonzero(district.GRID.cell_of(r.point_at(s)) == int(cell[4:]))[0]]) + ahead
    x, y = r.point_at(s_in)
    return Pose2D(float(x), float(y), r.heading_at(s_in))


def _names(world: World) -> np.ndarray:
    return np.array([world.model.geom(i).name for i in range(world.model.ngeom)] + [""])


def _look(world: World, pose: Pose2D) -> tuple[np.ndarray, np.ndarray]:
    """RGB (int) and the geom name under each pixel ("" for the sky) at `pose`."""
    world.teleport(pose)
    rgb = world.render()[0].astype(int)
    r = world.renderer
    r.enable_segmentation_rendering()
    r.update_scene(world.data, camera=world._cam)
    seg = r.render().copy()
    r.disable_segmentation_rendering()
    ids = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
    return rgb, _names(world)[ids]


def _world(*shifts: CellShift, variant: str = ROUTE, seed: int = 0) -> World:
    return World(scenes.build("district", variant, offscreen=(160, 120)), camera=CAM, seed=seed,
                 perturbations=list(shifts))


@lru_cache(maxsize=None)
def _views(group: int | None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Views (rgb, names) at every kind's pose and at AWAY, unshifted (None) or with GROUPS[group]."""
    kinds = {k: v for g in GROUPS for k, v in g.items()}
    shifts = [] if group is None else [CellShift((cell,), **kw) for cell, kw in GROUPS[group].values()]
    w = _world(*shifts)
    try:
        out = {k: _look(w, _route_pose(cell)) for k, (cell, _) in kinds.items()}
        out["away"] = _look(w, AWAY)
        return out
    finally:
        w.close()


def _changed(group: int, view: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(changed pixels, names before, names after) of a view of GROUPS[group] against the unshifted scene."""
    (a, na), (b, nb) = _views(None)[view], _views(group)[view]
    return np.abs(a - b).max(-1) > 20, na, nb


def _of(names: np.ndarray, cells) -> np.ndarray:
    return np.isin(np.char.partition(names.astype(str), "_")[..., 0], list(cells))


@pytest.mark.parametrize("group,kind", [(g, k) for g, kinds in enumerate(GROUPS) for k in kinds])
def test_each_kind_changes_its_cell(group, kind):
    cell = GROUPS[group][kind][0]
    ch, before, after = _changed(group, kind)
    mine = ch & (_of(before, [cell]) | _of(after, [cell]))
    assert mine.mean() >= LEAST_CHANGED[kind], f"{kind} in {cell}: {100 * mine.mean():.1f} % of the pixels"


@pytest.mark.parametrize("group", range(len(GROUPS)))
def test_nothing_outside_the_shifted_cells_changes(group):
    """In every view, a changed pixel shows a geom of a shifted cell before or after the shift; the
    view from cell 24 facing out of the district (every shifted cell behind it) is identical."""
    cells = [cell for cell, _ in GROUPS[group].values()]
    for view in _views(None):
        ch, before, after = _changed(group, view)
        outside = ch & ~(_of(before, cells) | _of(after, cells))
        assert outside.sum() == 0, f"{view}: {outside.sum()} pixels changed outside {cells}"
    for cell in cells:  # the AWAY view has every shifted cell behind the camera
        x0, y0, x1, y1 = district.GRID.rect(int(cell[4:]))
        assert min(x0, x1) > AWAY.x
    a, b = _views(None)["away"][0], _views(group)["away"][0]
    assert np.array_equal(a, b)
    assert (a.std(axis=(0, 1)) > 5).all()  # it does see something: not an empty sky


def test_changed_rects_are_the_named_cells():
    cells = ("cell09", "cell27")
    w = _world(CellShift(cells, ground="snow"), CellShift(("cell11",), cars_added=0, ground_cover=0.5))
    try:
        assert changed_rects(w) == [pytest.approx(district.GRID.rect(9)), pytest.approx(district.GRID.rect(27))]
        assert w.perturbations[1].changed_rects(w) == []  # asks for no change: changes no place
    finally:
        w.close()


_TYPES = {int(mujoco.mjtGeom.mjGEOM_BOX): "box", int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
          int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid", int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere"}


def test_added_and_moved_objects_keep_clear_of_routes_buildings_and_objects():
    """Every cell gets two construction sites, four cars, and half its cars moved: each new or
    moved geom keeps ROUTE_CLEARANCE from every route (points every 0.1 m) and overlaps no geom of
    another object of its cell (3-D boxes: a car may stand under a tree's crown, not in its trunk;
    objects of other cells are 0.5 m inside those)."""
    shift = CellShift(tuple(district.cell_name(i) for i in range(district.GRID.n_cells)), construction=2,
                      cars_added=4, cars_moved=0.5, seed=3)
    w = _world(shift)
    try:
        m, d = w.model, w.data
        obj = re.compile(r"^(cell\d\d_[a-z]+\d+)_")
        fps: dict[str, list] = {}
        for i in range(m.ngeom):
            name = m.geom(i).name
            hit = obj.match(name)
            if m.geom_bodyid[i] != 0 or not hit:
                continue
            fp = geom_footprint(_TYPES[int(m.geom_type[i])], d.geom_xpos[i], m.geom_size[i],
                                d.geom_xmat[i].reshape(3, 3))
            fps.setdefault(hit.group(1), []).append(fp)
        base = _object_names(scenes.build("district", ROUTE))
        new = [k for k in fps if k not in base]
        moved = [k for k in fps if k in base and "_car" in k and _moved(k, w)]
        assert sum("site" in k for k in new) >= 60 and sum("car" in k for k in new) >= 120 and len(moved) >= 30
        pts = np.vstack([r.point_at(np.arange(0.0, r.length, 0.1)) for r in district.all_routes().values()])
        grid = district.GRID
        ij = np.floor((pts - np.asarray(grid.origin)) / grid.size).astype(int)
        for k in new + moved:
            ix, iy = int(k[4:6]) % grid.shape[0], int(k[4:6]) // grid.shape[0]
            near = pts[(np.abs(ij[:, 0] - ix) <= 1) & (np.abs(ij[:, 1] - iy) <= 1)]  # objects stay in their cell
            for fp in fps[k]:
                dx = np.maximum(np.maximum(fp.x0 - near[:, 0], near[:, 0] - fp.x1), 0.0)
                dy = np.maximum(np.maximum(fp.y0 - near[:, 1], near[:, 1] - fp.y1), 0.0)
                assert np.hypot(dx, dy).min() >= ROUTE_CLEARANCE, k
            others = as_array(f for o, ofps in fps.items() if o != k and o[:6] == k[:6] for f in ofps)
            assert not any(overlapping(fp, others).any() for fp in fps[k]), k
    finally:
        w.close()


def _object_names(spec) -> set[str]:
    obj = re.compile(r"^(cell\d\d_[a-z]+\d+)_")
    return {hit.group(1) for g in spec.mjcf.find_all("geom") if g.name and (hit := obj.match(g.name))}


@lru_cache(maxsize=None)
def _car_bodies() -> dict[str, tuple[float, float]]:
    geoms = scenes.build("district", ROUTE).mjcf.find_all("geom")
    return {g.name[:-5]: (float(g.pos[0]), float(g.pos[1])) for g in geoms
            if g.name and re.match(r"^cell\d\d_car\d+_body$", g.name)}


def _moved(name: str, w: World) -> bool:
    """Whether the car `name` stands 4 m or more from where the unshifted scene has it."""
    x, y = w.data.geom_xpos[w.model.geom(f"{name}_body").id][:2]
    x0, y0 = _car_bodies()[name]
    return math.hypot(x - x0, y - y0) >= 4.0


def test_the_layout_comes_from_the_shift_seed_not_the_world():
    shift = CellShift(("cell12", "cell34"), construction=1, cars_added=3, foliage="removed", foliage_fraction=0.5)
    xml = []
    for rng_seed in (0, 99):
        spec = scenes.build("district")
        shift.on_build(spec.mjcf, None, np.random.default_rng(rng_seed))
        xml.append(spec.mjcf.to_xml_string())
    assert xml[0] == xml[1]
    spec = scenes.build("district")
    CellShift(("cell12", "cell34"), construction=1, cars_added=3, foliage="removed", foliage_fraction=0.5,
              seed=1).on_build(spec.mjcf, None, np.random.default_rng(0))
    assert spec.mjcf.to_xml_string() != xml[0]


def test_reset_is_idempotent():
    w = _world(CellShift(("cell12",), construction=1, dusk=0.5, ground="leaves"))
    try:
        pose = _route_pose("cell12")
        first = _look(w, pose)[0]
        w.reset()
        w.reset()
        assert np.array_equal(_look(w, pose)[0], first)
    finally:
        w.close()


def test_bad_configurations_are_errors_that_name_the_field():
    assert PERTURBATIONS["cell-shift"] is CellShift
    with pytest.raises(ConfigError, match=r"cell-shift\.cells .*cell00, cell01"):
        _world(CellShift(("cell99",), ground="snow"))
    with pytest.raises(ConfigError, match=r"cell-shift\.cells"):
        CellShift(())
    with pytest.raises(ConfigError, match=r"cell-shift\.ground .*snow, leaves, wet"):
        CellShift(("cell01",), ground="mud")
    with pytest.raises(ConfigError, match=r"cell-shift\.cars_added"):
        CellShift(("cell01",), cars_added=-1)
    with pytest.raises(ConfigError, match=r"cell-shift\.cars_moved"):
        CellShift(("cell01",), cars_moved=0.6, cars_removed=0.6)
    with pytest.raises(ConfigError, match=r"cell-shift\.cells .*district"):
        World(scenes.build("lab"), camera=CameraConfig(64, 48), perturbations=[CellShift(("cell01",), dusk=0.5)])
