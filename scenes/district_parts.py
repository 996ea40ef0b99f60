"""Outdoor parts the district is built of: buildings, trees, hedges, cars, street furniture, signs,
landmarks and construction-site pieces (dm_control.mjcf static geoms on the world body).

Every part is named `<object>_<piece>` where the caller gives `<object>` as `<cell>_<kind><k>`
(e.g. `cell07_car2_body`), so a perturbation can select a cell's cars by name. Each function
returns the part's `Footprint` (placement.py) for the layout's overlap bookkeeping. Heights and
sizes in metres, yaw in radians about +z; x east, y north. Solid pieces collide; canopies and
boards above the robot's height do not need to, but low ones (a conifer's skirt) still count as
obstacles in the clearance tests because they are in the camera's way.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from dm_control import mjcf

from scenes import textures
from scenes.placement import Footprint, geom_footprint, rotation
from scenes.props import Builder

BAY_M, FLOOR_M = 3.0, 3.2  # a facade texture tile: one window bay wide, one storey high (m)
FACADE_INSET = 0.05  # the second facade box is this much narrower: no z-fighting out to ~200 m


@dataclass
class Materials:
    """Materials shared by many parts, made once per build on first use (fewer GL state changes)."""

    b: Builder
    _cache: dict[str, mjcf.Element] = field(default_factory=dict)

    def get(self, key: str, make: Callable[[], mjcf.Element]) -> mjcf.Element:
        if key not in self._cache:
            self._cache[key] = make()
        return self._cache[key]

    def flat(self, key: str, rgb: tuple[float, float, float], specular: float = 0.1) -> mjcf.Element:
        """An untextured material of one colour."""
        return self.get(key, lambda: self.b.root.asset.add("material", name=self.b.name(key), rgba=[*rgb, 1.0],
                                                            specular=specular))

    def textured(self, key: str, image: Callable[[], np.ndarray], repeat: tuple[float, float] = (1, 1)) -> mjcf.Element:
        return self.get(key, lambda: self.b.material(image(), repeat=repeat))


def _geom(b: Builder, name: str, kind: str, pos, size, material=None, rgba=None, euler=None, zaxis=None,
          solid: bool = True) -> Footprint:
    kw: dict = {"type": kind, "pos": list(pos), "size": list(size)}
    if material is not None:
        kw["material"] = material
    if rgba is not None:
        kw["rgba"] = list(rgba)
    if euler is not None:
        kw["euler"] = list(euler)
    if zaxis is not None:
        kw["zaxis"] = list(zaxis)
    if not solid:
        kw.update(contype=0, conaffinity=0)
    b.root.worldbody.add("geom", name=name, **kw)
    return geom_footprint(kind, pos, size, rotation(euler, zaxis))


def union(fps: list[Footprint]) -> Footprint:
    """The smallest footprint holding all of `fps`."""
    return Footprint(min(f.x0 for f in fps), min(f.y0 for f in fps), max(f.x1 for f in fps), max(f.y1 for f in fps),
                     min(f.z0 for f in fps), max(f.z1 for f in fps))


def building(b: Builder, name: str, rect: tuple[float, float, float, float], height: float,
             bay: mjcf.Element) -> Footprint:
    """A block on `rect` (x0, y0, x1, y1) of `height` m whose faces show the `bay` texture (one
    window bay x one storey) as many times as the face has bays and storeys: two boxes share the
    footprint, one showing the long faces, one (a little narrower) the short ones."""
    x0, y0, x1, y1 = rect
    cx, cy, hx, hy = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2
    floors = max(1, round(height / FLOOR_M))
    mat_x = b.root.asset.add("material", name=f"{name}_mx", texture=bay, specular=0.15,
                             texrepeat=[max(1, round(2 * hx / BAY_M)), floors])
    mat_y = b.root.asset.add("material", name=f"{name}_my", texture=bay, specular=0.15,
                             texrepeat=[max(1, round(2 * hy / BAY_M)), floors])
    # the faces normal to y (running along x) belong to the box that is longer in y, and vice versa
    _geom(b, f"{name}_a", "box", (cx, cy, height / 2), (hx - FACADE_INSET, hy, height / 2), mat_x)
    _geom(b, f"{name}_b", "box", (cx, cy, height / 2 - FACADE_INSET),
          (hx, hy - FACADE_INSET, height / 2 - FACADE_INSET), mat_y)
    return Footprint(x0, y0, x1, y1, 0.0, height)


@dataclass(frozen=True)
class Species:
    """A tree form: trunk height (m) and canopy radii (horizontal, vertical, m) ranges; evergreen
    trees keep their needles in autumn and winter (the foliage shift leaves them)."""

    trunk: tuple[float, float]
    radius: tuple[float, float]
    stretch: float  # canopy vertical radius / horizontal radius
    colours: tuple[tuple[float, float, float], ...]
    evergreen: bool = False


SPECIES = {
    "oak": Species((2.2, 3.0), (2.0, 2.8), 0.8, ((0.22, 0.42, 0.14), (0.3, 0.5, 0.18), (0.18, 0.35, 0.1))),
    "birch": Species((2.6, 3.4), (1.2, 1.6), 1.4, ((0.5, 0.65, 0.25), (0.6, 0.72, 0.3), (0.42, 0.58, 0.2))),
    "poplar": Species((1.2, 1.6), (0.9, 1.2), 3.5, ((0.3, 0.5, 0.2), (0.36, 0.56, 0.24))),
    "blossom": Species((1.8, 2.2), (1.6, 2.0), 0.75, ((0.9, 0.6, 0.7), (0.95, 0.75, 0.82), (0.8, 0.5, 0.6))),
    "pine": Species((0.8, 1.2), (1.3, 1.7), 2.6, ((0.08, 0.25, 0.12), (0.12, 0.3, 0.15)), evergreen=True),
    "maple": Species((2.0, 2.6), (1.8, 2.4), 0.9, ((0.35, 0.45, 0.12), (0.42, 0.52, 0.15), (0.28, 0.4, 0.1))),
}
"""Tree species by name: the district gives each cell one or two of them."""


def tree_size(species: str, rng: np.random.Generator) -> tuple[float, float]:
    """A tree's trunk height and canopy radius (m), drawn for `species`."""
    sp = SPECIES[species]
    return float(rng.uniform(*sp.trunk)), float(rng.uniform(*sp.radius))


