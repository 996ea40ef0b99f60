"""The built-in lab: a 14 m x 10 m room with a central pillar, furniture, posters and ceiling lights.

Modelled on SSM-Nav Sec. IV-A (Fig. 3): a closed teach route of about 34 m with sharp corners
around the central pillar; the furniture stands between the route and the walls, the working
area inside the loop holds only the pillar. Fixed layout, fixed texture seed: the same lab on
every machine.
"""
from __future__ import annotations

import numpy as np
from dm_control import mjcf

from nav.types import Pose2D
from scenes import props, textures
from scenes.route import Route
from scenes.spec import SceneSpec

SIZE = (14.0, 10.0)
HEIGHT = 3.0
TEXTURE_SEED = 2020  # SSM-Nav's year; any fixed seed gives a fixed lab

# SSM-Nav Fig. 3: a closed loop around the pillar with sharp (90 degree) corners, ~35 m.
LOOP = np.array([[0.0, -3.25], [5.25, -3.25], [5.25, 3.25], [-5.25, 3.25], [-5.25, -3.25]])
# A short open route (bottom edge, then one corner) for quick tests.
SHORT = np.array([[-2.0, -3.25], [5.25, -3.25], [5.25, 0.0]])

VARIANTS = {"default": (LOOP, True), "short": (SHORT, False)}

REGIONS = {
    "south": (-7.0, -5.0, 7.0, -2.0),
    "east": (3.0, -2.0, 7.0, 2.0),
    "north": (-7.0, 2.0, 7.0, 5.0),
    "west": (-7.0, -2.0, -3.0, 2.0),
    "centre": (-3.0, -2.0, 3.0, 2.0),
}


def build(variant: str = "default", offscreen: tuple[int, int] = (640, 480)) -> SceneSpec:
    """Build the lab MJCF; `variant` picks the teach route ("default" loop or "short" open route)."""
    points, closed = VARIANTS[variant]
    root = mjcf.RootElement(model=f"lab_{variant}")
    props.configure_visual(root, offscreen)
    b = props.Builder(root, np.random.default_rng(TEXTURE_SEED))
    sx, sy = SIZE[0] / 2, SIZE[1] / 2

    floor = textures.tiles(b.rng, ((0.55, 0.55, 0.58), (0.62, 0.6, 0.55), (0.5, 0.52, 0.5)), n=4)
    walls = [(0.85, 0.88, 0.92), (0.9, 0.86, 0.78), (0.82, 0.9, 0.84), (0.92, 0.84, 0.84)]
    props.room_shell(b, SIZE, HEIGHT, walls, floor, door=(2, -3.0, 1.0))
    _corridor(b, sy)

    for x in (-4.0, 0.0, 4.0):
        for y in (-2.2, 2.2):
            props.ceiling_light(b, (x, y), HEIGHT, intensity=0.6)

    # the central pillar, concrete, with a poster on each face
    pillar = b.material(textures.concrete(b.rng), repeat=(1, 1))
    b.box((0, 0, HEIGHT / 2), (0.4, 0.4, HEIGHT / 2), pillar, region="pillar")
    for yaw, (px, py) in ((0.0, (0.405, 0)), (np.pi / 2, (0, 0.405)), (np.pi, (-0.405, 0)), (-np.pi / 2, (0, -0.405))):
        props.poster(b, (px, py, 1.1), yaw, (0.7, 0.5))

    # posters along the walls: landmarks, each one different, low enough (centre 1.2 m) for a
    # camera 0.55 m above the floor to see them from 1-2 m away
    for x in (-6.0, -4.5, -1.5, 1.5, 4.5, 6.0):
        props.poster(b, (x, -sy + 0.006, 1.2), np.pi / 2, (1.1, 0.8))
        if abs(x + 3.0) > 1.2:  # the doorway is at x = -3 on the north wall
            props.poster(b, (x, sy - 0.006, 1.2), -np.pi / 2, (1.1, 0.8))
    for y in (-4.0, -2.5, 0.0, 2.5, 4.0):
        props.poster(b, (sx - 0.006, y, 1.2), np.pi, (1.0, 0.75))
        props.poster(b, (-sx + 0.006, y, 1.2), 0.0, (1.0, 0.75))

    # furniture against the walls (outside the loop) ...
    for x in (-3.5, 0.5, 3.0):
        props.shelf(b, (x, -sy + 0.2), np.pi / 2, width=1.2)
    for x in (-0.5, 2.5, 5.0):
        props.cabinet(b, (x, sy - 0.23), -np.pi / 2, width=1.0, height=1.1)
    props.shelf(b, (sx - 0.2, 1.4), np.pi, width=1.0, height=2.0)
    props.cabinet(b, (sx - 0.23, -1.5), np.pi, width=1.2, height=0.9)
    props.shelf(b, (-sx + 0.2, -1.3), 0.0, width=1.2)
    props.crate(b, (-sx + 0.4, 1.5), 0.6, 0.2)
    props.crate(b, (sx - 0.4, -4.2), 0.5, 0.5)
    props.cabinet(b, (-sx + 0.5, -sy + 0.5), np.pi / 4, width=0.8, height=1.3)
    props.shelf(b, (sx - 0.45, sy - 0.45), -3 * np.pi / 4, width=0.9, height=1.6)
    props.table(b, (-sx + 0.6, sy - 0.7), (0.8, 1.2))
    props.table(b, (-sx + 0.65, 0.2), (0.8, 1.6))
    props.table(b, (-1.5, -sy + 0.35), (1.2, 0.6), yaw=0.05)
    props.cabinet(b, (-5.0, sy - 0.23), -np.pi / 2, width=0.9, height=1.2)
    props.crate(b, (1.75, -sy + 0.5), 0.7, 0.3)
    props.crate(b, (1.0, sy - 0.5), 0.5, -0.2)
    # ... and none inside it but the pillar: the paper's working area is clear (Figs. 7-8), and a
    # kidnapped or badly started robot, which has no obstacle sensing, must be able to cross it

    route = Route(points, closed)
    start = Pose2D(float(points[0, 0]), float(points[0, 1]), route.heading_at(0.0))
    return SceneSpec("lab", variant, root, route, start, dict(REGIONS), offscreen, footprints=[(-0.4, -0.4, 0.4, 0.4)])


def _corridor(b: props.Builder, sy: float) -> None:
    """A lit corridor behind the north doorway: later 'dark' scenes keep only this light."""
    mat = b.material(textures.panelled_wall(b.rng, (0.8, 0.8, 0.75)), repeat=(2, 1))
    y0 = sy + 0.2
    b.box((-3.0, y0 + 1.6, HEIGHT / 2), (2.5, 0.1, HEIGHT / 2), mat, region="corridor")
    for x in (-5.5, -0.5):
        b.box((x, y0 + 0.75, HEIGHT / 2), (0.1, 0.75, HEIGHT / 2), mat, region="corridor")
    b.box((-3.0, y0 + 0.75, HEIGHT + 0.1), (2.6, 0.85, 0.1), mat, region="corridor", contact=False)
    b.root.worldbody.add("light", name="corridor_light", pos=[-3.0, y0 + 0.8, HEIGHT - 0.2], dir=[0, -0.3, -1],
                         type="spot", cutoff=90, exponent=0, castshadow=False, diffuse=[0.6, 0.6, 0.55], attenuation=[0.5, 0.2, 0.0])
