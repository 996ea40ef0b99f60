"""What stands in each place cell of the district: the cell's character (kind, colours, species,
landmark) and the placement of its buildings, trees, hedges, cars, furniture and signs.

Every cell has a crossing of two roads; the four quadrants around it (between the roads' corridors
and the cell's edges, 0.5 m inside them, so that no object straddles two cells) hold the cell's
objects by its kind: "town" (blocks of flats, parked cars, street trees), "campus" (glass
buildings, lawns, a plaza), "park" (trees, hedges, a pond, benches), "parking" (car parks),
"sports" (a fenced pitch, a stand) or "industrial" (sheds, containers, fences). Every cell also
has one landmark of a shape x colour no other cell has, and two signs with their own pictures.
Each object is checked with scenes.placement before it is added: clear of every route of the
district by ROUTE_CLEARANCE and of the other objects.
"""
from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass, field

import numpy as np
from dm_control import mjcf

from scenes import district_parts as parts
from scenes.district_ground import SURFACES, Patch
from scenes.placement import ROUTE_CLEARANCE, Footprint, Segments, box_footprint, is_free, overlaps
from scenes.props import Builder

KIND_SURFACE = {"town": "asphalt", "campus": "paving", "park": "gravel", "parking": "asphalt", "sports": "paving",
                "industrial": "asphalt"}
EDGE_MARGIN = 0.5  # objects keep this far inside their cell (m)
LOW_M = 1.0
"""Height (m) below which any part of an object counts as an obstacle for the robot (its camera is
0.55 m up): such parts keep ROUTE_CLEARANCE from the routes; higher canopies and boards may
overhang a road."""


@dataclass(frozen=True)
class CellStyle:
    """One cell's character: kind, road surface, lawn / wall / glass colours (0..1 RGB), facade
    style, building height range (m), tree species, furniture colour, landmark shape and colour."""

    index: int
    kind: str
    surface: str
    grass: tuple[float, float, float]
    wall: tuple[float, float, float]
    glass: tuple[float, float, float]
    facade: str
    heights: tuple[float, float]
    species: tuple[str, ...]
    furniture: tuple[float, float, float]
    landmark: tuple[str, tuple[float, float, float]]


def style(index: int, kind: str, landmark: tuple[str, tuple[float, float, float]],
          rng: np.random.Generator) -> CellStyle:
    """Draw cell `index`'s character for its `kind` from `rng` (the district's fixed seed)."""
    hue = float(rng.random())
    wall = colorsys.hsv_to_rgb(hue, float(rng.uniform(0.15, 0.55)), float(rng.uniform(0.6, 0.95)))
    glass = colorsys.hsv_to_rgb(float(rng.uniform(0.5, 0.7)), float(rng.uniform(0.2, 0.6)),
                                float(rng.uniform(0.2, 0.5)))
    grass = (float(rng.uniform(0.2, 0.36)), float(rng.uniform(0.4, 0.56)), float(rng.uniform(0.12, 0.26)))
    facade, heights = {"town": (("punched", "brick", "shutters")[int(rng.integers(3))], (7.0, 20.0)),
                       "campus": (("curtain", "ribbon")[int(rng.integers(2))], (8.0, 16.0)),
                       "industrial": ("cladding", (6.0, 10.0)), "parking": ("punched", (3.0, 4.0)),
                       "sports": ("ribbon", (3.0, 5.0)), "park": ("shutters", (3.0, 4.0))}[kind]
    names = sorted(parts.SPECIES)
    species = tuple(names[int(k)] for k in rng.choice(len(names), size=int(rng.integers(1, 3)), replace=False))
    furniture = colorsys.hsv_to_rgb(float(rng.random()), 0.7, 0.75)
    return CellStyle(index, kind, KIND_SURFACE[kind], grass, tuple(wall), tuple(glass), facade, heights, species,
                     tuple(furniture), landmark)


