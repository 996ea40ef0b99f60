"""A long indoor corridor: the feature-sparse and repetitive stretches of TUM-VI's corridor sequences.

A 32 m x 2.4 m corridor, 2.7 m high, with ceiling lamps every 4 m and an open teach route along its
centre line. Two variants:
- "plain": painted walls with low-contrast mottling only, a plain floor, no posters: ORB finds few
  corners (the feature-sparse case);
- "repetitive": identical door bays every 3 m on both walls (the same door, frame and sign texture)
  over a tiled floor: plenty of corners, but every bay looks like the next (the repetitive case).
Fixed layout and texture seed.
"""
from __future__ import annotations

import numpy as np
from dm_control import mjcf

from nav.types import Pose2D
from scenes import props, textures
from scenes.route import Route
from scenes.spec import SceneSpec

LENGTH, WIDTH, HEIGHT = 32.0, 2.4, 2.7
TEXTURE_SEED = 2016  # any fixed seed gives a fixed corridor
BAY_M = 3.0
"""Spacing of the repetitive variant's door bays (m)."""
VARIANTS = ("default", "plain", "repetitive")
""""default" is "plain"."""
ROUTE = np.array([[-14.5, 0.0], [14.5, 0.0]])


def _door(rng: np.random.Generator) -> np.ndarray:
    """A door leaf with its frame, a handle and a room sign: one texture reused for every bay."""
    img = np.full((256, 128, 3), 150, np.float32) * (0.9 + 0.1 * rng.random((256, 128, 1)))
    img[:, :8] = img[:, -8:] = img[:8] = 60.0  # frame
    img[60:90, 40:88] = 235.0  # sign
    img[70:80, 48:80] = 40.0
    img[140:150, 96:116] = 30.0  # handle
    return np.clip(img, 0, 255).astype(np.uint8)


def build(variant: str = "plain", offscreen: tuple[int, int] = (640, 480)) -> SceneSpec:
    """Build the corridor MJCF; `variant` is "plain" (feature-sparse) or "repetitive" (door bays)."""
    variant = "plain" if variant == "default" else variant
    root = mjcf.RootElement(model=f"corridor_{variant}")
    props.configure_visual(root, offscreen)
    b = props.Builder(root, np.random.default_rng(TEXTURE_SEED))
    sx, sy = LENGTH / 2, WIDTH / 2
    if variant == "plain":
        floor = textures.plaster(b.rng, (0.55, 0.55, 0.52))
        wall = textures.plaster(b.rng, (0.88, 0.88, 0.85))
    else:
        floor = textures.tiles(b.rng, ((0.55, 0.55, 0.58), (0.5, 0.52, 0.5)), n=4)
        wall = textures.panelled_wall(b.rng, (0.85, 0.86, 0.8))
    root.worldbody.add("geom", name="floor", type="plane", size=[sx + 3, sy + 3, 0.1],
                       material=b.material(floor, repeat=(1.0, 1.0), uniform=True), friction=[1.0, 0.005, 0.0001])
    t = 0.1
    wall_mat = b.material(wall, repeat=(LENGTH / 2.0, 1.0))
    end_mat = b.material(wall, repeat=(1.0, 1.0))
    ceiling = b.material(textures.plaster(b.rng, (0.92, 0.92, 0.9)), repeat=(16, 1))
    b.box((0, 0, HEIGHT + t), (sx + t, sy + t, t), ceiling, region="ceiling", contact=False)
    for side in (-1, 1):
        b.box((0, side * (sy + t), HEIGHT / 2), (sx + t, t, HEIGHT / 2), wall_mat, region=f"wall{side:+d}")
        b.box((side * (sx + t), 0, HEIGHT / 2), (t, sy + t, HEIGHT / 2), end_mat, region=f"end{side:+d}")
    for x in np.arange(-sx + 2.0, sx, 4.0):
        props.ceiling_light(b, (float(x), 0.0), HEIGHT, intensity=0.55)
    if variant == "repetitive":
        door = b.material(_door(b.rng))
        for x in np.arange(-sx + BAY_M / 2, sx, BAY_M):
            for side in (-1, 1):  # the door's box: thin along y, its face towards the corridor
                b.box((float(x), side * (sy - 0.01), 1.05), (0.5, 0.012, 1.05), door, yaw=0.0, region="door",
                      contact=False)
    route = Route(ROUTE, closed=False)
    start = Pose2D(float(ROUTE[0, 0]), float(ROUTE[0, 1]), route.heading_at(0.0))
    regions = {"corridor": (-sx, -sy, sx, sy)}
    return SceneSpec("corridor", variant, root, route, start, regions, offscreen)
