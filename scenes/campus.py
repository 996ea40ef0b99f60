"""The outdoor campus: a ~220 m loop on paved and unpaved paths with sharp corners over uneven
ground, between buildings and trees (SSM-Nav Sec. IV-B, Fig. 9).

The ground is a height field with gentle bumps; the paths are painted into the ground texture,
paved (asphalt) on some legs and unpaved (gravel) on others. Fixed layout and texture seed.
Checkpoints: 8 route distances for the paper's hand-measured error points.
"""
from __future__ import annotations

import cv2
import numpy as np
from dm_control import mjcf

from nav.types import Pose2D
from scenes import props, textures
from scenes.route import Route
from scenes.spec import SceneSpec

HALF = (55.0, 40.0)  # ground half-extent (m)
TEXTURE_SEED = 2209  # fixed: the same campus everywhere
BUMP_M = 0.08  # height of the ground's bumps (m)
# SSM-Nav Sec. IV-B: 220 m, paved and unpaved, sharp corners. (x, y) in metres.
LOOP = np.array([[-35.0, -20.0], [35.0, -20.0], [35.0, 5.0], [15.0, 5.0], [15.0, 20.0], [-35.0, 20.0]])
PAVED_LEGS = (0, 1, 4)  # legs (from vertex i to i+1) that are asphalt; the others are gravel
BUILDINGS = (((-1.0, -4.0), (22.0, 10.0), 12.0), ((-22.0, 0.0), (6.0, 20.0), 7.0),
             ((27.0, -8.0), (8.0, 9.0), 9.0), ((0.0, -32.0), (40.0, 8.0), 14.0),
             ((-47.0, 0.0), (6.0, 30.0), 10.0), ((47.0, -12.0), (7.0, 20.0), 16.0),
             ((-10.0, 31.0), (30.0, 7.0), 9.0), ((28.0, 22.0), (12.0, 10.0), 11.0))
"""Buildings around and inside the loop: (centre xy, size xy, height) in m, all at least 4 m from
the paths (tests/scenes checks the clearance)."""
N_CHECKPOINTS = 8  # SSM-Nav Sec. IV-B: error measured by hand at 8 places
VARIANTS = ("default",)


def building_rects() -> list[tuple[float, float, float, float]]:
    """Each building's footprint (x0, y0, x1, y1), m."""
    return [(c[0] - w / 2, c[1] - d / 2, c[0] + w / 2, c[1] + d / 2) for c, (w, d), _ in BUILDINGS]


def checkpoints(route: Route, n: int = N_CHECKPOINTS) -> np.ndarray:
    """Route distances (m) of the error checkpoints, evenly spread and away from the start."""
    return (np.arange(n) + 0.5) * route.length / n