@dataclass
class Layout:
    """The objects placed so far and the routes they must keep clear of."""

    b: Builder
    mats: parts.Materials
    routes: Segments
    """The route pieces near the cell being furnished (Segments.near: fast checks)."""
    solids: list[Footprint] = field(default_factory=list)
    crowns: list[Footprint] = field(default_factory=list)

    def free(self, fp: Footprint, within: tuple[float, float, float, float], gap: float = 0.5,
             route_check: bool = True) -> bool:
        return is_free(fp, self.solids, self.routes if route_check else Segments.of([]), ROUTE_CLEARANCE, gap,
                       within)


@dataclass
class Cell:
    """A cell being furnished: its style, rectangle, crossing, quadrants and painted patches."""

    style: CellStyle
    rect: tuple[float, float, float, float]
    crossing: tuple[float, float]
    rng: np.random.Generator
    patches: list[Patch] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def corridor(self) -> float:
        return SURFACES[self.style.surface].corridor

    @property
    def half(self) -> float:
        return SURFACES[self.style.surface].half

    def name(self, kind: str) -> str:
        """`cellNN_<kind><k>`: the object name stem the perturbations select by."""
        k = self.counts.get(kind, 0)
        self.counts[kind] = k + 1
        return f"cell{self.style.index:02d}_{kind}{k}"

    def quadrants(self) -> dict[str, tuple[float, float, float, float]]:
        """The four free areas round the crossing (x0, y0, x1, y1), m, largest first."""
        x0, y0, x1, y1 = self.rect
        rx, ry = self.crossing
        c, m = self.corridor, EDGE_MARGIN
        q = {"sw": (x0 + m, y0 + m, rx - c, ry - c), "se": (rx + c, y0 + m, x1 - m, ry - c),
             "nw": (x0 + m, ry + c, rx - c, y1 - m), "ne": (rx + c, ry + c, x1 - m, y1 - m)}
        return dict(sorted(q.items(), key=lambda kv: -(kv[1][2] - kv[1][0]) * (kv[1][3] - kv[1][1])))

    def near_corner(self, quad: str, r: tuple[float, float, float, float], inset: float) -> tuple[float, float]:
        """The point `inset` m inside quadrant rect `r` from its corner nearest the crossing."""
        sx, sy = (1 if quad[1] == "e" else -1), (1 if quad[0] == "n" else -1)
        x = r[0] + inset if sx > 0 else r[2] - inset
        y = r[1] + inset if sy > 0 else r[3] - inset
        return x, y


def furnish(lay: Layout, cell: Cell, bay: mjcf.Element, boards: list[mjcf.Element]) -> None:
    """Place cell's landmark, signs, and the objects of its kind (in that order: the landmark and
    signs are what every cell must have)."""
    quads = cell.quadrants()
    names = list(quads)
    lm_quad = names[int(cell.rng.integers(1, 4))]  # not the largest: that one is for the kind's main object
    _landmark(lay, cell, lm_quad, quads[lm_quad], boards[-1])
    _signs(lay, cell, boards[:-1])
    {"town": _town, "campus": _campus, "park": _park, "parking": _parking, "sports": _sports,
     "industrial": _industrial}[cell.style.kind](lay, cell, quads, lm_quad, bay)


def _landmark(lay: Layout, cell: Cell, quad: str, r, picture: mjcf.Element) -> None:
    x, y = cell.near_corner(quad, r, 3.0)
    shape, colour = cell.style.landmark
    fp = box_footprint((x, y), (2.0, 2.0))
    if lay.free(fp, r, gap=0.0):
        lay.solids.append(parts.landmark(lay.b, lay.mats, cell.name("landmark"), (x, y), shape, colour, picture))
        cell.patches.append(Patch("plaza", (x - 3.0, y - 3.0, x + 3.0, y + 3.0)))