def tree_footprints(xy: tuple[float, float], species: str, size: tuple[float, float]) -> tuple[Footprint, Footprint]:
    """(trunk, canopy) footprints of a tree of `species` and `size` = (trunk height, radius) m."""
    h, r = size
    rz = r * SPECIES[species].stretch
    trunk = geom_footprint("cylinder", (xy[0], xy[1], h / 2), (0.16 + 0.02 * r, h / 2))
    crown = geom_footprint("ellipsoid", (xy[0], xy[1], h + 0.8 * rz), (r, r, rz))
    return trunk, crown


def tree(b: Builder, mats: Materials, name: str, xy: tuple[float, float], species: str,
         size: tuple[float, float]) -> Footprint:
    """A trunk (solid cylinder) and a canopy (ellipsoid, no contact) of `species` and `size` =
    (trunk height, canopy radius) m; the object's kind in its name is "tree" (deciduous) or
    "conifer" (evergreen), as the caller chose it. The canopy's bottom is 0.2 of its height below
    the trunk's top (a poplar's reaches down to ~0.4 m)."""
    sp = SPECIES[species]
    h, r = size
    rz = r * sp.stretch
    bark = mats.textured("bark_birch" if species == "birch" else "bark",
                         lambda: textures.wood(b.rng, (0.85, 0.85, 0.8) if species == "birch" else (0.4, 0.3, 0.2)),
                         repeat=(1, 2))
    leaves = mats.textured(f"leaves_{species}", lambda: textures.foliage(b.rng, sp.colours), repeat=(2, 2))
    trunk = _geom(b, f"{name}_trunk", "cylinder", (xy[0], xy[1], h / 2), (0.16 + 0.02 * r, h / 2), bark)
    crown = _geom(b, f"{name}_canopy", "ellipsoid", (xy[0], xy[1], h + 0.8 * rz), (r, r, rz), leaves, solid=False)
    return union([trunk, crown])


