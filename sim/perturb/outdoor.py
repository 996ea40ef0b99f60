"""Outdoor domain shift in named place cells of the district: snow, leaves or rain on the ground,
trees bare / autumnal / felled, hedges cut, parked cars added / moved / removed, construction sites,
and dusk (the DSL paper's domain-shifted regions, Sec. I: "falling leaves, snow cover, and building
construction", "appearance/removal of landmark objects")."""
from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from dm_control import mjcf

from scenes import district_parts as parts
from scenes import textures
from scenes.district import cell_regions
from scenes.district_roads import all_routes
from scenes.district_cells import PAINTS
from scenes.placement import (ROUTE_CLEARANCE, Footprint, Segments, as_array, find_spot, geom_footprint, is_free,
                              rotation, route_distance)
from scenes.props import Builder
from sim.perturb.base import Perturbation, _as_tuple, _number, _require, register

GROUNDS = ("snow", "leaves", "wet")
FOLIAGE = ("bare", "autumn", "removed")
HEDGES = ("cut", "removed")
DUSK_RGB = (0.3, 0.3, 0.45)
"""Colour factor of a cell's materials at `dusk` 1 (dim, bluish); blended linearly below."""
CUT_HEDGE_M = 0.4  # height (m) of a cut hedge
SITE_SIZES = ((5.0, 3.0), (4.0, 2.5), (3.0, 2.0))
"""Half sizes (along the road, across it) m of a construction site's fence, tried largest first."""
SPOT_CLEARANCE_M = 2.5
"""Least distance (m) of an added or moved object from every route: off the carriageway, not only
the hard minimum ROUTE_CLEARANCE."""
CLEARABLE = ("tree", "conifer", "hedge", "bench", "bin", "lamp")
"""Kinds of object a construction site clears from its plot (never buildings, cars or signs)."""
_OBJECT = re.compile(r"^(cell\d\d)_([a-z]+)(\d+)_")
_SCENE = "district"


