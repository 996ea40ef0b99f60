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
    """Distance (m) each selected prop moves, in a random horizontal direction."""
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
        # one stream per kind of change: varying one field leaves the others' draws alone
        mrng, crng, rrng = self._rng(4), self._rng(6), self._rng(7)
        for g in props:
            a = mrng.uniform(-np.pi, np.pi)
            m.geom_pos[g, :2] += self.move * np.array([np.cos(a), np.sin(a)])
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
            m.geom_group[g] = _HIDDEN_GROUP
            m.geom_contype[g] = 0
            m.geom_conaffinity[g] = 0

        posters = [i for i in static if name[i].startswith("poster") and inside[i]]
        if self.posters == "swap" and len(posters) >= 2:
            order = self._rng(5).permutation(posters)
            mats = m.geom_matid[order].copy()
            m.geom_matid[order] = np.roll(mats, -1)  # one cycle through all: none keeps its own
        elif self.posters == "new":
            for i in posters:
                m.geom_matid[i] = m.material(f"{name[i]}_{self._tag}").id

        if self.floor is not None:
            mat = m.material(f"{self._tag}_floor").id
            if not self.regions:
                for i in static:
                    if m.geom_type[i] == mujoco.mjtGeom.mjGEOM_PLANE and not name[i].startswith(self._tag):
                        m.geom_matid[i] = mat
            for k, (x0, y0, x1, y1) in enumerate(rects or []):
                i = m.geom(f"{self._tag}_floor{k}").id
                m.geom_pos[i] = [(x0 + x1) / 2, (y0 + y1) / 2, 0.001]  # top 2 mm above the floor: no z-fighting
                m.geom_size[i, :2] = [(x1 - x0) / 2, (y1 - y0) / 2]
                m.geom_group[i] = 0
        mujoco.mj_forward(m, d)

    def _rects(self, world) -> list[tuple[float, float, float, float]] | None:
        """The selected regions' rectangles, or None for the whole scene."""
        if not self.regions:
            return None
        known = world.scene.regions
        for r in self.regions:
            _require(r in known, self, "regions", r, f"is not a region of scene {world.scene.name!r}: choose from "
                                                     f"{', '.join(sorted(known)) or '(none)'}")
        return [tuple(known[r]) for r in self.regions]

    @staticmethod
    def _inside(xy: np.ndarray, rects) -> bool:
        return rects is None or any(x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1 for x0, y0, x1, y1 in rects)


def _props(model: mujoco.MjModel, data: mujoco.MjData, geoms: list[int]) -> list[np.ndarray]:
    """Group static geoms into props: geoms of one kind (name before the last '_') whose horizontal
    footprints (world-axis bounding boxes) touch within 1 cm are one prop."""
    lo, hi = {}, {}
    for i in geoms:
        ext = np.abs(data.geom_xmat[i].reshape(3, 3)) @ model.geom_size[i]
        lo[i], hi[i] = data.geom_xpos[i, :2] - ext[:2] - 0.01, data.geom_xpos[i, :2] + ext[:2] + 0.01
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


