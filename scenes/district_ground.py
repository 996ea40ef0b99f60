"""The district's ground: one texture per place cell, with its roads, kerbs, markings, pavements,
car parks, pitches and lawns painted in (no decal geoms, so nothing can z-fight with the ground).

A tile covers one 30 m x 30 m cell (DSL Sec. III) at TILE_PX pixels a side (~6 cm a pixel). Image
row 0 is the cell's north edge (y1) and column 0 its west edge (x0): that is how MuJoCo maps a 2-D
texture onto a box's top face (measured with a four-colour test image).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from scenes import textures

TILE_PX = 512
"""Ground texture side (px) for one 30 m cell."""


@dataclass(frozen=True)
class Surface:
    """A road surface: half-width (m) of the carriageway and of the corridor kept free of objects
    (carriageway plus pavement), base colour (RGB 0-255), centre-line dashes, grain."""

    half: float
    corridor: float
    colour: tuple[int, int, int]
    dashes: bool
    grain: float  # amplitude of the speckle noise (0-255)


SURFACES = {
    "asphalt": Surface(3.0, 5.0, (72, 72, 76), True, 18.0),
    "paving": Surface(2.0, 2.5, (168, 160, 150), False, 10.0),
    "gravel": Surface(1.5, 2.0, (160, 136, 104), False, 34.0),
}
"""Road surfaces by name; the route runs on the carriageway's centre line."""
PAVEMENT = (182, 180, 172)  # concrete pavements beside asphalt


@dataclass(frozen=True)
class Patch:
    """A painted area of a tile: `kind` in ("parking", "pitch", "yard", "plaza", "pond") on
    `rect` (x0, y0, x1, y1) m; `along_x` orients parking bays and pitch lines."""

    kind: str
    rect: tuple[float, float, float, float]
    along_x: bool = True


class _Canvas:
    """A float RGB image of one cell with world-metre drawing helpers."""

    def __init__(self, rect: tuple[float, float, float, float], px: int) -> None:
        self.x0, self.y0, self.x1, self.y1 = rect
        self.ppm = px / (self.x1 - self.x0)
        self.img = np.zeros((px, px, 3), np.float32)

    def p(self, x: float, y: float) -> tuple[int, int]:
        return int(round((x - self.x0) * self.ppm)), int(round((self.y1 - y) * self.ppm))

    def rect(self, r, colour, thickness: float = -1.0) -> None:
        t = -1 if thickness < 0 else max(1, int(round(thickness * self.ppm)))
        cv2.rectangle(self.img, self.p(r[0], r[3]), self.p(r[2], r[1]), tuple(float(c) for c in colour), t)

    def line(self, a, c, colour, width: float) -> None:
        cv2.line(self.img, self.p(*a), self.p(*c), tuple(float(v) for v in colour),
                 max(1, int(round(width * self.ppm))))

    def mask(self, r) -> np.ndarray:
        m = np.zeros(self.img.shape[:2], bool)
        (c0, r0), (c1, r1) = self.p(r[0], r[3]), self.p(r[2], r[1])
        m[max(r0, 0):max(r1, 0), max(c0, 0):max(c1, 0)] = True
        return m