@register("cell-shift")
@dataclass(frozen=True)
class CellShift(Perturbation):
    """A changed district in the place cells `cells` (scene regions "cell00" ..), all else untouched.

    Kinds (any combination): `ground` snow / leaves cover a fraction `ground_cover` of each cell's
    ground tile (roads included), "wet" darkens it by up to 45 % and makes it glossier (specular
    0.05 -> 0.5; with per-vertex lighting on a 30 m tile the gloss hardly shows); `foliage` makes a
    fraction `foliage_fraction` of the deciduous trees bare (a smaller grey crown of twigs) or
    autumnal (orange, rust, yellow), or fells that fraction of all trees; `hedges` cut to 0.4 m or
    removed; `cars_removed` / `cars_moved` (fractions of the cells' parked cars; a moved car goes to
    a free spot of its cell at least 4 m away); `cars_added` and `construction` (per cell: cars, and
    fenced sites with a hut, barriers and cones) on free ground; `dusk` in [0, 1] multiplies the
    colour of every geom of the cells by a blend towards DUSK_RGB. MuJoCo's lighting is global, so
    dusk is emulated locally: the sky, the sun's direction and the other cells stay as they were,
    and lamps do not light up.

    Placement (scenes.placement): an added or moved object stands inside its cell, 0.5 m from every
    other object and SPOT_CLEARANCE_M (2.5 m: beside the carriageway) from every route of the
    district, well beyond the hard minimum ROUTE_CLEARANCE (robot half-width + 0.5 m). A site
    clears the trees, hedges and street furniture on its plot; where no plot is free (a built-up
    town cell) it takes the place of a building (demolished: the DSL paper's "building
    construction"). Objects that find no free spot in 600 tries are left out. The layout is drawn
    from `seed` per cell and per kind (not from the world's seed), so the teach and the repeat world
    see the same shift. Everything is applied to the MJCF in on_build; on_reset has nothing to undo
    (idempotent).

    Strength in the district, shifted cells 03, 04, 05 (car park, campus, park), route train-1
    through them (90 m), 160x120 camera facing along the route. MAD: mean absolute pixel difference
    (0-255) and changed: pixels with a channel changed by more than 20, against the unshifted
    scene, mean of 12 evenly spread poses; recall: stage-I recall@1 of the shipped CNN
    (models.features.load_default, grid2x2 descriptors), 45 shifted queries 1 m past 45 unshifted
    database views 2 m apart, correct within 3 m (unshifted queries: 0.98).

    | shift                                      | MAD         | changed       | recall      |
    |--------------------------------------------|-------------|---------------|-------------|
    | ground snow (cover 1 / 0.5)                | 42.9 / 20.7 | 42.6 / 22.7 % | 0.98 / 0.96 |
    | ground leaves (cover 1 / 0.5)              | 21.2 / 9.5  | 42.8 / 21.5 % | 0.98 / 0.93 |
    | ground wet                                 | 21.9        | 43.3 %        | 0.98        |
    | trees bare / autumn                        | 6.6 / 2.3   | 8.0 / 8.3 %   | 0.73 / 0.93 |
    | trees removed (all / half)                 | 17.8 / 6.5  | 11.6 / 5.4 %  | 0.36 / 0.69 |
    | hedges cut / removed                       | 0.2 / 0.5   | 0.6 / 1.2 %   | 0.98 / 0.96 |
    | 4 cars added per cell                      | 1.0         | 1.5 %         | 0.98        |
    | all cars moved / removed                   | 0.8 / 0.3   | 1.3 / 0.5 %   | 0.98 / 0.98 |
    | construction sites per cell (1 / 2)        | 8.5 / 9.5   | 7.3 / 9.2 %   | 0.51 / 0.42 |
    | dusk 0.5 / 1                               | 20.1 / 40.6 | 53.5 / 65.4 % | 0.98 / 0.91 |
    | snow + bare + cars moved + site + dusk 0.5 | 33.0        | 60.4 %        | 0.27        |

    The ground kinds change the most pixels but hardly move the CNN's ranking (it keys on
    structure); removed trees and construction sites change fewer pixels and much more recall.
    Cars and hedges change little from the road in these cells (few of them stand in view): their
    strength depends on the cell (all cars moved in car park cell 21: 7 % of the pixels 3 m into it).
    """

    cells: tuple[str, ...] = ()
    """Region names of the cells to shift ("cell07", ...); at least one."""
    ground: Literal["snow", "leaves", "wet"] | None = None
    """None (keep), "snow", "leaves" or "wet": the cells' ground tiles."""
    ground_cover: float = 1.0
    """Fraction (0..1] of each tile under snow / leaves; wetness for "wet"."""
    foliage: Literal["bare", "autumn", "removed"] | None = None
    """None, "bare", "autumn" (deciduous trees only) or "removed" (any tree)."""
    foliage_fraction: float = 1.0
    """Fraction (0..1] of the cells' trees that `foliage` changes."""
    hedges: Literal["cut", "removed"] | None = None
    """None, "cut" (to 0.4 m) or "removed": every hedge of the cells."""
    cars_added: int = 0
    """Cars added per cell (0..10)."""
    cars_moved: float = 0.0
    """Fraction (0..1) of the cells' cars moved to another free spot of their cell."""
    cars_removed: float = 0.0
    """Fraction (0..1) of the cells' cars removed."""
    construction: int = 0
    """Construction sites added per cell (0..3): fenced plots up to 10 m x 6 m (SITE_SIZES) with a
    hut, barriers and cones."""
    dusk: float = 0.0
    """Blend (0..1) of the cells' colours towards DUSK_RGB."""
    seed: int = 0
    """Seed of the shift's layout (which trees and cars, where added objects go, textures)."""

    def __post_init__(self) -> None:
        _as_tuple(self, "cells")
        _require(len(self.cells) > 0 and all(isinstance(c, str) for c in self.cells), self, "cells", self.cells,
                 "must be a non-empty list of cell region names of the district (e.g. ['cell09', 'cell10'])")
        _require(len(set(self.cells)) == len(self.cells), self, "cells", self.cells, "must not repeat a cell")
        _require(self.ground is None or self.ground in GROUNDS, self, "ground", self.ground,
                 f"must be one of {', '.join(GROUNDS)} or left out")
        for f in ("ground_cover", "foliage_fraction"):
            v = getattr(self, f)
            _require(_number(v) and 0.0 < v <= 1.0, self, f, v, "must be a fraction in (0, 1]")
        _require(self.foliage is None or self.foliage in FOLIAGE, self, "foliage", self.foliage,
                 f"must be one of {', '.join(FOLIAGE)} or left out")
        _require(self.hedges is None or self.hedges in HEDGES, self, "hedges", self.hedges,
                 f"must be one of {', '.join(HEDGES)} or left out")
        for f, hi in (("cars_added", 10), ("construction", 3)):
            v = getattr(self, f)
            _require(isinstance(v, (int, np.integer)) and not isinstance(v, bool) and 0 <= v <= hi, self, f, v,
                     f"must be an integer in [0, {hi}] (per cell)")
        for f in ("cars_moved", "cars_removed", "dusk"):
            v = getattr(self, f)
            _require(_number(v) and 0.0 <= v <= 1.0, self, f, v, "must be in [0, 1]")
        _require(self.cars_moved + self.cars_removed <= 1.0, self, "cars_moved", self.cars_moved,
                 "plus cars_removed must not exceed 1 (a car is moved or removed, not both)")
        _require(isinstance(self.seed, (int, np.integer)) and not isinstance(self.seed, bool), self, "seed",
                 self.seed, "must be an integer")

    @property
    def active(self) -> bool:
        """Whether any kind of change is asked for."""
        return bool(self.ground or self.foliage or self.hedges or self.cars_added or self.cars_moved
                    or self.cars_removed or self.construction or self.dusk > 0)

    @property
    def _tag(self) -> str:
        """Letters-only digest of the fields: names what on_build adds, so two shifts never clash."""
        return "x" + "".join(chr(97 + int(c, 16)) for c in hashlib.sha1(repr(self).encode()).hexdigest()[:6])

    def _rng(self, kind: int, cell: str) -> np.random.Generator:
        return np.random.default_rng([int(self.seed), 7021, kind, int(cell[4:])])

    def _check_cells(self, known: dict) -> None:
        for c in self.cells:
            _require(c in known, self, "cells", c, f"is not a cell of the {_SCENE} scene: choose from "
                                                   f"{', '.join(sorted(known))}")

    def _check_scene(self, name: str) -> None:
        _require(name == _SCENE, self, "cells", list(self.cells),
                 f"name cells of the {_SCENE} scene: scene model {name!r} has no place cells (use "
                 f"domain-shift with regions there)")

    def check(self, scene) -> None:
        self._check_scene(scene.name)
        self._check_cells(cell_regions())

    # --- on_build: the whole shift, on the MJCF ---------------------------------------------------
    def on_build(self, root, robot_root, rng) -> None:
        self._check_scene(root.model)
        regions = cell_regions()
        self._check_cells(regions)
        tag = self._tag
        _require(root.find("material", f"{tag}_probe") is None, self, "seed", self.seed,
                 "repeats an identical cell-shift in this scenario: merge the two or give them different seeds")
        root.asset.add("material", name=f"{tag}_probe")
        b = _TaggedBuilder(root, np.random.default_rng([int(self.seed), 7021]), tag=tag)
        mats = parts.Materials(b)
        geoms = [g for g in root.find_all("geom", exclude_attachments=True) if g.name]
        objects: dict[str, list] = {}
        for g in geoms:
            m = _OBJECT.match(g.name)
            if m:
                objects.setdefault(g.name[:m.end() - 1], []).append(g)
        routes = [r.vertices for r in all_routes().values()]
        for cell in self.cells:
            # objects stand 0.5 m inside their cells: only the cell's own can collide with its new ones
            mine = {n: gs for n, gs in objects.items() if n.startswith(cell + "_")}
            obstacles = {name: _footprints(gs) for name, gs in mine.items()}
            self._vegetation(cell, mine, obstacles, mats)
            self._objects(cell, mine, obstacles, routes, regions[cell], b, mats)
            if self.ground:
                self._ground(root, cell, b)
            if self.dusk > 0:
                for g in root.find_all("geom", exclude_attachments=True):
                    if g.name and g.name.startswith(cell + "_"):
                        _tint(g, self.dusk)

    def _vegetation(self, cell: str, mine: dict, obstacles: dict, mats: parts.Materials) -> None:
        if self.foliage:
            kinds = ("tree", "conifer") if self.foliage == "removed" else ("tree",)
            trees = sorted(n for n in mine if _kind(n) in kinds)
            pick = self._rng(1, cell).permutation(len(trees))[:int(round(self.foliage_fraction * len(trees)))]
            crng = self._rng(2, cell)
            for k in sorted(pick):
                name = trees[k]
                if self.foliage == "removed":
                    _remove(mine, obstacles, name)
                    continue
                crown = next(g for g in mine[name] if g.name.endswith("_canopy"))
                if self.foliage == "autumn":
                    j = int(crng.integers(len(_AUTUMN)))
                    crown.material = mats.textured(f"autumn{j}", lambda j=j: textures.foliage(crng, _AUTUMN[j]),
                                                   repeat=(2, 2))
                else:  # bare: a crown of twigs, a quarter smaller, its bottom where it was
                    crown.material = mats.textured("twigs", lambda: textures.twigs(crng), repeat=(2, 2))
                    size = np.asarray(crown.size, float)
                    crown.pos = [crown.pos[0], crown.pos[1], float(crown.pos[2]) - 0.25 * size[2]]
                    crown.size = (0.75 * size).tolist()
        if self.hedges:
            for name in sorted(n for n in mine if _kind(n) == "hedge"):
                if self.hedges == "removed":
                    _remove(mine, obstacles, name)
                    continue
                for g in mine[name]:
                    g.size = [g.size[0], g.size[1], CUT_HEDGE_M / 2]
                    g.pos = [g.pos[0], g.pos[1], CUT_HEDGE_M / 2]
                obstacles[name] = _footprints(mine[name])

    def _objects(self, cell: str, mine: dict, obstacles: dict, routes: list, rect, b: Builder,
                 mats: parts.Materials) -> None:
        """Cars removed, moved and added, construction sites added, in that order."""
        cars = sorted(n for n in mine if _kind(n) == "car")
        routes = Segments.of(routes).near(rect, SPOT_CLEARANCE_M + 20.0)
        order = self._rng(3, cell).permutation(len(cars))
        n_rm, n_mv = int(round(self.cars_removed * len(cars))), int(round(self.cars_moved * len(cars)))
        for k in order[:n_rm]:
            _remove(mine, obstacles, cars[k])
        spots = _Spots(self._rng(4, cell), rect, routes, obstacles)
        for k in order[n_rm:n_rm + n_mv]:
            name = cars[k]
            body = next(g for g in mine[name] if g.name.endswith("_body"))
            old = (float(body.pos[0]), float(body.pos[1]))
            del obstacles[name]
            spot = spots.find(parts.CAR_HALF, 1.6, away_from=old)
            if spot is None:  # no free spot: it stays
                obstacles[name] = _footprints(mine[name])
                continue
            _move(mine[name], old, float(body.euler[2]) if body.euler is not None else 0.0, spot[:2])
            obstacles[name] = _footprints(mine[name])
        prng = self._rng(5, cell)
        for k in range(self.construction):
            site = spots.site(mine)
            if site is None:
                continue
            fence, cleared = site
            for name in cleared:
                _remove(mine, obstacles, name)
            name = f"{cell}_{self._tag}site{k}"
            obstacles[name] = [parts.site(b, mats, name, fence, prng)]
        for k in range(self.cars_added):
            spot = spots.find(parts.CAR_HALF, 1.6)
            if spot is not None:
                name = f"{cell}_{self._tag}car{k}"
                paint = PAINTS[int(prng.integers(len(PAINTS)))]
                obstacles[name] = [parts.car(b, mats, name, spot[0], spot[1], paint)]

    def _ground(self, root, cell: str, b: Builder) -> None:
        tile = root.find("geom", f"{cell}_ground")
        src = tile.material.texture.file
        img = cv2.cvtColor(cv2.imdecode(np.frombuffer(src.contents, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        grng = self._rng(6, cell)
        if self.ground == "snow":
            img, spec = textures.snow_cover(img, self.ground_cover, grng), 0.1
        elif self.ground == "leaves":
            img, spec = textures.leaf_cover(img, self.ground_cover, grng), 0.05
        else:
            img, spec = textures.wet(img, self.ground_cover), 0.5
        tex = b.texture(img)
        tile.material = root.asset.add("material", name=f"{cell}_{self._tag}_ground", texture=tex, specular=spec,
                                       shininess=0.8 if self.ground == "wet" else 0.3)

    # --- on_reset and ground truth -------------------------------------------------------------------
    def on_reset(self, world, rng) -> None:
        self._check_cells(world.scene.regions)

    def changed_rects(self, world) -> list[tuple[float, float, float, float]]:
        """The shifted cells' rectangles (x0, y0, x1, y1), m; [] when no kind of change is asked for."""
        if not self.active:
            return []
        return [tuple(world.scene.regions[c]) for c in self.cells]


_AUTUMN = (((0.85, 0.45, 0.1), (0.95, 0.6, 0.15), (0.7, 0.3, 0.08)),
           ((0.7, 0.15, 0.08), (0.85, 0.25, 0.1), (0.55, 0.12, 0.06)),
           ((0.9, 0.75, 0.2), (0.95, 0.85, 0.3), (0.75, 0.6, 0.15)))


@dataclass
class _TaggedBuilder(Builder):
    """A Builder whose asset names carry the shift's tag: they cannot clash with the scene's."""

    tag: str = ""

    def name(self, stem: str) -> str:
        return f"{self.tag}_{super().name(stem)}"


class _Spots:
    """Free spots of one cell for new or moved objects, drawn near the roads first."""

    def __init__(self, rng: np.random.Generator, rect, routes: Segments, obstacles: dict) -> None:
        self.rng, self.routes, self.obstacles = rng, routes, obstacles
        # a spot is turned parallel to the nearest straight of a road (not to a corner's arc)
        long = np.linalg.norm(routes.b - routes.a, axis=1) > 2.0
        self.straights = Segments(routes.a[long], routes.b[long])
        m = 0.5
        self.inner = (rect[0] + m, rect[1] + m, rect[2] - m, rect[3] - m)

    def find(self, half: tuple[float, float], height: float, band: float = 8.0,
             away_from: tuple[float, float] | None = None, clearable: tuple[str, ...] = ()):
        """((x, y), yaw, cleared): a free spot (scenes.placement.find_spot) for a rectangle of half
        sizes (along, across) m, `height` m tall, beside a road: SPOT_CLEARANCE_M to that plus
        `band` m from the routes; `cleared` names the objects of kinds `clearable` in the way.
        None when no spot is found."""
        owners = [n for n, fps in self.obstacles.items() for _ in fps]
        boxes = as_array(f for fps in self.obstacles.values() for f in fps)
        movable = np.array([_kind(n) in clearable for n in owners], bool)
        spot = find_spot(self.rng, self.inner, half, height, boxes, self.routes, max(ROUTE_CLEARANCE, SPOT_CLEARANCE_M),
                         band, movable=movable, away_from=away_from, along=self.straights)
        if spot is None:
            return None
        xy, yaw, hit = spot
        return xy, yaw, sorted({owners[j] for j in hit})

    def site(self, mine: dict) -> tuple[tuple[float, float, float, float], list[str]] | None:
        """(fence rect, objects to clear) of a construction site: on free ground (clearing trees,
        hedges and street furniture), largest size first; else in place of a building of the cell
        (a block demolished for a new one), the one nearest a route first. None if neither fits."""
        apron = parts.SITE_APRON
        for along, across in SITE_SIZES:
            spot = self.find((along + apron, across + apron), 2.7, band=15.0, clearable=CLEARABLE)
            if spot is not None:
                (x, y), yaw, cleared = spot
                hx, hy = (along, across) if abs(math.sin(yaw)) < 0.5 else (across, along)
                return (x - hx, y - hy, x + hx, y + hy), cleared
        blocks = sorted((n for n in mine if _kind(n) == "building" and n in self.obstacles),
                        key=lambda n: route_distance(parts.union(self.obstacles[n]), self.routes))
        for name in blocks:
            fp = parts.union(self.obstacles[name])
            others = [f for n, fps in self.obstacles.items() if n != name for f in fps]
            cx, cy = (fp.x0 + fp.x1) / 2, (fp.y0 + fp.y1) / 2
            wide = (fp.x1 - fp.x0) >= (fp.y1 - fp.y0)
            for along, across in SITE_SIZES:
                hx, hy = (along, across) if wide else (across, along)
                fence = (cx - hx, cy - hy, cx + hx, cy + hy)
                if fence[0] < fp.x0 or fence[2] > fp.x1 or fence[1] < fp.y0 or fence[3] > fp.y1:
                    continue
                grown = Footprint(*fence, 0.0, 2.7).grown(apron)
                if is_free(grown, others, self.routes, max(ROUTE_CLEARANCE, SPOT_CLEARANCE_M), 0.5, self.inner):
                    return fence, [name]
        return None


def _kind(name: str) -> str:
    return _OBJECT.match(name + "_").group(2)


def _footprints(gs: list) -> list[Footprint]:
    out = []
    for g in gs:
        euler = None if g.euler is None else [float(v) for v in g.euler]
        zaxis = None if g.zaxis is None else [float(v) for v in g.zaxis]
        out.append(geom_footprint(g.type or "sphere", [float(v) for v in g.pos], [float(v) for v in g.size],
                                  rotation(euler, zaxis)))
    return out


def _remove(mine: dict, obstacles: dict, name: str) -> None:
    for g in mine.pop(name):
        g.remove()
    obstacles.pop(name, None)


def _move(gs: list, old: tuple[float, float], old_yaw: float, spot) -> None:
    """Move a multi-geom object from centre `old` (heading old_yaw) to spot ((x, y), yaw)."""
    (x, y), yaw = spot
    d = yaw - old_yaw
    c, s = math.cos(d), math.sin(d)
    for g in gs:
        rx, ry = float(g.pos[0]) - old[0], float(g.pos[1]) - old[1]
        g.pos = [x + c * rx - s * ry, y + s * rx + c * ry, float(g.pos[2])]
        if g.euler is not None:
            g.euler = [float(g.euler[0]), float(g.euler[1]), float(g.euler[2]) + d]
        if g.zaxis is not None:
            zx, zy = float(g.zaxis[0]), float(g.zaxis[1])
            g.zaxis = [c * zx - s * zy, s * zx + c * zy, float(g.zaxis[2])]


def _tint(g: mjcf.Element, dusk: float) -> None:
    """Multiply the geom's colour (its own rgba, else its material's) by the dusk blend."""
    k = (1.0 - dusk) + dusk * np.asarray(DUSK_RGB)
    if g.rgba is not None:
        base = np.asarray(g.rgba, float)
    elif g.material is not None and g.material.rgba is not None:
        base = np.asarray(g.material.rgba, float)
    else:
        base = np.ones(4) if g.material is not None else np.array([0.5, 0.5, 0.5, 1.0])
    rgba = np.concatenate([base[:3] * k, base[3:4]])
    if np.allclose(rgba, [0.5, 0.5, 0.5, 1.0]):  # MuJoCo reads exactly this as "use the material's"
        rgba[0] += 1e-3
    g.rgba = rgba.tolist()