def hedge(b: Builder, mats: Materials, name: str, rect: tuple[float, float, float, float],
          height: float = 1.2) -> Footprint:
    """A clipped hedge filling `rect` (x0, y0, x1, y1), `height` m tall."""
    mat = mats.textured("hedge", lambda: textures.foliage(b.rng, ((0.15, 0.36, 0.12), (0.2, 0.42, 0.15)), blobs=700),
                        repeat=(4, 1))
    x0, y0, x1, y1 = rect
    return _geom(b, f"{name}_box", "box", ((x0 + x1) / 2, (y0 + y1) / 2, height / 2),
                 ((x1 - x0) / 2, (y1 - y0) / 2, height / 2), mat)


CAR_HALF = (2.2, 0.9)  # a car's half length and half width (m)


def car(b: Builder, mats: Materials, name: str, xy: tuple[float, float], yaw: float,
        paint: tuple[float, float, float]) -> Footprint:
    """A parked car: body, cabin with dark windows, and two axles of wheels; 4.4 x 1.8 x 1.5 m."""
    c, s = math.cos(yaw), math.sin(yaw)
    key = "paint_" + "_".join(f"{v:.2f}" for v in paint)
    body = mats.flat(key, paint, specular=0.5)
    glass = mats.flat("car_glass", (0.12, 0.14, 0.18), specular=0.6)
    tyre = mats.flat("tyre", (0.05, 0.05, 0.05))
    fps = [_geom(b, f"{name}_body", "box", (xy[0], xy[1], 0.65), (CAR_HALF[0], CAR_HALF[1], 0.33), body,
                 euler=(0, 0, yaw)),
           _geom(b, f"{name}_cabin", "box", (xy[0] - 0.2 * c, xy[1] - 0.2 * s, 1.23), (1.2, 0.8, 0.26), glass,
                 euler=(0, 0, yaw))]
    for k, along in enumerate((1.35, -1.35)):
        fps.append(_geom(b, f"{name}_wheels{k}", "cylinder", (xy[0] + along * c, xy[1] + along * s, 0.33),
                         (0.33, 0.92), tyre, zaxis=(-s, c, 0.0)))
    return union(fps)


def bench(b: Builder, mats: Materials, name: str, xy: tuple[float, float], yaw: float) -> Footprint:
    """A park bench: a wooden seat on a dark frame, 1.8 m long."""
    wood = mats.textured("bench_wood", lambda: textures.wood(b.rng, (0.6, 0.42, 0.25)))
    return _geom(b, f"{name}_seat", "box", (xy[0], xy[1], 0.25), (0.9, 0.25, 0.25), wood, euler=(0, 0, yaw))


def litter_bin(b: Builder, mats: Materials, name: str, xy: tuple[float, float],
               colour: tuple[float, float, float]) -> Footprint:
    """A round bin, 1 m tall, of the cell's street-furniture colour."""
    key = "bin_" + "_".join(f"{v:.2f}" for v in colour)
    return _geom(b, f"{name}_can", "cylinder", (xy[0], xy[1], 0.5), (0.3, 0.5), mats.flat(key, colour))


def lamp(b: Builder, mats: Materials, name: str, xy: tuple[float, float], height: float = 5.0) -> Footprint:
    """A street lamp: a grey pole with a pale head (not a light source: lighting is global)."""
    pole = mats.flat("lamp_pole", (0.3, 0.32, 0.35))
    head = mats.flat("lamp_head", (0.95, 0.93, 0.8))
    fps = [_geom(b, f"{name}_pole", "cylinder", (xy[0], xy[1], height / 2), (0.08, height / 2), pole),
           _geom(b, f"{name}_head", "box", (xy[0], xy[1], height + 0.1), (0.35, 0.2, 0.1), head, solid=False)]
    return union(fps)


def sign(b: Builder, mats: Materials, name: str, xy: tuple[float, float], yaw: float, board: mjcf.Element,
         post: tuple[float, float, float], width: float = 1.6, height: float = 1.0) -> Footprint:
    """A sign: a post and a board (its picture facing along `yaw`) whose bottom is 1.4 m up."""
    c, s = math.cos(yaw), math.sin(yaw)
    key = "post_" + "_".join(f"{v:.2f}" for v in post)
    fps = [_geom(b, f"{name}_post", "cylinder", (xy[0], xy[1], 1.2), (0.06, 1.2), mats.flat(key, post)),
           # the box's local x is the board's thickness: yaw it to face along `yaw`
           _geom(b, f"{name}_board", "box", (xy[0] + 0.08 * c, xy[1] + 0.08 * s, 1.4 + height / 2),
                 (0.03, width / 2, height / 2), board, euler=(0, 0, yaw), solid=False)]
    return union(fps)


