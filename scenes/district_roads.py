"""The district's road network and routes: a lattice of straight roads, one crossing in every place
cell, and the routes (walks on the lattice with rounded corners) that are the scene's variants.

World frame: x east, y north, metres. The grid has 8 x 5 cells of 30 m (DSL Sec. III), 240 m x
150 m centred on the origin. Road x = const. runs through every column of cells and y = const.
through every row, a few metres off the cell centres (so the crossings are not all alike). Like
NCLT's sessions, the routes use the same roads in other orders and directions: two snakes and a
perimeter loop to train on, two "combs" (closed, ~1.2 km) to test on. No route crosses or re-uses
its own road, so projecting a pose onto a route (RouteProgress) is never ambiguous.
"""
from __future__ import annotations

import math

import numpy as np

from nav.cells import CELL_M, CellGrid
from scenes.route import Route

GRID = CellGrid(origin=(-120.0, -75.0), shape=(8, 5), size=CELL_M)  # DSL Sec. III: 30 m x 30 m cells
"""The place cells: 8 columns x 5 rows = 40 cells, 240 m x 150 m."""
_X_OFFSETS = (2.0, -3.0, 4.0, -1.0, 3.0, -4.0, 1.0, -2.0)  # road offsets from the cell centres (m)
_Y_OFFSETS = (-3.0, 2.0, -2.0, 3.0, -1.0)
ROAD_X = tuple(GRID.origin[0] + (i + 0.5) * GRID.size + d for i, d in enumerate(_X_OFFSETS))
"""x (m) of the north-south roads, one per column of cells."""
ROAD_Y = tuple(GRID.origin[1] + (j + 0.5) * GRID.size + d for j, d in enumerate(_Y_OFFSETS))
"""y (m) of the east-west roads, one per row of cells."""
CORNER_RADIUS = 4.0
"""Radius (m) of the arcs that round a route's turns: pure pursuit follows them without cutting in."""
ARC_STEP_RAD = math.radians(7.5)  # a vertex every 7.5 deg of an arc (0.5 m at the corner radius)

# Routes as the lattice nodes (column i, row j) where they turn; a closed route returns to its first.
_WALKS: dict[str, tuple[tuple[tuple[int, int], ...], bool]] = {
    # row snake: every east-west road, turning at the district's west and east edges
    "train-1": (((0, 0), (7, 0), (7, 1), (0, 1), (0, 2), (7, 2), (7, 3), (0, 3), (0, 4), (7, 4)), False),
    # column snake: every north-south road
    "train-2": (((0, 0), (0, 4), (1, 4), (1, 0), (2, 0), (2, 4), (3, 4), (3, 0), (4, 0), (4, 4), (5, 4), (5, 0),
                 (6, 0), (6, 4), (7, 4), (7, 0)), False),
    # the perimeter, anticlockwise
    "train-3": (((0, 0), (7, 0), (7, 4), (0, 4)), True),
    # east along the south road, then north-south teeth westward, home down the west road
    "test-1": (((0, 0), (7, 0), (7, 4), (6, 4), (6, 1), (5, 1), (5, 4), (4, 4), (4, 1), (3, 1), (3, 4), (2, 4),
                (2, 1), (1, 1), (1, 4), (0, 4)), True),
    # west along the north road, then teeth eastward, home up the east road
    "test-2": (((7, 4), (0, 4), (0, 0), (1, 0), (1, 3), (2, 3), (2, 0), (3, 0), (3, 3), (4, 3), (4, 0), (5, 0),
                (5, 3), (6, 3), (6, 0), (7, 0)), True),
}
TRAINING = ("train-1", "train-2", "train-3")
TESTING = ("test-1", "test-2")
DEFAULT = "train-3"  # the shortest training loop (~650 m)


def node(i: int, j: int) -> np.ndarray:
    """World (x, y) m of the crossing of road column i and road row j."""
    return np.array([ROAD_X[i], ROAD_Y[j]])


def road_segments() -> list[tuple[np.ndarray, np.ndarray]]:
    """Every road of the lattice as a centre line (start, end), m: east-west first."""
    ew = [(node(0, j), node(len(ROAD_X) - 1, j)) for j in range(len(ROAD_Y))]
    ns = [(node(i, 0), node(i, len(ROAD_Y) - 1)) for i in range(len(ROAD_X))]
    return ew + ns


def route(name: str) -> Route:
    """The route `name` (one of TRAINING + TESTING) with its corners rounded."""
    corners, closed = _WALKS[name]
    for a, b in zip(corners, corners[1:] + ((corners[0],) if closed else ())):
        if a[0] != b[0] and a[1] != b[1]:  # pragma: no cover - a mistake in _WALKS
            raise ValueError(f"route {name!r}: {a} -> {b} is not along one road")
    return Route(round_corners(np.array([node(*c) for c in corners]), closed, CORNER_RADIUS), closed)


def all_routes() -> dict[str, Route]:
    """Every route of the district by variant name (what added objects must keep clear of)."""
    return {n: route(n) for n in TRAINING + TESTING}


def round_corners(corners: np.ndarray, closed: bool, radius: float) -> np.ndarray:
    """A polyline through `corners` (K, 2) whose turns are circular arcs of `radius` m, tangent to
    both legs. An open polyline keeps its end points; a closed one starts halfway along its first
    leg (so the start pose faces along a straight)."""
    c = np.asarray(corners, float)
    if closed:
        n = len(c)
        turns = [_arc(c[(k - 1) % n], c[k % n], c[(k + 1) % n], radius) for k in range(1, n + 1)]
        start = (c[0] + c[1]) / 2
        return np.vstack([start[None]] + turns)
    turns = [_arc(c[k - 1], c[k], c[k + 1], radius) for k in range(1, len(c) - 1)]
    return np.vstack([c[:1]] + turns + [c[-1:]])


def _arc(a: np.ndarray, b: np.ndarray, c: np.ndarray, radius: float) -> np.ndarray:
    """Points of the arc that rounds the corner b between legs a -> b and b -> c."""
    u, w = (b - a) / np.linalg.norm(b - a), (c - b) / np.linalg.norm(c - b)
    turn = math.atan2(u[0] * w[1] - u[1] * w[0], float(u @ w))  # signed, left positive
    if abs(turn) < 1e-6:
        return b[None]
    t = radius * math.tan(abs(turn) / 2)
    if t > 0.5 * min(np.linalg.norm(b - a), np.linalg.norm(c - b)):
        raise ValueError(f"corner at {b} is too close to the next one for a {radius} m arc")
    side = math.copysign(1.0, turn)
    p1 = b - u * t
    centre = p1 + side * radius * np.array([-u[1], u[0]])
    a0 = math.atan2(p1[1] - centre[1], p1[0] - centre[0])
    n = max(2, int(math.ceil(abs(turn) / ARC_STEP_RAD)) + 1)
    ang = a0 + np.linspace(0.0, turn, n)
    return centre + radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)