def _signs(lay: Layout, cell: Cell, boards: list[mjcf.Element]) -> None:
    """Two signs at opposite corners of the crossing, facing north-south and east-west traffic."""
    rx, ry = cell.crossing
    d = cell.half + 1.4
    for (sx, sy, yaw), board in zip(((1, 1, -math.pi / 2), (-1, -1, math.pi)), boards):
        xy = (rx + sx * d, ry + sy * d)
        fp = box_footprint(xy, (0.1, 0.1))
        if lay.free(fp, cell.rect, gap=0.2):
            lay.solids.append(parts.sign(lay.b, lay.mats, cell.name("sign"), xy, yaw, board, cell.style.furniture))


def _building(lay: Layout, cell: Cell, r, bay: mjcf.Element, heights: tuple[float, float] | None = None) -> bool:
    x0, y0, x1, y1 = r
    rng = cell.rng
    inset = rng.uniform(0.3, 2.0, size=4)
    rect = (x0 + inset[0], y0 + inset[1], x1 - inset[2], y1 - inset[3])
    if rect[2] - rect[0] < 4.0 or rect[3] - rect[1] < 4.0:
        return False
    fp = Footprint(*rect, 0.0, 30.0)
    if not lay.free(fp, cell.rect, gap=0.5):
        return False
    h = float(rng.uniform(*(heights or cell.style.heights)))
    lay.solids.append(parts.building(lay.b, cell.name("building"), rect, h, bay))
    return True


def _split(r, rng: np.random.Generator, gap: float = 2.5) -> list[tuple[float, float, float, float]]:
    """A quadrant longer than 16 m as two plots across its long side, else itself."""
    x0, y0, x1, y1 = r
    if max(x1 - x0, y1 - y0) < 16.0:
        return [r]
    t = float(rng.uniform(0.4, 0.6))
    if x1 - x0 >= y1 - y0:
        xm = x0 + t * (x1 - x0)
        return [(x0, y0, xm - gap / 2, y1), (xm + gap / 2, y0, x1, y1)]
    ym = y0 + t * (y1 - y0)
    return [(x0, y0, x1, ym - gap / 2), (x0, ym + gap / 2, x1, y1)]


def _trees(lay: Layout, cell: Cell, r, n: int, species: tuple[str, ...] | None = None) -> None:
    """Up to n trees at free random spots of rect r (tries 6 n spots)."""
    rng = cell.rng
    for _ in range(6 * n):
        if n <= 0:
            return
        sp = (species or cell.style.species)[int(rng.integers(len(species or cell.style.species)))]
        xy = (float(rng.uniform(r[0], r[2])), float(rng.uniform(r[1], r[3])))
        size = parts.tree_size(sp, rng)
        trunk, crown = parts.tree_footprints(xy, sp, size)
        trunk = trunk.grown(0.4)
        low = crown.z0 < LOW_M  # a crown the robot could drive into keeps clear of the routes too
        if (lay.free(trunk, cell.rect, gap=0.4) and lay.free(crown, _inside(cell.rect), gap=0.2, route_check=low)
                and not overlaps(trunk, lay.crowns)):
            kind = "conifer" if parts.SPECIES[sp].evergreen else "tree"
            lay.crowns.append(parts.tree(lay.b, lay.mats, cell.name(kind), xy, sp, size))
            lay.solids.append(trunk)
            n -= 1


def _inside(rect, m: float = EDGE_MARGIN):
    return rect[0] + m, rect[1] + m, rect[2] - m, rect[3] - m