def fence(b: Builder, mats: Materials, name: str, a: tuple[float, float], c: tuple[float, float],
          height: float = 1.8, key: str = "fence_mesh",
          colours: tuple[tuple[int, int, int], tuple[int, int, int]] = ((70, 90, 75), (150, 165, 150))) -> Footprint:
    """A straight fence from `a` to `c` (x, y) m along x or y: a thin panel with a mesh texture."""
    mat = mats.textured(key, lambda: textures.stripes(colours, n=12, size=64), repeat=(max(1.0, _len(a, c) / 2), 1))
    x0, x1, y0, y1 = min(a[0], c[0]), max(a[0], c[0]), min(a[1], c[1]), max(a[1], c[1])
    half = (max((x1 - x0) / 2, 0.03), max((y1 - y0) / 2, 0.03), height / 2)
    return _geom(b, f"{name}_panel", "box", ((x0 + x1) / 2, (y0 + y1) / 2, height / 2), half, mat)


def _len(a, c) -> float:
    return float(math.hypot(c[0] - a[0], c[1] - a[1]))


LANDMARK_SHAPES = ("tower", "globe", "arch", "obelisk", "water-tower", "cubes", "billboard", "cross")
LANDMARK_COLOURS = ((0.85, 0.15, 0.1), (0.95, 0.8, 0.1), (0.15, 0.3, 0.85), (0.95, 0.95, 0.95), (0.6, 0.2, 0.75))


def landmark(b: Builder, mats: Materials, name: str, xy: tuple[float, float], shape: str,
             colour: tuple[float, float, float], picture: mjcf.Element | None = None) -> Footprint:
    """A tall landmark of one of LANDMARK_SHAPES in `colour`, standing on a 4 m x 4 m plot."""
    x, y = xy
    key = "mark_" + "_".join(f"{v:.2f}" for v in colour)
    m = mats.flat(key, colour, specular=0.3)
    grey = mats.flat("mark_grey", (0.45, 0.45, 0.48))
    g = lambda part, kind, pos, size, mat=m, **kw: _geom(b, f"{name}_{part}", kind, pos, size, mat, **kw)  # noqa: E731
    if shape == "tower":
        fps = [g("shaft", "cylinder", (x, y, 6.0), (1.0, 6.0)), g("top", "box", (x, y, 12.6), (1.5, 1.5, 0.6), grey)]
    elif shape == "globe":
        fps = [g("pole", "cylinder", (x, y, 3.5), (0.25, 3.5), grey), g("ball", "sphere", (x, y, 8.5), (1.8,))]
    elif shape == "arch":
        fps = [g("left", "box", (x - 1.6, y, 3.0), (0.4, 0.4, 3.0)),
               g("right", "box", (x + 1.6, y, 3.0), (0.4, 0.4, 3.0)),
               g("lintel", "box", (x, y, 6.4), (2.0, 0.45, 0.4))]
    elif shape == "obelisk":
        fps = [g("plinth", "box", (x, y, 0.5), (1.2, 1.2, 0.5), grey), g("needle", "box", (x, y, 6.0), (0.5, 0.5, 5.0))]
    elif shape == "water-tower":
        fps = [g("leg", "cylinder", (x, y, 4.0), (0.35, 4.0), grey), g("tank", "cylinder", (x, y, 9.5), (1.8, 1.5))]
    elif shape == "cubes":
        fps = [g("cube0", "box", (x, y, 1.0), (1.0, 1.0, 1.0), euler=(0, 0, 0.3)),
               g("cube1", "box", (x, y, 2.8), (0.8, 0.8, 0.8), euler=(0, 0, 0.9)),
               g("cube2", "box", (x, y, 4.2), (0.6, 0.6, 0.6), euler=(0, 0, 1.5))]
    elif shape == "billboard":
        board = picture if picture is not None else m
        fps = [g("post", "box", (x, y, 2.5), (0.2, 0.2, 2.5), grey),
               g("board", "box", (x, y, 6.0), (1.8, 0.15, 1.2), board, euler=(0, 0, 0.0)),
               g("frame", "box", (x, y - 0.2, 6.0), (1.9, 0.05, 1.3), m)]
    elif shape == "cross":
        fps = [g("mast", "box", (x, y, 4.5), (0.3, 0.3, 4.5)), g("bar", "box", (x, y, 6.5), (1.8, 0.3, 0.3))]
    else:
        raise ValueError(f"unknown landmark shape {shape!r}: choose one of {', '.join(LANDMARK_SHAPES)}")
    return union(fps)


