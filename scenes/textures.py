"""Procedural, seeded textures (PNG bytes) made by the project: no image is downloaded.

Each function takes a `numpy.random.Generator` and returns an RGB uint8 image; `png` encodes it
for `dm_control.mjcf.Asset`. Same generator state, same pixels.
"""
from __future__ import annotations

import cv2
import numpy as np
from dm_control import mjcf


def png(image: np.ndarray) -> mjcf.Asset:
    """Encode an HxWx3 RGB uint8 image as an in-memory PNG asset for MJCF `file=` attributes."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:  # pragma: no cover - cv2 fails only on invalid arrays, which we never build
        raise RuntimeError("PNG encoding failed")
    return mjcf.Asset(buf.tobytes(), ".png")


def _smooth_noise(rng: np.random.Generator, size: tuple[int, int], scale: int) -> np.ndarray:
    """Value noise in [0, 1]: a coarse random grid upsampled with cubic interpolation."""
    h, w = size
    coarse = rng.random((max(2, h // scale), max(2, w // scale))).astype(np.float32)
    fine = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    return np.clip(fine, 0.0, 1.0)


def _tint(gray: np.ndarray, colour: np.ndarray) -> np.ndarray:
    return np.clip(gray[..., None] * colour[None, None, :], 0, 255).astype(np.uint8)


def plaster(rng: np.random.Generator, colour: tuple[float, float, float], size: int = 256) -> np.ndarray:
    """Painted wall: a base colour with low-contrast mottling and fine grain."""
    base = 0.82 + 0.12 * _smooth_noise(rng, (size, size), 32) + 0.06 * rng.random((size, size))
    return _tint(base.astype(np.float32), np.array(colour) * 255)


def panelled_wall(rng: np.random.Generator, colour: tuple[float, float, float], size: int = 256) -> np.ndarray:
    """A lab wall, one texture tile per 2 m: plaster with vertical panel seams, a dado rail, a
    skirting board and a few marks, so that a camera close to a wall still sees structure."""
    img = plaster(rng, colour, size).astype(np.float32)
    for x in (0, size // 2 + int(rng.integers(-20, 20))):
        img[:, x:x + 3] *= 0.55
    rail = int(size * 0.55)
    img[rail:rail + 6] *= 0.6
    img[size - 18:] = img[size - 18:] * 0.35 + 30
    for _ in range(int(rng.integers(2, 5))):  # sockets, switches, signs
        x, y = int(rng.integers(10, size - 30)), int(rng.integers(rail + 12, size - 30))
        w, h = int(rng.integers(8, 22)), int(rng.integers(8, 16))
        img[y:y + h, x:x + w] = rng.integers(40, 230, size=3)
    return np.clip(img, 0, 255).astype(np.uint8)


def tiles(rng: np.random.Generator, colours: tuple[tuple[float, float, float], ...], n: int = 4,
          size: int = 256) -> np.ndarray:
    """Floor tiles: n x n tiles, each a colour from `colours` with slight variation, dark grout."""
    img = np.zeros((size, size, 3), np.float32)
    step = size // n
    for i in range(n):
        for j in range(n):
            c = np.array(colours[rng.integers(len(colours))]) * (0.9 + 0.2 * rng.random())
            img[i * step:(i + 1) * step, j * step:(j + 1) * step] = c * 255
    img *= (0.9 + 0.1 * _smooth_noise(rng, (size, size), 16))[..., None]
    img[::step, :] *= 0.35
    img[:, ::step] *= 0.35
    return np.clip(img, 0, 255).astype(np.uint8)


def wood(rng: np.random.Generator, colour: tuple[float, float, float], size: int = 256) -> np.ndarray:
    """Wood grain: stretched noise bands along one axis."""
    grain = _smooth_noise(rng, (size // 8, size), 4)
    grain = cv2.resize(grain, (size, size), interpolation=cv2.INTER_LINEAR)
    bands = 0.75 + 0.25 * np.sin(grain * 25.0)
    return _tint(bands.astype(np.float32), np.array(colour) * 255)


def concrete(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Concrete: grey mottling with speckles and a few darker stains."""
    g = 0.55 + 0.2 * _smooth_noise(rng, (size, size), 24) + 0.15 * rng.random((size, size))
    return _tint(g.astype(np.float32), np.array([200.0, 198.0, 192.0]))