def _cars_along(lay: Layout, cell: Cell, n: int) -> None:
    """Up to n cars parked along the road arms, on the pavement side, 7-13 m from the crossing."""
    rng = cell.rng
    rx, ry = cell.crossing
    lateral = cell.half + parts.CAR_HALF[1] + 0.2
    for _ in range(4 * n):
        if n <= 0:
            return
        arm = int(rng.integers(4))
        along = float(rng.uniform(7.0, 13.0)) * (1 if arm in (0, 1) else -1)
        side = 1 if rng.random() < 0.5 else -1
        if arm in (0, 2):  # east / west arm of the east-west road
            xy, yaw = (rx + along, ry + side * lateral), 0.0
        else:
            xy, yaw = (rx + side * lateral, ry + along), math.pi / 2
        fp = box_footprint(xy, parts.CAR_HALF, yaw, 0.0, 1.6)
        if lay.free(fp, _inside(cell.rect), gap=0.8):
            lay.solids.append(parts.car(lay.b, lay.mats, cell.name("car"), xy, yaw, _paint(rng)))
            n -= 1


PAINTS = ((0.8, 0.1, 0.1), (0.1, 0.2, 0.6), (0.9, 0.9, 0.9), (0.1, 0.1, 0.1), (0.5, 0.5, 0.55), (0.9, 0.75, 0.1),
          (0.15, 0.45, 0.2), (0.6, 0.3, 0.1))


def _paint(rng: np.random.Generator) -> tuple[float, float, float]:
    return PAINTS[int(rng.integers(len(PAINTS)))]


def _furniture(lay: Layout, cell: Cell, benches: int, bins: int, lamps: int) -> None:
    """Benches facing the paths, bins and lamps beside them, at the corridor's edge."""
    rng = cell.rng
    rx, ry = cell.crossing
    for kind, n in (("bench", benches), ("bin", bins), ("lamp", lamps)):
        for _ in range(5 * n):
            if n <= 0:
                break
            along = float(rng.uniform(5.0, 13.0)) * (1 if rng.random() < 0.5 else -1)
            side = 1 if rng.random() < 0.5 else -1
            lateral = cell.corridor + (0.4 if kind == "bench" else 0.3)
            ew = rng.random() < 0.5
            xy = (rx + along, ry + side * lateral) if ew else (rx + side * lateral, ry + along)
            yaw = 0.0 if ew else math.pi / 2
            half = (0.9, 0.25) if kind == "bench" else (0.35, 0.35)
            fp = box_footprint(xy, half, yaw, 0.0, 5.2)
            if not lay.free(fp, _inside(cell.rect), gap=0.4) or overlaps(fp, lay.crowns):
                continue
            name = cell.name(kind)
            if kind == "bench":
                lay.solids.append(parts.bench(lay.b, lay.mats, name, xy, yaw))
            elif kind == "bin":
                lay.solids.append(parts.litter_bin(lay.b, lay.mats, name, xy, cell.style.furniture))
            else:
                lay.solids.append(parts.lamp(lay.b, lay.mats, name, xy))
            n -= 1


def _hedges(lay: Layout, cell: Cell, quads: dict, n: int, skip: str) -> None:
    """Up to n hedges, 0.8 m deep, along a side of the quadrants (the road side first, then the
    cell's edges), wherever they fit."""
    rng = cell.rng
    for q in [q for q in quads if q != skip]:
        x0, y0, x1, y1 = quads[q]
        length = float(rng.uniform(5.0, 11.0))
        road_y = y0 + 0.3 if q[0] == "n" else y1 - 1.1  # along the east-west road
        road_x = x0 + 0.3 if q[1] == "e" else x1 - 1.1
        edge_y = y1 - 0.8 if q[0] == "n" else y0  # along the cell's north / south edge
        edge_x = x1 - 0.8 if q[1] == "e" else x0
        ax = x0 + 0.5 if q[1] == "e" else x1 - 0.5 - length
        ay = y0 + 0.5 if q[0] == "n" else y1 - 0.5 - length
        for rect in ((ax, road_y, ax + length, road_y + 0.8), (road_x, ay, road_x + 0.8, ay + length),
                     (ax, edge_y, ax + length, edge_y + 0.8), (edge_x, ay, edge_x + 0.8, ay + length)):
            if n <= 0:
                return
            rect = (max(rect[0], x0), max(rect[1], y0), min(rect[2], x1), min(rect[3], y1))
            if rect[2] - rect[0] < 0.7 or rect[3] - rect[1] < 0.7 or max(rect[2] - rect[0], rect[3] - rect[1]) < 3:
                continue
            fp = Footprint(*rect, 0.0, 1.5)
            if lay.free(fp, _inside(cell.rect), gap=0.4) and not overlaps(fp, lay.crowns):
                lay.solids.append(parts.hedge(lay.b, lay.mats, cell.name("hedge"), rect, float(rng.uniform(0.9, 1.4))))
                n -= 1
                break