def container(b: Builder, mats: Materials, name: str, xy: tuple[float, float], yaw: float,
              colour: tuple[float, float, float], z0: float = 0.0) -> Footprint:
    """A 6 m shipping container (corrugated, `colour`), standing at height z0 m (stacked)."""
    key = "box_" + "_".join(f"{v:.2f}" for v in colour)
    mat = mats.textured(key, lambda: textures.facade_bay(b.rng, colour, colour, "cladding"), repeat=(4, 1))
    return _geom(b, f"{name}_box", "box", (xy[0], xy[1], z0 + 1.3), (3.0, 1.2, 1.3), mat, euler=(0, 0, yaw))


# --- construction site pieces (added by the outdoor domain shift) ---------------------------------

def site_hut(b: Builder, mats: Materials, name: str, xy: tuple[float, float], yaw: float) -> Footprint:
    """A site office: a 6 m x 2.5 m x 2.7 m cabin, white with blue windows."""
    bay = mats.textured("hut", lambda: textures.facade_bay(b.rng, (0.92, 0.92, 0.88), (0.2, 0.3, 0.6), "ribbon"),
                        repeat=(2, 1))
    return _geom(b, f"{name}_cabin", "box", (xy[0], xy[1], 1.35), (3.0, 1.25, 1.35), bay, euler=(0, 0, yaw))


def barrier(b: Builder, mats: Materials, name: str, xy: tuple[float, float], yaw: float) -> Footprint:
    """A red-and-white road barrier, 2 m long, 1 m tall."""
    mat = mats.textured("barrier", lambda: textures.stripes(((220, 30, 25), (245, 245, 245)), n=4), repeat=(2, 1))
    return _geom(b, f"{name}_plank", "box", (xy[0], xy[1], 0.5), (1.0, 0.1, 0.5), mat, euler=(0, 0, yaw))


def cone(b: Builder, mats: Materials, name: str, xy: tuple[float, float]) -> Footprint:
    """A traffic cone (a striped cylinder: MuJoCo has no cone), 0.75 m tall."""
    mat = mats.textured("cone", lambda: textures.stripes(((250, 110, 10), (245, 245, 245)), n=3, diagonal=False))
    return _geom(b, f"{name}_body", "cylinder", (xy[0], xy[1], 0.375), (0.16, 0.375), mat)


def site(b: Builder, mats: Materials, name: str, rect: tuple[float, float, float, float],
         rng: np.random.Generator) -> Footprint:
    """A construction site fenced on `rect` (x0, y0, x1, y1; at least 8 m x 5 m): orange mesh fences
    on its four sides, a site hut inside, two barriers outside one long side and cones outside the
    other. Everything stands within `rect` grown by SITE_APRON."""
    x0, y0, x1, y1 = rect
    orange = ((235, 120, 20), (250, 200, 150))
    fps = []
    corners = ((x0, y0), (x1, y0), (x1, y1), (x0, y1))
    for k, (a, c) in enumerate(zip(corners, corners[1:] + corners[:1])):
        fps.append(fence(b, mats, f"{name}_fence{k}", a, c, 1.8, key="site_mesh", colours=orange))
    along_x = (x1 - x0) >= (y1 - y0)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    fps.append(site_hut(b, mats, f"{name}_hut", (cx, cy), 0.0 if along_x else math.pi / 2))
    out = SITE_APRON / 2
    for k, t in enumerate((0.25, 0.75)):
        p = (x0 + t * (x1 - x0), y0 - out) if along_x else (x0 - out, y0 + t * (y1 - y0))
        fps.append(barrier(b, mats, f"{name}_barrier{k}", p, 0.0 if along_x else math.pi / 2))
    for k in range(int(rng.integers(3, 6))):
        t = (k + 0.5) / 5
        p = (x0 + t * (x1 - x0), y1 + out) if along_x else (x1 + out, y0 + t * (y1 - y0))
        fps.append(cone(b, mats, f"{name}_cone{k}", p))
    return union(fps)


SITE_APRON = 1.0
"""Width (m) of the strip round a construction site's fence that holds its barriers and cones."""
