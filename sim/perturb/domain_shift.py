"""Domain shift: objects moved, removed or added, posters swapped, floors changed, in the whole scene or named regions."""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Literal

import cv2
import mujoco
import numpy as np

from scenes import textures
from sim.perturb.base import Perturbation, _as_tuple, _number, _require, _state, register

# --- domain shift ---------------------------------------------------------------------------------

POSTER_MODES = ("keep", "swap", "new")
FLOORS = ("snow", "leaves")
_HIDDEN_GROUP = 5  # the renderer draws geom groups 0-2 by default: group 5 is invisible
MOVE_TRIES = 32
"""Directions drawn for a moved prop before it is left in place (no free landing spot)."""
ROUTE_CLEARANCE_M = 0.45
"""A moved prop keeps this far (m) from the route: the robot's half-width (0.335 m) and a margin."""


def floor_texture(kind: str, rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """A floor texture (RGB uint8, one tile per metre): "snow" (near white, faint blue-grey drifts)
    or "leaves" (fallen leaves, brown, ochre and green, on dark soil)."""
    if kind == "snow":
        g = 0.86 + 0.08 * textures._smooth_noise(rng, (size, size), size // 8) + 0.04 * rng.random((size, size))
        return np.clip(g[..., None] * np.array([245.0, 248.0, 255.0]), 0, 255).astype(np.uint8)
    img = np.zeros((size, size, 3), np.uint8)
    soil = 0.7 + 0.6 * textures._smooth_noise(rng, (size, size), size // 16)
    img[:] = (70 * soil[..., None] * np.array([1.0, 0.8, 0.55])).astype(np.uint8)
    palette = np.array([[150, 85, 30], [190, 120, 40], [120, 60, 25], [95, 120, 40], [170, 150, 60]])
    for _ in range(260):
        c = tuple(int(v) for v in palette[rng.integers(len(palette))] * rng.uniform(0.7, 1.1))
        centre = (int(rng.integers(size)), int(rng.integers(size)))
        axes = (int(rng.integers(5, 12)), int(rng.integers(2, 6)))
        cv2.ellipse(img, centre, axes, float(rng.uniform(0, 180)), 0, 360, c, -1)
    return img


@register("domain-shift")
@dataclass(frozen=True)
class DomainShift(Perturbation):
    """A changed lab (the DSL paper's domain-shifted places; SSM-Nav's robustness to change): props
    moved or removed, boxes added, posters swapped or replaced, the floor covered, colours changed.

    Acts on the whole scene or on named `scene.regions`: a prop is affected when its centre lies in
    a region; a region's floor is covered by a patch of the new floor. A prop is the static geoms of
    one kind (name prefix: `kinds`) whose footprints touch, so a table's top and legs move together.
    The layout of the shift is drawn from `seed` (not the world's seed), so the teach and the repeat
    world of a trial see the same changed lab. Textures are made in on_build, the rest is set on
    the compiled model in on_reset (idempotent: a second reset gives the same shift).
    """

    regions: tuple[str, ...] = ()
    """Names of `scene.regions` to change; () = the whole scene."""
    kinds: tuple[str, ...] = ("table", "shelf", "cabinet", "crate")
    """Geom name prefixes of the props that `move`, `remove_fraction` and `recolour` act on."""
    move: float = 0.0
    """Distance (m) each selected prop moves, in a random horizontal direction in which it lands
    clear of the walls, the other props and the route (ROUTE_CLEARANCE_M); a prop with no such
    direction in MOVE_TRIES draws stays put. In the lab at 0.5 / 1 / 2 m, 15 / 10 / 4 of its 19 props
    find room (seed 3)."""
    remove_fraction: float = 0.0
    """Fraction (0..1) of the selected props removed: invisible and without contact."""
    add: tuple[tuple[float, float], ...] = ()
    """Floor positions (x, y) m of added boxes (cartons with a generated texture)."""
    add_size: float = 0.5
    """Side (m) of the added boxes."""
    posters: Literal["keep", "swap", "new"] = "keep"
    """"keep"; "swap" (the selected posters trade pictures, none keeps its own: needs >= 2);
    "new" (each selected poster shows a new seeded picture)."""
    floor: Literal["snow", "leaves"] | None = None
    """None (keep), "snow" (near white) or "leaves" (brown / green): the floor of the selection."""
    recolour: float = 0.0
    """Blend (0..1) of each selected prop's colour towards a random colour (tints textures)."""
    seed: int = 0
    """Seed of the shift's layout (directions, which props go, new textures, colours)."""

    def __post_init__(self) -> None:
        for f in ("regions", "kinds", "add"):
            _as_tuple(self, f)
        _require(all(isinstance(r, str) for r in self.regions), self, "regions", self.regions,
                 "must be a list of region names of the scene (e.g. ['east']), or empty for the whole scene")
        _require(all(isinstance(k, str) and k for k in self.kinds), self, "kinds", self.kinds,
                 "must be a list of geom name prefixes (e.g. ['table', 'crate'])")
        _require(_number(self.move) and 0.0 <= self.move <= 5.0, self, "move", self.move, "must be in [0, 5] m")
        _require(_number(self.remove_fraction) and 0.0 <= self.remove_fraction <= 1.0, self, "remove_fraction",
                 self.remove_fraction, "must be a fraction in [0, 1]")
        _require(all(len(a) == 2 and all(_number(v) for v in a) for a in self.add), self, "add", self.add,
                 "must be a list of (x, y) floor positions in metres")
        _require(_number(self.add_size) and 0.05 <= self.add_size <= 2.0, self, "add_size", self.add_size,
                 "must be a box side in [0.05, 2] m")
        _require(self.posters in POSTER_MODES, self, "posters", self.posters,
                 f"must be one of {', '.join(POSTER_MODES)}")
        _require(self.floor is None or self.floor in FLOORS, self, "floor", self.floor,
                 f"must be one of {', '.join(FLOORS)} or left out")
        _require(_number(self.recolour) and 0.0 <= self.recolour <= 1.0, self, "recolour", self.recolour,
                 "must be a blend in [0, 1]")
        _require(isinstance(self.seed, (int, np.integer)) and not isinstance(self.seed, bool), self, "seed",
                 self.seed, "must be an integer")

    @property
    def _tag(self) -> str:
        """Name stem of what on_build adds: a digest of the fields, so on_reset finds it again."""
        return "shift" + hashlib.sha1(repr(self).encode()).hexdigest()[:6]

    def _rng(self, stream: int) -> np.random.Generator:
        return np.random.default_rng([int(self.seed), 7011, stream])

    # on_build: what needs new assets or geoms
    def on_build(self, root, robot_root, rng) -> None:
        tag = self._tag
        _require(root.find("material", f"{tag}_probe") is None, self, "seed", self.seed,
                 "repeats an identical domain-shift in this scenario: merge the two or give them different seeds")
        root.asset.add("material", name=f"{tag}_probe")
        if self.posters == "new":
            trng = self._rng(1)
            for g in root.find_all("geom", exclude_attachments=True):
                if g.name and g.name.startswith("poster"):
                    tex = root.asset.add("texture", name=f"{g.name}_{tag}_tex", type="2d",
                                         file=textures.png(textures.poster(trng)))
                    root.asset.add("material", name=f"{g.name}_{tag}", texture=tex, specular=0.1)
        if self.floor is not None:
            tex = root.asset.add("texture", name=f"{tag}_floor_tex", type="2d",
                                 file=textures.png(floor_texture(self.floor, self._rng(2))))
            mat = root.asset.add("material", name=f"{tag}_floor", texture=tex, texrepeat=[1, 1], texuniform=True,
                                 specular=0.1)
            for i in range(len(self.regions)):  # patches, sized to their region in on_reset; boxes, not
                # planes: a plane would count as ground for World.teleport everywhere
                root.worldbody.add("geom", name=f"{tag}_floor{i}", type="box", size=[1, 1, 0.001], pos=[0, 0, -1],
                                   material=mat, contype=0, conaffinity=0, group=_HIDDEN_GROUP)
        if self.add:
            arng = self._rng(3)
            h = self.add_size / 2
            for i, (x, y) in enumerate(self.add):
                tex = root.asset.add("texture", name=f"{tag}_add{i}_tex", type="2d",
                                     file=textures.png(textures.poster(arng)))
                mat = root.asset.add("material", name=f"{tag}_add{i}_mat", texture=tex, specular=0.1)
                root.worldbody.add("geom", name=f"added_{tag}_{i}", type="box", size=[h, h, h], pos=[x, y, h],
                                   euler=[0, 0, float(arng.uniform(-np.pi, np.pi))], material=mat)

    # on_reset: selections and edits on the compiled model
    def on_reset(self, world, rng) -> None:
        m, d = world.model, world.data
        arrays = ("geom_pos", "geom_size", "geom_matid", "geom_rgba", "geom_group", "geom_contype",
                  "geom_conaffinity", "mat_rgba")
        st = _state(world, self)
        if "orig" not in st:
            st["orig"] = {a: getattr(m, a).copy() for a in arrays}
        for a in arrays:
            getattr(m, a)[:] = st["orig"][a]
        mujoco.mj_kinematics(m, d)  # geom frames of the restored model, for the selections below
        rects = self._rects(world)
        static = [i for i in range(m.ngeom) if m.geom_bodyid[i] == 0]
        name = {i: m.geom(i).name for i in static}
        inside = {i: self._inside(m.geom_pos[i, :2], rects) for i in static}

        candidates = [i for i in static if name[i].startswith(self.kinds)
                      and m.geom_type[i] != mujoco.mjtGeom.mjGEOM_PLANE]
        props = [g for g in _props(m, d, candidates) if self._inside(m.geom_pos[g, :2].mean(axis=0), rects)]
        changed: list[tuple[float, float, float, float]] = []  # footprints of what changes (ground truth)
        # one stream per kind of change: varying one field leaves the others' draws alone
        mrng, crng, rrng = self._rng(4), self._rng(6), self._rng(7)
        if self.move > 0:
            lo, hi = _boxes(m, d)
            corridor = _corridor(world.scene.route)
        for g in props:
            a = mrng.uniform(-np.pi, np.pi)
            if self.recolour > 0:
                changed.append(_footprint(m, d, g))
            if self.move > 0:
                # a direction in which the prop lands clear of every other static geom (walls, other
                # props) and of the route's corridor; none in MOVE_TRIES draws: it stays where it is
                others = np.setdiff1d(static, g)
                for _ in range(MOVE_TRIES):
                    shift = self.move * np.array([np.cos(a), np.sin(a)])
                    if not _blocked(lo[g].min(0), hi[g].max(0), shift, lo[others], hi[others], corridor):
                        changed += [_footprint(m, d, g), _footprint(m, d, g, shift)]
                        m.geom_pos[g, :2] += shift
                        lo[g, :2] += shift
                        hi[g, :2] += shift
                        break
                    a = mrng.uniform(-np.pi, np.pi)
        if self.move > 0:
            # the world body's collision tree was built around the compiled positions: without the
            # midphase, moved geoms collide where they are (costs microseconds in a room this size)
            m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)
        orig = st["orig"]
        for g in props:
            colour = crng.uniform(0.1, 0.95, size=3)
            for i in g:
                j = m.geom_matid[i]
                if j >= 0:  # a textured geom: tint its material
                    m.mat_rgba[j, :3] = (1 - self.recolour) * orig["mat_rgba"][j, :3] + self.recolour * colour
                else:
                    m.geom_rgba[i, :3] = (1 - self.recolour) * orig["geom_rgba"][i, :3] + self.recolour * colour
        for k in rrng.permutation(len(props))[:int(round(self.remove_fraction * len(props)))]:
            g = props[k]
            changed.append(_footprint(m, d, g))
            m.geom_group[g] = _HIDDEN_GROUP
            m.geom_contype[g] = 0
            m.geom_conaffinity[g] = 0

        posters = [i for i in static if name[i].startswith("poster") and inside[i]]
        if self.posters == "new" or (self.posters == "swap" and len(posters) >= 2):
            changed += [_footprint(m, d, np.array([i])) for i in posters]
        if self.posters == "swap" and len(posters) >= 2:
            order = self._rng(5).permutation(posters)
            mats = m.geom_matid[order].copy()
            m.geom_matid[order] = np.roll(mats, -1)  # one cycle through all: none keeps its own
        elif self.posters == "new":
            for i in posters:
                m.geom_matid[i] = m.material(f"{name[i]}_{self._tag}").id

        for i in range(m.ngeom):
            if m.geom(i).name.startswith(f"added_{self._tag}_"):
                changed.append(_footprint(m, d, np.array([i])))
        if self.floor is not None:
            mat = m.material(f"{self._tag}_floor").id
            if not self.regions:
                for i in static:
                    if m.geom_type[i] == mujoco.mjtGeom.mjGEOM_PLANE and not name[i].startswith(self._tag):
                        m.geom_matid[i] = mat
                        (x, y), (hx, hy) = m.geom_pos[i, :2], m.geom_size[i, :2]
                        changed.append((x - hx, y - hy, x + hx, y + hy))
            changed += list(rects or [])
            for k, (x0, y0, x1, y1) in enumerate(rects or []):
                i = m.geom(f"{self._tag}_floor{k}").id
                m.geom_pos[i] = [(x0 + x1) / 2, (y0 + y1) / 2, 0.001]  # top 2 mm above the floor: no z-fighting
                m.geom_size[i, :2] = [(x1 - x0) / 2, (y1 - y0) / 2]
                m.geom_group[i] = 0
        if rects is not None and changed:
            changed = list(rects)  # a shifted region counts whole: the truth is per region, not per prop
        st["changed"] = [tuple(float(v) for v in r) for r in changed]
        mujoco.mj_forward(m, d)

    def changed_rects(self, world) -> list[tuple[float, float, float, float]]:
        """The selected regions' rectangles when anything in them changed; for a whole-scene shift,
        the footprint of every prop moved (before and after), removed or recoloured, every poster
        changed, every box added and the floor planes re-covered. Ground truth: metrics only."""
        return list(_state(world, self).get("changed", []))

    def _rects(self, world) -> list[tuple[float, float, float, float]] | None:
        """The selected regions' rectangles, or None for the whole scene."""
        if not self.regions:
            return None
        self.check(world.scene)
        return [tuple(world.scene.regions[r]) for r in self.regions]

    def check(self, scene) -> None:
        known = scene.regions
        for r in self.regions:
            _require(r in known, self, "regions", r, f"is not a region of scene {scene.name!r}: choose from "
                                                     f"{', '.join(sorted(known)) or '(none)'}")

    @staticmethod
    def _inside(xy: np.ndarray, rects) -> bool:
        return rects is None or any(x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1 for x0, y0, x1, y1 in rects)


def _footprint(model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray,
               shift: np.ndarray | None = None) -> tuple[float, float, float, float]:
    """World-axis floor rectangle (x0, y0, x1, y1), m, covering the geoms, moved by `shift` (x, y)."""
    ext = np.abs(data.geom_xmat[geoms].reshape(-1, 3, 3)) @ model.geom_size[geoms][..., None]
    lo = (data.geom_xpos[geoms, :2] - ext[:, :2, 0]).min(axis=0)
    hi = (data.geom_xpos[geoms, :2] + ext[:, :2, 0]).max(axis=0)
    if shift is not None:
        lo, hi = lo + shift, hi + shift
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def _boxes(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """Every geom's world-axis bounding box (ngeom, 3) low and high corners, m; planes get none
    (an empty box), invisible and contact-free geoms neither."""
    lo, hi = np.full((model.ngeom, 3), np.inf), np.full((model.ngeom, 3), -np.inf)
    for i in range(model.ngeom):
        if model.geom_type[i] == mujoco.mjtGeom.mjGEOM_PLANE or model.geom_group[i] == _HIDDEN_GROUP:
            continue
        ext = np.abs(data.geom_xmat[i].reshape(3, 3)) @ model.geom_size[i]
        lo[i], hi[i] = data.geom_xpos[i] - ext, data.geom_xpos[i] + ext
    return lo, hi


def _corridor(route) -> np.ndarray:
    """Points every 0.1 m along the route, for the clearance check of moved props."""
    return route.point_at(np.arange(0.0, route.length, 0.1))


def _blocked(lo: np.ndarray, hi: np.ndarray, shift: np.ndarray, others_lo: np.ndarray, others_hi: np.ndarray,
             corridor: np.ndarray) -> bool:
    """Whether the box (lo, hi) moved by `shift` (x, y) lands within ROUTE_CLEARANCE_M of a corridor
    point, or sweeps through another box (by more than 1 cm) on its way: the swept box, so that
    a prop cannot jump through a wall."""
    a_lo, a_hi = lo.copy(), hi.copy()
    a_lo[:2] += shift
    a_hi[:2] += shift
    s_lo, s_hi = np.minimum(lo, a_lo), np.maximum(hi, a_hi)
    if np.all((s_lo + 0.01 < others_hi) & (others_lo + 0.01 < s_hi), axis=1).any():
        return True
    near = np.all((corridor > a_lo[:2] - ROUTE_CLEARANCE_M) & (corridor < a_hi[:2] + ROUTE_CLEARANCE_M), axis=1)
    return bool(near.any())


def _props(model: mujoco.MjModel, data: mujoco.MjData, geoms: list[int]) -> list[np.ndarray]:
    """Group static geoms into props: geoms of one kind (name before the last '_') whose horizontal
    footprints (world-axis bounding boxes) touch within 1 cm are one prop."""
    box_lo, box_hi = _boxes(model, data)
    lo = {i: box_lo[i, :2] - 0.01 for i in geoms}
    hi = {i: box_hi[i, :2] + 0.01 for i in geoms}
    parent = {i: i for i in geoms}

    def root(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    kind = {i: model.geom(i).name.rsplit("_", 1)[0] for i in geoms}
    for a_idx, a in enumerate(geoms):
        for b in geoms[a_idx + 1:]:
            if kind[a] == kind[b] and np.all(lo[a] <= hi[b]) and np.all(lo[b] <= hi[a]):
                parent[root(a)] = root(b)
    groups: dict[int, list[int]] = {}
    for i in geoms:
        groups.setdefault(root(i), []).append(i)
    return [np.array(g) for g in groups.values()]


