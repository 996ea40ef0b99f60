"""The district: an outdoor workspace at the DSL paper's scale, 8 x 5 place cells of 30 m x 30 m
(DSL Sec. III), 240 m x 150 m, with a crossing of two roads in every cell and the routes of
scenes.district_roads as its variants ("train-1" .. "train-3", "test-1", "test-2"; "default" =
"train-3", the 650 m perimeter loop).

Each cell has its own character (scenes.district_cells: kind, facade colours and heights, tree
species, a landmark no other cell has, sign pictures) so that a place classifier can tell the
cells apart from the robot's camera. The ground is one invisible collision plane at z = 0 (what
World._ground_z and the wheels stand on) under one visual tile per cell: a thin box without
contact whose top is flush with the plane, textured with the cell's roads and markings, named
`cellNN_ground`. A ground shift is a material swap on one tile. Outside the cells a plain field
and a tree line close the view. Layout and textures are fixed (TEXTURE_SEED): the same district
everywhere. Geom names start with their cell's region name (`cell07_...`).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from dm_control import mjcf

from nav.types import Pose2D
from scenes import district_parts as parts
from scenes import textures
from scenes.district_cells import Cell, CellStyle, Layout, furnish, style
from scenes.district_ground import paint_tile
from scenes.district_roads import (DEFAULT, GRID, ROAD_X, ROAD_Y, TESTING, TRAINING, all_routes, node, road_segments,
                                   route)
from scenes.placement import ROUTE_CLEARANCE, Segments
from scenes.props import Builder, configure_visual
from scenes.route import Route
from scenes.spec import SceneSpec

TEXTURE_SEED = 3110  # fixed: the same district everywhere
VARIANTS = ("default",) + TRAINING + TESTING
KINDS = (  # one letter per cell, west to east; the first string is the southern row (iy = 0)
    "ITTKCPPS",
    "TCKTPSCI",
    "PTITCKTP",
    "SKCPTIPC",
    "CPTSKTIT",
)
"""Kind of each cell: T town, C campus, P park, K parking, S sports, I industrial."""
_KIND = {"T": "town", "C": "campus", "P": "park", "K": "parking", "S": "sports", "I": "industrial"}
TILE_HALF_Z = 0.05  # ground tiles: boxes 10 cm thick, top at z = 0
OUTER_M = 300.0  # the field beyond the cells reaches this far from their edge (m)
TREELINE_M = 25.0  # distance (m) of the tree line from the cells' edge


def cell_name(index: int) -> str:
    """Region name of cell `index` (CellGrid numbering, row by row from the south-west)."""
    return f"cell{index:02d}"


def cell_regions() -> dict[str, tuple[float, float, float, float]]:
    """Every cell's rectangle (x0, y0, x1, y1), m, by region name."""
    return {cell_name(i): GRID.rect(i) for i in range(GRID.n_cells)}