# --- the kinds ------------------------------------------------------------------------------------

def _town(lay: Layout, cell: Cell, quads: dict, lm: str, bay) -> None:
    for q, r in quads.items():
        if q == lm:
            _trees(lay, cell, r, 2)
            continue
        for plot in _split(r, cell.rng):
            _building(lay, cell, plot, bay)
    _cars_along(lay, cell, int(cell.rng.integers(2, 5)))
    _hedges(lay, cell, quads, 2, skip="")
    _trees(lay, cell, _inside(cell.rect, 0.0), 3, species=("birch", "poplar"))
    _furniture(lay, cell, 0, 2, 2)


def _campus(lay: Layout, cell: Cell, quads: dict, lm: str, bay) -> None:
    big = [q for q in quads if q != lm][:2]
    for q in big:
        _building(lay, cell, quads[q], bay)
    _hedges(lay, cell, quads, 2, skip=lm)
    rest = [q for q in quads if q not in big]
    for q in rest:
        r = quads[q]
        if q != lm:
            cell.patches.append(Patch("plaza", r))
        _trees(lay, cell, r, 3)
    _furniture(lay, cell, 2, 1, 2)


def _park(lay: Layout, cell: Cell, quads: dict, lm: str, bay) -> None:
    first = next(iter(quads))
    x0, y0, x1, y1 = quads[first]
    if x1 - x0 > 10 and y1 - y0 > 10:
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        pond = (cx - (x1 - x0) / 4, cy - (y1 - y0) / 4, cx + (x1 - x0) / 4, cy + (y1 - y0) / 4)
        cell.patches.append(Patch("pond", pond))
        lay.solids.append(Footprint(*pond, 0.0, 0.5))  # nothing stands in the water
    _hedges(lay, cell, quads, 3, skip=lm)
    for r in quads.values():
        area = (r[2] - r[0]) * (r[3] - r[1])
        _trees(lay, cell, r, int(area / 40) + 1)
    _furniture(lay, cell, 3, 1, 1)


def _parking(lay: Layout, cell: Cell, quads: dict, lm: str, bay) -> None:
    lots = [q for q in quads if q != lm][:2]
    for q in lots:
        _car_park(lay, cell, quads[q])
    for q in quads:
        if q not in lots and q != lm:
            kiosk = _split(quads[q], cell.rng)[0]
            x0, y0 = kiosk[:2]
            _building(lay, cell, (x0, y0, min(kiosk[2], x0 + 7), min(kiosk[3], y0 + 6)), bay)
        if q not in lots:
            _trees(lay, cell, quads[q], 2)
    _hedges(lay, cell, quads, 1, skip="")
    _furniture(lay, cell, 0, 1, 3)