def poster(rng: np.random.Generator, width: int = 256, height: int = 192) -> np.ndarray:
    """A distinct poster: a random palette of filled shapes, stripes and a 'text' block.

    Posters are the lab's landmarks: every seed gives a different layout, so a place
    recogniser has something to tell places apart by.
    """
    palette = rng.integers(20, 236, size=(5, 3))
    img = np.empty((height, width, 3), np.uint8)
    img[:] = palette[0]
    for _ in range(int(rng.integers(3, 7))):
        c = tuple(int(v) for v in palette[rng.integers(1, 5)])
        kind = rng.integers(3)
        x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
        if kind == 0:
            cv2.circle(img, (x, y), int(rng.integers(12, 60)), c, -1)
        elif kind == 1:
            x2, y2 = int(rng.integers(0, width)), int(rng.integers(0, height))
            cv2.rectangle(img, (x, y), (x2, y2), c, -1)
        else:
            pts = rng.integers(0, [width, height], size=(3, 2)).astype(np.int32)
            cv2.fillPoly(img, [pts], c)
    # a block of "text": short dark bars in rows
    x0, y0 = int(rng.integers(8, width // 2)), int(rng.integers(height // 2, height - 30))
    for row in range(3):
        x = x0
        while x < min(width - 8, x0 + width // 2):
            w = int(rng.integers(6, 22))
            cv2.rectangle(img, (x, y0 + row * 9), (x + w, y0 + row * 9 + 5), (25, 25, 25), -1)
            x += w + 5
    cv2.rectangle(img, (0, 0), (width - 1, height - 1), (240, 240, 240), 4)
    return img


def books(rng: np.random.Generator, width: int = 256, height: int = 256, rows: int = 4) -> np.ndarray:
    """Shelf front: rows of book spines of random widths and colours."""
    img = np.full((height, width, 3), 60, np.uint8)
    rh = height // rows
    for r in range(rows):
        x = 0
        while x < width:
            w = int(rng.integers(5, 18))
            c = tuple(int(v) for v in rng.integers(30, 230, size=3))
            top = r * rh + int(rng.integers(4, rh // 3))
            cv2.rectangle(img, (x, top), (x + w - 1, (r + 1) * rh - 4), c, -1)
            x += w + 1
        img[(r + 1) * rh - 4:(r + 1) * rh] = 110
    return img


# --- outdoor surfaces and parts (the district) ---------------------------------------------------

FACADE_STYLES = ("punched", "ribbon", "curtain", "brick", "shutters", "cladding")


def facade_bay(rng: np.random.Generator, wall: tuple[float, float, float], glass: tuple[float, float, float],
               style: str, size: tuple[int, int] = (64, 64)) -> np.ndarray:
    """One bay of one floor of a building front (a texture tile, repeated bays x floors on a face):
    "punched" (a window in a plain wall), "ribbon" (a band of glass), "curtain" (a glass wall with
    mullions), "brick" (brick courses round a window), "shutters" (a window between coloured
    shutters) or "cladding" (corrugated sheet, a small high window: sheds, warehouses)."""
    h, w = size
    wall_c, glass_c = np.array(wall) * 255, np.array(glass) * 255
    base = (0.9 + 0.1 * _smooth_noise(rng, (h, w), 16))[..., None]
    img = np.empty((h, w, 3), np.float32)
    img[:] = wall_c
    if style == "brick":
        for r, y in enumerate(range(0, h, 6)):
            img[y:y + 1] *= 0.7
            for x in range((r % 2) * 6, w, 12):
                img[y:y + 6, x:x + 1] *= 0.75
    if style == "cladding":
        img[:, ::4] *= 0.72
        img[:, 1::4] *= 0.86
        img[8:16, w // 3:2 * w // 3] = glass_c
    elif style == "curtain":
        img[:] = glass_c
        img[:, :3] = img[:, -3:] = wall_c
        img[:4] = wall_c
        img[h // 2:h // 2 + 2] = wall_c * 0.8
    elif style == "ribbon":
        img[h // 4:3 * h // 4 + 4] = glass_c
        img[h // 4:3 * h // 4 + 4, ::w // 3] = wall_c * 0.6
    else:  # punched, brick, shutters: one window
        x0, x1, y0, y1 = w // 4, 3 * w // 4, h // 5, 4 * h // 5
        img[y0 - 2:y1 + 2, x0 - 2:x1 + 2] = 235.0
        img[y0:y1, x0:x1] = glass_c
        img[y0:y1, w // 2 - 1:w // 2 + 1] = 220.0
        if style == "shutters":
            shutter = np.array([rng.uniform(0.1, 0.9) for _ in range(3)]) * 255
            img[y0:y1, x0 - 9:x0 - 2] = shutter
            img[y0:y1, x1 + 2:x1 + 9] = shutter
    img[-3:] *= 0.8  # floor line
    return np.clip(img * base, 0, 255).astype(np.uint8)


def grass(rng: np.random.Generator, colour: tuple[float, float, float], size: int = 256) -> np.ndarray:
    """Lawn: `colour` (0..1 RGB) with patchy brightness and fine blades of noise."""
    g = 0.75 + 0.35 * _smooth_noise(rng, (size, size), size // 6) + 0.15 * (rng.random((size, size)) - 0.5)
    return _tint(g.astype(np.float32), np.array(colour) * 255)


def foliage(rng: np.random.Generator, colours: tuple[tuple[float, float, float], ...], size: int = 128,
            blobs: int = 400) -> np.ndarray:
    """A tree canopy: overlapping leaf clusters in `colours` (0..1 RGB) over the darkest of them."""
    pal = np.array(colours) * 255
    img = np.empty((size, size, 3), np.float32)
    img[:] = pal.min(axis=0) * 0.6
    for _ in range(blobs):
        c = pal[rng.integers(len(pal))] * rng.uniform(0.7, 1.15)
        cv2.circle(img, (int(rng.integers(size)), int(rng.integers(size))), int(rng.integers(2, 7)),
                   tuple(float(v) for v in c), -1)
    return np.clip(img, 0, 255).astype(np.uint8)


def twigs(rng: np.random.Generator, size: int = 128) -> np.ndarray:
    """A bare crown in winter: dark branching twigs over a pale grey sky-coloured ground."""
    img = np.full((size, size, 3), (175.0, 178.0, 185.0), np.float32)
    for _ in range(70):
        x, y = float(rng.uniform(0, size)), float(rng.uniform(0, size))
        a = float(rng.uniform(0, 2 * np.pi))
        for _ in range(4):
            x2, y2 = x + 14 * np.cos(a), y + 14 * np.sin(a)
            cv2.line(img, (int(x), int(y)), (int(x2), int(y2)), (70.0, 58.0, 48.0), int(rng.integers(1, 3)))
            x, y, a = x2, y2, a + float(rng.normal(0, 0.6))
    return np.clip(img, 0, 255).astype(np.uint8)


def stripes(colours: tuple[tuple[int, int, int], tuple[int, int, int]], n: int = 4, size: int = 64,
            diagonal: bool = True) -> np.ndarray:
    """Warning stripes: `n` pairs of bands of two RGB colours (0-255), diagonal or vertical."""
    yy, xx = np.mgrid[0:size, 0:size]
    band = ((xx + yy) if diagonal else xx) * n // size % 2
    return np.where(band[..., None] == 0, np.array(colours[0]), np.array(colours[1])).astype(np.uint8)


def _cover_mask(rng: np.random.Generator, shape: tuple[int, int], cover: float, scale: int) -> np.ndarray:
    """A patchy mask (True = covered) over a fraction `cover` (0..1) of an image of `shape`."""
    if cover >= 1.0:
        return np.ones(shape, bool)
    n = _smooth_noise(rng, shape, scale) + 0.15 * rng.random(shape).astype(np.float32)
    return n >= np.quantile(n, 1.0 - cover)


def snow_cover(image: np.ndarray, cover: float, rng: np.random.Generator) -> np.ndarray:
    """`image` (RGB uint8) with a fraction `cover` (0..1) of it under snow: near white with faint
    blue-grey drifts; what lies under a thin edge still shows through a little."""
    h, w = image.shape[:2]
    g = 0.86 + 0.08 * _smooth_noise(rng, (h, w), max(2, h // 24)) + 0.04 * rng.random((h, w))
    snow = g[..., None] * np.array([245.0, 248.0, 255.0])
    mask = _cover_mask(rng, (h, w), cover, max(2, h // 12))
    out = np.where(mask[..., None], 0.92 * snow + 0.08 * image, image)
    return np.clip(out, 0, 255).astype(np.uint8)


def leaf_cover(image: np.ndarray, cover: float, rng: np.random.Generator) -> np.ndarray:
    """`image` (RGB uint8) with a fraction `cover` (0..1) of it under fallen leaves: clusters of
    brown, ochre, rust and faded green, a few pixels each."""
    h, w = image.shape[:2]
    palette = np.array([[150, 85, 30], [190, 120, 40], [120, 60, 25], [95, 110, 40], [170, 140, 60], [140, 45, 25]],
                       np.float32)
    idx = rng.integers(len(palette), size=(h // 3 + 1, w // 3 + 1))
    leaves = palette[idx].repeat(3, axis=0).repeat(3, axis=1)[:h, :w]
    leaves *= (0.7 + 0.4 * rng.random((h, w, 1))).astype(np.float32)
    mask = _cover_mask(rng, (h, w), cover, max(2, h // 16))
    mask &= rng.random((h, w)) < 0.92  # the ground shows between a few leaves
    return np.clip(np.where(mask[..., None], leaves, image), 0, 255).astype(np.uint8)


def wet(image: np.ndarray, wetness: float) -> np.ndarray:
    """`image` (RGB uint8) after rain: darker by up to 45 % and a little bluer at `wetness` 1."""
    k = 1.0 - 0.45 * wetness * np.array([1.0, 0.97, 0.9])
    return np.clip(image.astype(np.float32) * k, 0, 255).astype(np.uint8)