@lru_cache(maxsize=None)
def styles() -> tuple[CellStyle, ...]:
    """Every cell's CellStyle (fixed by TEXTURE_SEED): landmarks are a permutation of all shape x
    colour pairs, so no two cells share one."""
    nx, ny = GRID.shape
    assert len(KINDS) == ny and all(len(row) == nx for row in KINDS), "KINDS must be one letter per cell"
    n_col = len(parts.LANDMARK_COLOURS)
    perm = np.random.default_rng([TEXTURE_SEED, 0]).permutation(len(parts.LANDMARK_SHAPES) * n_col)
    out = []
    for idx in range(GRID.n_cells):
        ix, iy = idx % nx, idx // nx
        c = int(perm[idx % len(perm)])
        lm = (parts.LANDMARK_SHAPES[c // n_col], parts.LANDMARK_COLOURS[c % n_col])
        out.append(style(idx, _KIND[KINDS[iy][ix]], lm, np.random.default_rng([TEXTURE_SEED, 1, idx])))
    return tuple(out)


# Encoded textures, made once per process: pure functions of the seed and the cell.
@lru_cache(maxsize=None)
def _bay_png(idx: int) -> bytes:
    st = styles()[idx]
    return textures.png(textures.facade_bay(np.random.default_rng([TEXTURE_SEED, 2, idx]), st.wall, st.glass,
                                            st.facade)).contents


@lru_cache(maxsize=None)
def _board_png(idx: int, k: int) -> bytes:
    return textures.png(textures.poster(np.random.default_rng([TEXTURE_SEED, 5, idx, k]), 128, 96)).contents


@lru_cache(maxsize=None)
def _tile_png(idx: int, patches: tuple) -> bytes:
    st = styles()[idx]
    ix, iy = idx % GRID.shape[0], idx // GRID.shape[0]
    img = paint_tile(np.random.default_rng([TEXTURE_SEED, 6, idx]), GRID.rect(idx), ROAD_X[ix], ROAD_Y[iy], st.surface,
                     st.grass, patches, zebra=st.kind == "town")
    return textures.png(img).contents


@lru_cache(maxsize=None)
def _outer_pngs() -> tuple[bytes, bytes]:
    rng = np.random.default_rng([TEXTURE_SEED, 7])
    field = textures.grass(rng, (0.3, 0.46, 0.2), 256)
    trees = textures.foliage(rng, ((0.15, 0.32, 0.12), (0.22, 0.4, 0.16), (0.1, 0.25, 0.1)), size=128, blobs=900)
    return textures.png(field).contents, textures.png(trees).contents


def _texture(b: Builder, data: bytes) -> mjcf.Element:
    return b.root.asset.add("texture", name=b.name("tex"), type="2d", file=mjcf.Asset(data, ".png"))


def build(variant: str = "default", offscreen: tuple[int, int] = (640, 480)) -> SceneSpec:
    """Build the district MJCF with the route of `variant` (one of VARIANTS)."""
    root = mjcf.RootElement(model="district")
    configure_visual(root, offscreen)
    root.visual.headlight.ambient = [0.35, 0.35, 0.35]
    # coarser spheres and cylinders: hundreds of trees and posts are the frame's triangle budget
    root.visual.quality.numslices = 12
    root.visual.quality.numstacks = 6
    root.visual.quality.numquads = 1
    b = Builder(root, np.random.default_rng([TEXTURE_SEED, 3]))
    root.asset.add("texture", name="sky", type="skybox", builtin="gradient", rgb1=[0.55, 0.7, 0.95],
                   rgb2=[0.95, 0.96, 1.0], width=128, height=128)
    root.worldbody.add("light", name="sun", directional=True, castshadow=False, pos=[0, 0, 80], dir=[0.4, 0.3, -1.0],
                       diffuse=[0.75, 0.72, 0.65], specular=[0.1, 0.1, 0.1])
    # the ground the wheels stand on: a plane in group 5 (never drawn), so the tiles cannot z-fight with it
    root.worldbody.add("geom", name="ground_plane", type="plane", size=[GRID.shape[0] * GRID.size + OUTER_M,
                                                                         GRID.shape[1] * GRID.size + OUTER_M, 1.0],
                       group=5, friction=[1.0, 0.005, 0.0001], rgba=[0.3, 0.3, 0.3, 1])
    _outside(b)

    routes = Segments.of(r.vertices for r in all_routes().values())
    lay = Layout(b, parts.Materials(b), routes)
    nx = GRID.shape[0]
    landmarks: list[tuple[float, float, float, float]] = []
    for idx, st in enumerate(styles()):
        ix, iy = idx % nx, idx // nx
        rect = GRID.rect(idx)
        cell = Cell(st, rect, (ROAD_X[ix], ROAD_Y[iy]), np.random.default_rng([TEXTURE_SEED, 4, idx]))
        lay.routes = routes.near(rect, 2 * ROUTE_CLEARANCE)
        lay.solids, lay.crowns = [], []  # objects stay inside their cell: only its own can collide
        bay = _texture(b, _bay_png(idx))
        boards = [root.asset.add("material", name=f"{cell_name(idx)}_board{k}", specular=0.2,
                                 texture=_texture(b, _board_png(idx, k))) for k in range(3)]
        furnish(lay, cell, bay, boards)
        _ground_tile(b, idx, cell)
        landmarks += [f.rect for f in lay.solids if f.z1 >= 6.0]

    r = route_of(variant)
    start = Pose2D(*(float(v) for v in r.point_at(0.0)), r.heading_at(0.0))
    return SceneSpec("district", variant, root, r, start, cell_regions(), offscreen,
                     footprints=landmarks, cells=GRID)


def _ground_tile(b: Builder, idx: int, cell: Cell) -> None:
    x0, y0, x1, y1 = cell.rect
    name = cell_name(idx)
    mat = b.root.asset.add("material", name=f"{name}_ground_mat", specular=0.05,
                           texture=_texture(b, _tile_png(idx, tuple(cell.patches))))
    b.root.worldbody.add("geom", name=f"{name}_ground", type="box", pos=[(x0 + x1) / 2, (y0 + y1) / 2, -TILE_HALF_Z],
                         size=[(x1 - x0) / 2, (y1 - y0) / 2, TILE_HALF_Z], material=mat, contype=0, conaffinity=0)


def _outside(b: Builder) -> None:
    """The field round the cells (four boxes, flush with the tiles) and a tree line TREELINE_M out."""
    gx0, gy0 = GRID.origin
    gx1, gy1 = gx0 + GRID.shape[0] * GRID.size, gy0 + GRID.shape[1] * GRID.size
    field_png, trees_png = _outer_pngs()
    field_mat = b.root.asset.add("material", name="outer_field_mat", texture=_texture(b, field_png),
                                 texrepeat=[60, 60], specular=0.05)
    o = OUTER_M
    for k, (x0, y0, x1, y1) in enumerate(((gx0 - o, gy0 - o, gx1 + o, gy0), (gx0 - o, gy1, gx1 + o, gy1 + o),
                                          (gx0 - o, gy0, gx0, gy1), (gx1, gy0, gx1 + o, gy1))):
        b.root.worldbody.add("geom", name=f"outer_field{k}", type="box", material=field_mat, contype=0, conaffinity=0,
                             pos=[(x0 + x1) / 2, (y0 + y1) / 2, -TILE_HALF_Z],
                             size=[(x1 - x0) / 2, (y1 - y0) / 2, TILE_HALF_Z])
    trees = b.root.asset.add("material", name="outer_trees_mat", texture=_texture(b, trees_png),
                             texrepeat=[40, 2], specular=0.0)
    t, h = TREELINE_M, 9.0
    for k, (cx, cy, hx, hy) in enumerate((((gx0 + gx1) / 2, gy0 - t, (gx1 - gx0) / 2 + t, 2.0),
                                          ((gx0 + gx1) / 2, gy1 + t, (gx1 - gx0) / 2 + t, 2.0),
                                          (gx0 - t, (gy0 + gy1) / 2, 2.0, (gy1 - gy0) / 2 + t),
                                          (gx1 + t, (gy0 + gy1) / 2, 2.0, (gy1 - gy0) / 2 + t))):
        b.root.worldbody.add("geom", name=f"outer_trees{k}", type="box", pos=[cx, cy, h / 2], size=[hx, hy, h / 2],
                             material=trees, contype=0, conaffinity=0)


def route_of(variant: str) -> Route:
    """The route of `variant` (one of VARIANTS), without building the scene."""
    return route(DEFAULT if variant == "default" else variant)


__all__ = ["GRID", "KINDS", "TESTING", "TRAINING", "VARIANTS", "all_routes", "build", "cell_name", "cell_regions",
           "node", "road_segments", "route_of", "styles"]