def _car_park(lay: Layout, cell: Cell, r) -> None:
    x0, y0, x1, y1 = r
    along_x = (x1 - x0) >= (y1 - y0)
    depth = (y1 - y0) if along_x else (x1 - x0)
    if depth < 5.5:
        return
    cell.patches.append(Patch("parking", r, along_x))
    rows = (0.25, 0.75) if depth >= 11 else (0.5,)
    rng = cell.rng
    span = (x0, x1) if along_x else (y0, y1)
    for t in rows:
        for a in np.arange(span[0] + 1.3, span[1] - 1.3, 2.6):
            if rng.random() > 0.7:
                continue
            xy = (float(a), y0 + t * depth) if along_x else (x0 + t * depth, float(a))
            if depth < 11:
                xy = (float(a), (y0 + y1) / 2) if along_x else ((x0 + x1) / 2, float(a))
            yaw = math.pi / 2 if along_x else 0.0
            fp = box_footprint(xy, parts.CAR_HALF, yaw, 0.0, 1.6)
            if lay.free(fp, r, gap=0.2):
                lay.solids.append(parts.car(lay.b, lay.mats, cell.name("car"), xy, yaw, _paint(rng)))


def _sports(lay: Layout, cell: Cell, quads: dict, lm: str, bay) -> None:
    """A pitch fenced 3 m high on its four sides (1.5 m in from the quadrant's edges) in the largest
    quadrant; a pavilion or trees in the others."""
    first = next(iter(quads))
    x0, y0, x1, y1 = quads[first]
    pitch = (x0 + 1.5, y0 + 1.5, x1 - 1.5, y1 - 1.5)
    if pitch[2] - pitch[0] > 8 and pitch[3] - pitch[1] > 8:
        corners = [(pitch[0], pitch[1]), (pitch[2], pitch[1]), (pitch[2], pitch[3]), (pitch[0], pitch[3])]
        sides = list(zip(corners, corners[1:] + corners[:1]))
        whole = Footprint(pitch[0] - 0.05, pitch[1] - 0.05, pitch[2] + 0.05, pitch[3] + 0.05, 0.0, 3.0)
        if lay.free(whole, cell.rect, gap=0.3) and not overlaps(whole, lay.crowns):
            cell.patches.append(Patch("pitch", pitch, (x1 - x0) >= (y1 - y0)))
            for a, c in sides:
                parts.fence(lay.b, lay.mats, cell.name("fence"), a, c, 3.0, key="pitch_fence",
                            colours=((40, 60, 45), (170, 190, 175)))
            lay.solids.append(whole)  # nothing stands on the pitch either
    for q in list(quads)[1:]:
        if q == lm:
            _trees(lay, cell, quads[q], 1)
            continue
        if not _building(lay, cell, _split(quads[q], cell.rng)[0], bay):
            _trees(lay, cell, quads[q], 2)
    _hedges(lay, cell, quads, 2, skip=first)
    _furniture(lay, cell, 2, 2, 2)


def _industrial(lay: Layout, cell: Cell, quads: dict, lm: str, bay) -> None:
    names = [q for q in quads if q != lm]
    for q in names[:2]:
        cell.patches.append(Patch("yard", quads[q]))
        _building(lay, cell, quads[q], bay)
    if len(names) > 2:
        r = quads[names[2]]
        cell.patches.append(Patch("yard", r))
        rng = cell.rng
        for _ in range(10 if r[2] - r[0] > 6.4 and r[3] - r[1] > 2.8 else 0):
            xy = (float(rng.uniform(r[0] + 3.1, r[2] - 3.1)), float(rng.uniform(r[1] + 1.3, r[3] - 1.3)))
            fp = box_footprint(xy, (3.0, 1.2), 0.0, 0.0, 2.6)
            if lay.free(fp, r, gap=0.4):
                colour = colorsys.hsv_to_rgb(float(rng.random()), 0.6, 0.7)
                lay.solids.append(parts.container(lay.b, lay.mats, cell.name("container"), xy, 0.0, tuple(colour)))
                if rng.random() < 0.4:
                    parts.container(lay.b, lay.mats, cell.name("container"), xy, 0.0,
                                    tuple(colorsys.hsv_to_rgb(float(rng.random()), 0.6, 0.7)), z0=2.6)
    _hedges(lay, cell, quads, 1, skip="")
    _trees(lay, cell, quads[lm], 2, species=("pine", "poplar"))
    _furniture(lay, cell, 0, 1, 2)