def _ground_texture(rng: np.random.Generator, px_per_m: float = 16.0) -> np.ndarray:
    w, h = int(2 * HALF[0] * px_per_m), int(2 * HALF[1] * px_per_m)
    noise = cv2.resize(rng.random((h // 16, w // 16)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
    fine = rng.random((h, w)).astype(np.float32)
    grass = np.stack([0.22 + 0.1 * noise, 0.45 + 0.15 * noise, 0.18 + 0.05 * noise], -1) * (0.85 + 0.3 * fine[..., None])
    img = np.clip(grass * 255, 0, 255).astype(np.uint8)

    def to_px(p):  # hfield texture: column 0 at x = -HALF_x, row 0 at y = +HALF_y
        return (int((p[0] + HALF[0]) * px_per_m), int((HALF[1] - p[1]) * px_per_m))

    n = len(LOOP)
    for i in range(n):
        a, b = LOOP[i], LOOP[(i + 1) % n]
        paved = i in PAVED_LEGS
        colour = (78, 78, 82) if paved else (150, 125, 95)
        width = int((3.0 if paved else 2.2) * px_per_m)
        cv2.line(img, to_px(a), to_px(b), colour, width)
        for p in (a, b):
            cv2.circle(img, to_px(p), width // 2, colour, -1)
    # grain: speckles on the paths, kerb lines on the asphalt
    speck = (rng.random((h, w)) - 0.5) * 40
    mask = (np.abs(img.astype(int) - [78, 78, 82]).sum(-1) < 3) | (np.abs(img.astype(int) - [150, 125, 95]).sum(-1) < 3)
    img = np.where(mask[..., None], np.clip(img + speck[..., None], 0, 255), img).astype(np.uint8)
    return img


def _facade(rng: np.random.Generator, floors: int, bays: int) -> np.ndarray:
    """A building front: a wall colour with a grid of windows, a door-level band."""
    h, w = 64 * floors, 48 * bays
    base = np.array(props_colour(rng)) * 255
    img = np.empty((h, w, 3), np.uint8)
    img[:] = base
    img = (img * (0.9 + 0.1 * rng.random((h, w, 1)))).astype(np.uint8)
    glass = rng.integers(40, 110, size=3)
    for f in range(floors):
        for b in range(bays):
            if rng.random() < 0.9:
                y0, x0 = f * 64 + 14, b * 48 + 10
                cv2.rectangle(img, (x0, y0), (x0 + 28, y0 + 36), tuple(int(v) for v in glass + rng.integers(0, 40)), -1)
                cv2.rectangle(img, (x0, y0), (x0 + 28, y0 + 36), (230, 230, 230), 2)
    return img


def props_colour(rng: np.random.Generator) -> tuple[float, float, float]:
    return tuple(float(v) for v in 0.45 + 0.45 * rng.random(3))


def _building(b: props.Builder, centre: tuple[float, float], size: tuple[float, float], height: float) -> None:
    floors = max(2, int(height / 3.2))
    mat_x = b.material(_facade(b.rng, floors, max(2, int(size[1] / 3))), repeat=(1, 1))
    mat_y = b.material(_facade(b.rng, floors, max(2, int(size[0] / 3))), repeat=(1, 1))
    # two boxes sharing the footprint give the long and short facades their own window counts
    b.box((centre[0], centre[1], height / 2), (size[0] / 2, size[1] / 2, height / 2), mat_y, region="building")
    b.box((centre[0], centre[1], height / 2), (size[0] / 2 - 0.01, size[1] / 2 + 0.01, height / 2 - 0.01), mat_x,
          region="building", contact=False)


def _tree(b: props.Builder, xy: tuple[float, float], leaves: mjcf.Element, bark: mjcf.Element) -> None:
    h = float(b.rng.uniform(2.0, 3.2))
    r = float(b.rng.uniform(1.2, 2.4))
    b.root.worldbody.add("geom", name=b.name("tree_trunk_"), type="cylinder", size=[0.18, h / 2],
                         pos=[xy[0], xy[1], h / 2], material=bark)
    b.root.worldbody.add("geom", name=b.name("tree_canopy_"), type="ellipsoid", size=[r, r, r * 0.8],
                         pos=[xy[0], xy[1], h + r * 0.6], material=leaves, contype=0, conaffinity=0)


def build(variant: str = "default", offscreen: tuple[int, int] = (640, 480)) -> SceneSpec:
    """Build the campus MJCF (one variant)."""
    root = mjcf.RootElement(model="campus")
    props.configure_visual(root, offscreen)
    root.visual.map.zfar = 250.0
    root.visual.headlight.ambient = [0.35, 0.35, 0.35]
    b = props.Builder(root, np.random.default_rng(TEXTURE_SEED))
    root.asset.add("texture", name="sky", type="skybox", builtin="gradient", rgb1=[0.55, 0.7, 0.95],
                   rgb2=[0.95, 0.96, 1.0], width=128, height=128)
    root.worldbody.add("light", name="sun", directional=True, castshadow=False, pos=[0, 0, 50], dir=[0.4, 0.3, -1.0],
                       diffuse=[0.75, 0.72, 0.65], specular=[0.1, 0.1, 0.1])

    nrow, ncol = int(4 * HALF[1]) + 1, int(4 * HALF[0]) + 1  # 0.5 m cells
    bumps = _bumps(np.random.default_rng(TEXTURE_SEED + 1), nrow, ncol)
    hfield = root.asset.add("hfield", name="ground", nrow=nrow, ncol=ncol, size=[HALF[0], HALF[1], BUMP_M, 0.5],
                            elevation=bumps.ravel().tolist())
    ground_mat = b.material(_ground_texture(b.rng), repeat=(1, 1))
    root.worldbody.add("geom", name="ground", type="hfield", hfield=hfield, material=ground_mat,
                       friction=[1.0, 0.005, 0.0001])

    for centre, size, height in BUILDINGS:
        _building(b, centre, size, height)
    leaves = b.material(textures.plaster(b.rng, (0.3, 0.55, 0.25)), repeat=(2, 2))
    bark = b.material(textures.wood(b.rng, (0.4, 0.3, 0.2)), repeat=(1, 2))
    route = Route(LOOP, closed=True)
    for s in np.arange(4.0, route.length, 9.0):
        p = route.point_at(s)
        h = route.heading_at(s)
        side = 1 if b.rng.random() < 0.5 else -1
        off = float(b.rng.uniform(3.5, 5.5))
        _tree(b, (p[0] - side * off * np.sin(h), p[1] + side * off * np.cos(h)), leaves, bark)
    start = Pose2D(float(LOOP[0, 0]), float(LOOP[0, 1]), route.heading_at(0.0))
    regions = {"south": (-55.0, -40.0, 55.0, -10.0), "east": (20.0, -10.0, 55.0, 40.0),
               "north": (-55.0, 10.0, 20.0, 40.0), "west": (-55.0, -10.0, -25.0, 10.0)}
    return SceneSpec("campus", variant, root, route, start, regions, offscreen,
                     footprints=[r for r in building_rects() if -35.0 < (r[0] + r[2]) / 2 < 35.0
                                 and -20.0 < (r[1] + r[3]) / 2 < 20.0])  # those inside the loop, for plots


def _bumps(rng: np.random.Generator, nrow: int, ncol: int) -> np.ndarray:
    """Height-field data in [0, 1] (scaled by BUMP_M): smooth bumps a few metres across."""
    coarse = rng.random((nrow // 12 + 2, ncol // 12 + 2)).astype(np.float32)
    return np.clip(cv2.resize(coarse, (ncol, nrow), interpolation=cv2.INTER_CUBIC), 0.0, 1.0)