def paint_tile(rng: np.random.Generator, rect: tuple[float, float, float, float], road_x: float, road_y: float,
               surface: str, grass: tuple[float, float, float], patches: tuple[Patch, ...] = (),
               zebra: bool = False, px: int = TILE_PX) -> np.ndarray:
    """The ground of one cell `rect` (x0, y0, x1, y1) m: lawn of colour `grass` (0..1 RGB), the
    crossing of the roads x = road_x and y = road_y in `surface`, pavements beside asphalt,
    painted `patches`, and zebra crossings on the four arms if `zebra`. RGB uint8, px x px."""
    s = SURFACES[surface]
    cv = _Canvas(rect, px)
    cv.img[:] = textures.grass(rng, grass, px).astype(np.float32)
    x0, y0, x1, y1 = rect
    arms_x = (road_x - s.half, y0 - 1, road_x + s.half, y1 + 1)  # the north-south road
    arms_y = (x0 - 1, road_y - s.half, x1 + 1, road_y + s.half)
    if surface == "asphalt":
        for r in ((road_x - s.corridor, y0 - 1, road_x + s.corridor, y1 + 1),
                  (x0 - 1, road_y - s.corridor, x1 + 1, road_y + s.corridor)):
            cv.rect(r, PAVEMENT)
    for p in patches:
        _patch(cv, p, rng)
    for r in (arms_x, arms_y):
        cv.rect(r, s.colour)
    if surface == "paving":
        step = 0.5
        for r in (arms_x, arms_y):
            m = cv.mask(r)
            yy, xx = np.mgrid[0:px, 0:px]
            joints = ((xx % max(1, int(step * cv.ppm))) == 0) | ((yy % max(1, int(step * cv.ppm))) == 0)
            cv.img[m & joints] *= 0.8
    if surface == "asphalt":
        kerb = (205, 205, 200)
        for sx in (-1, 1):
            cv.line((road_x + sx * s.half, y0 - 1), (road_x + sx * s.half, y1 + 1), kerb, 0.25)
            cv.line((x0 - 1, road_y + sx * s.half), (x1 + 1, road_y + sx * s.half), kerb, 0.25)
        cv.rect((road_x - s.half, road_y - s.half, road_x + s.half, road_y + s.half), s.colour)  # crossing: no kerb
        white = (235, 235, 230)
        for along in np.arange(-30.0, 30.0, 6.0):  # dashes 3 m on, 3 m off, clear of the crossing
            for a, c in (((road_x, road_y + along), (road_x, road_y + along + 3.0)),
                         ((road_x + along, road_y), (road_x + along + 3.0, road_y))):
                if min(abs(a[0] - road_x) + abs(a[1] - road_y), abs(c[0] - road_x) + abs(c[1] - road_y)) > s.half + 1.0:
                    cv.line(a, c, white, 0.15)
        if zebra:
            for k in range(-2, 3):
                off = k * 1.0
                for sgn in (-1, 1):
                    d = sgn * (s.half + 1.5)
                    cv.rect((road_x + off - 0.25, road_y + d - 1.2, road_x + off + 0.25, road_y + d + 1.2), white)
                    cv.rect((road_x + d - 1.2, road_y + off - 0.25, road_x + d + 1.2, road_y + off + 0.25), white)
    grain = (rng.random((px, px)).astype(np.float32) - 0.5) * s.grain
    road = cv.mask(arms_x) | cv.mask(arms_y)
    cv.img[road] += grain[road][:, None]
    return np.clip(cv.img, 0, 255).astype(np.uint8)


def _patch(cv: _Canvas, p: Patch, rng: np.random.Generator) -> None:
    x0, y0, x1, y1 = p.rect
    if p.kind == "parking":
        cv.rect(p.rect, (64, 64, 68))
        step = 2.6  # bay width (m)
        if p.along_x:
            for x in np.arange(x0, x1 + 0.01, step):
                cv.line((x, y0), (x, y0 + 5.0), (230, 230, 225), 0.12)
                cv.line((x, y1 - 5.0), (x, y1), (230, 230, 225), 0.12)
        else:
            for y in np.arange(y0, y1 + 0.01, step):
                cv.line((x0, y), (x0 + 5.0, y), (230, 230, 225), 0.12)
                cv.line((x1 - 5.0, y), (x1, y), (230, 230, 225), 0.12)
    elif p.kind == "pitch":
        cv.rect(p.rect, (60, 140, 55))
        cv.img[cv.mask(p.rect)] *= 1.0 + 0.06 * (rng.random() - 0.5)
        w = (240, 240, 240)
        cv.rect((x0 + 1, y0 + 1, x1 - 1, y1 - 1), w, 0.12)
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        if p.along_x:
            cv.line((cx, y0 + 1), (cx, y1 - 1), w, 0.12)
        else:
            cv.line((x0 + 1, cy), (x1 - 1, cy), w, 0.12)
        cv2.circle(cv.img, cv.p(cx, cy), int(2.5 * cv.ppm), tuple(float(v) for v in w), max(1, int(0.12 * cv.ppm)))
    elif p.kind == "yard":
        cv.rect(p.rect, (150, 148, 140))
        m = cv.mask(p.rect)
        cv.img[m] *= (0.9 + 0.2 * rng.random(int(m.sum())))[:, None].astype(np.float32)
    elif p.kind == "plaza":
        c = np.array([rng.uniform(150, 210), rng.uniform(120, 180), rng.uniform(110, 160)])
        cv.rect(p.rect, c)
        m = cv.mask(p.rect)
        yy, xx = np.mgrid[0:cv.img.shape[0], 0:cv.img.shape[1]]
        k = max(2, int(1.0 * cv.ppm))
        chequer = ((xx // k + yy // k) % 2 == 0)
        cv.img[m & chequer] *= 0.85
    elif p.kind == "pond":
        cx, cy = cv.p((x0 + x1) / 2, (y0 + y1) / 2)
        axes = (int((x1 - x0) / 2 * cv.ppm), int((y1 - y0) / 2 * cv.ppm))
        cv2.ellipse(cv.img, (cx, cy), axes, 0, 0, 360, (60, 95, 130), -1)
        cv2.ellipse(cv.img, (cx, cy), axes, 0, 0, 360, (120, 110, 90), max(1, int(0.3 * cv.ppm)))
    else:
        raise ValueError(f"unknown patch kind {p.kind!r}: use parking, pitch, yard, plaza or pond")
