"""The DSL diagnoser's data: the district's sessions (training and test drives, NCLT-style), the
test domain's shifted cells, and the recordings cached on disk.

A session is one drive of a district route by the teleoperator, recorded by `sim.recorder` with
the camera and frame rate the networks were built for (`SESSION`). Training sessions are in the
training domain; test sessions drive the test routes through the test domain, in which the cells
of `TEST_DOMAIN` are shifted (snow, leaves, rain, autumn and bare trees, cars, construction,
dusk; severities mixed). Which cells are shifted is configuration, known to the simulator and the
metrics only (`true_shifted_cells`), never to the networks or nav/.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from nav.cells import CellGrid
from nav.types import Pose2D
from scenes.route import Route
from sim.perturb import Perturbation
from sim.perturb.base import changed_rects
from sim.perturb.outdoor import CellShift
from sim.recorder import RecordConfig, Sequence, make_world, record
from sim.robot import CameraConfig
from sim.teleop import PursuitConfig

SCENE = "district"
TRAIN_ROUTES = ("train-1", "train-2", "train-3")
TEST_ROUTES = ("test-1", "test-2")

SESSION = RecordConfig(
    rate_hz=4.0, camera=CameraConfig(width=320, height=240, fovy_deg=45.0),
    pursuit=PursuitConfig(lookahead=1.5, speed=1.0, omega_max=0.8, min_speed=0.1), control_hz=20.0,
    timeout_s=3600.0)
"""How a test session is recorded: 4 frames a second at 1 m/s cruise (a frame every ~0.25 m, the
rate DeepVO was trained at), the 320 x 240 navigation camera with a 45 deg vertical field of view
(the place classifier's training camera; DeepVO gets each frame area-resized to its 160 x 120),
raw renders (no auto exposure: dusk stays dark), pure pursuit with a 1.5 m look-ahead. NCLT's
Segway ran at ~1-1.5 m/s."""
DEEPVO_SESSION = replace(SESSION, camera=CameraConfig(width=160, height=120, fovy_deg=45.0))
"""DeepVO's training sessions: as SESSION, at 160 x 120."""

TEST_DOMAIN: tuple[CellShift, ...] = (
    CellShift(cells=("cell09", "cell10"), ground="snow", seed=11),
    CellShift(cells=("cell13",), ground="leaves", foliage="autumn", seed=12),
    CellShift(cells=("cell19", "cell27"), construction=2, cars_added=3, seed=13),
    CellShift(cells=("cell22",), dusk=0.8, seed=14),
    CellShift(cells=("cell30",), foliage="removed", hedges="removed", cars_removed=1.0, seed=15),
    CellShift(cells=("cell34",), ground="wet", ground_cover=0.8, cars_moved=0.5, seed=16),
    CellShift(cells=("cell04",), ground="snow", ground_cover=0.5, foliage="bare", seed=17),
)
"""The test domain: 9 of the district's 40 cells (22.5 %), every one visited by both test routes,
shifted by one perturbation each group: snow (full, and half with bare trees), fallen leaves with
autumn trees, construction sites with parked cars, dusk, trees and hedges and cars removed, a wet
ground with cars moved. Severities are mixed on purpose: not every shift need age every network."""


@dataclass(frozen=True)
class Session:
    """One drive to record: route (a district variant), the shifts in force, the recorder's config."""

    route: str
    shifts: tuple[Perturbation, ...] = ()
    config: RecordConfig = field(default_factory=lambda: SESSION)
    offset_m: float = 0.0
    """Drive parallel to the route, this far to its left (m; negative: right): another day's drive."""
    reverse: bool = False
    """Drive the route backwards (from its end to its start)."""

    def digest(self) -> str:
        """Identity of the recording (the scene as built, route, shifts, recorder config, offset):
        its cache file's name, so an edited district is never served from an old recording."""
        from sim.scenario import to_data

        data = {"scene": scene_digest(self.route), "route": self.route, "config": to_data(self.config),
                "offset_m": self.offset_m, "reverse": self.reverse,
                "shifts": [to_data(p) for p in self.shifts]}
        return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:12]


@lru_cache(maxsize=None)
def scene_digest(variant: str) -> str:
    """sha256 (12 hex) of the district variant's MJCF and assets as built."""
    import scenes

    spec = scenes.build(SCENE, variant)
    h = hashlib.sha256(spec.mjcf.to_xml_string().encode())
    for name, data in sorted(spec.mjcf.get_assets().items()):
        h.update(name.encode())
        h.update(data)
    return h.hexdigest()[:12]


def record_session(session: Session, cache: Path | None = None, show_progress: bool = True) -> Sequence:
    """The session's recording: loaded from `cache`/<route>-<digest>.npz when it is there, else
    driven, recorded and (with a cache) saved atomically."""
    path = None if cache is None else Path(cache) / f"{session.route}-{session.digest()}.npz"
    if path is not None and path.is_file():
        return Sequence.load(path)
    world = make_world(SCENE, session.route, session.config, session.shifts)
    route = world.scene.route
    if session.reverse:
        route = Route(route.points[::-1], route.closed)
    if session.offset_m:
        route = route.offset(session.offset_m)
    if route is not world.scene.route:
        start = route.point_at(0.0)
        world.reset(Pose2D(float(start[0]), float(start[1]), route.heading_at(0.0)))
    try:
        seq = record(world, session.config, show_progress=show_progress, route=route)
    finally:
        world.close()
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        seq.save(path)
    return seq


DEEPVO_TRAINING = (("train-1", 0.0), ("train-1", math.pi), ("train-2", 0.0), ("train-2", math.pi))
"""DeepVO's training sessions: (route, phase of the speed drift, rad), each at a 1.0 m/s cruise that
drifts by +-30 % over every 40 m of route (`DEEPVO_SPEED`). The two drives of a route are in
opposite phase, so at every place of the district one drive is fast where the other is slow: the
step length can only be read from the images, never from where the robot is. The shipped network
(`tnr train deepvo`, 3000 steps, 20 min): held-out t_rel 4.66 % against the prior's 20.54 % (and
2.86 % against 19.78 % on the same held-out drive with a drifting speed). Rejected before
(manifest "rejected_runs"): train-1 at 1.0 m/s and train-2 at 1.2 (each route at one speed, so
the road told the speed; held-out t_rel 9.9 % against the prior's 24.6 %, and the network's step
lengths were the training mean, 9 % too long on the 1.0 m/s held-out drive); adding train-3 at
0.8 m/s (17.6 %); each route at both 1.0 and 1.2 m/s (16.6 % in 1400 steps, 10.9 % in 3000)."""
DEEPVO_SPEED = replace(SESSION.pursuit, speed_variation=0.3, speed_wavelength_m=40.0)
"""The teleoperator of DeepVO's training drives: SESSION's pure pursuit with a drifting cruise."""
DEEPVO_HELD_OUT = Session("train-3", (), replace(DEEPVO_SESSION, seed=2, max_frames=1200), offset_m=0.75,
                          reverse=True)
"""DeepVO's held-out training-domain drive: train-3's loop backwards, 0.75 m to the side, at
1.0 m/s, its first 1200 frames (~300 m: ~1000 segments of 50 m). The manifest's `held_out`."""
DEEPVO_HELD_OUT_DRIFT = replace(DEEPVO_HELD_OUT, config=replace(
    DEEPVO_HELD_OUT.config, pursuit=replace(DEEPVO_SPEED, speed_phase=math.pi / 2)))
"""The same drive with the training drives' drifting cruise (1.0 m/s +-30 % over 40 m): the
manifest's `held_out_speed_drift`. On the constant-speed drive a network that always answered the
mean training step would lose nothing on translation; here the step length has to be measured."""


def deepvo_sessions() -> tuple[list[Session], list[Session], list[Session]]:
    """(training, held-out, held-out with a drifting speed) sessions of `tnr train deepvo`."""
    return [Session(r, (), replace(DEEPVO_SESSION, pursuit=replace(DEEPVO_SPEED, speed_phase=phase)))
            for r, phase in DEEPVO_TRAINING], [DEEPVO_HELD_OUT], [DEEPVO_HELD_OUT_DRIFT]


PLACE_SESSION = replace(SESSION, rate_hz=2.0)
"""The place classifier's sessions: as SESSION (320 x 240), a frame every ~0.5 m at 1 m/s."""


def place_classifier_sessions() -> tuple[list[Session], list[Session]]:
    """(training, held-out) sessions of `tnr train place-classifier`: every training route in both
    directions, each on its line and 0.7 m to its right (seed 2: the parallax of a lateral move,
    which no crop imitates: one pass only gave held-out top-1 0.72, two 0.93). Both directions,
    because a cell seen one way looks nothing like the same cell seen the other way: trained on
    the forward drives only, the classifier's top-1 on the test routes' unshifted cells was 0.59
    and 0.53 (their north-south legs run against train-2's). Held out: each route in each
    direction 0.7 m to its left, seed 1, a frame every ~2 m."""
    train, held = [], []
    for reverse in (False, True):
        train += [Session(r, (), PLACE_SESSION, reverse=reverse) for r in TRAIN_ROUTES]
        train += [Session(r, (), replace(PLACE_SESSION, seed=2), offset_m=-0.7, reverse=reverse) for r in TRAIN_ROUTES]
        held += [Session(r, (), replace(PLACE_SESSION, seed=1, rate_hz=0.5), offset_m=0.7, reverse=reverse)
                 for r in TRAIN_ROUTES]
    return train, held


def true_shifted_cells(shifts: tuple[Perturbation, ...], grid: CellGrid, route: str = TEST_ROUTES[0]) -> np.ndarray:
    """Per cell (bool, n_cells): whether a shift changed it (from the perturbations' own report,
    `changed_rects`, on a world built with them). Ground truth: the metrics only."""
    world = make_world(SCENE, route, replace(SESSION, camera=CameraConfig(width=32, height=24)), shifts)
    try:
        rects = changed_rects(world)
    finally:
        world.close()
    out = np.zeros(grid.n_cells, bool)
    for r in rects:
        out[grid.cells_in_rect(r)] = True
    return out


def visited_cells(seq: Sequence, grid: CellGrid) -> np.ndarray:
    """Per cell (bool): whether the recorded drive passed through it (ground truth)."""
    cells = grid.cell_of(seq.base_pose[:, :2])
    out = np.zeros(grid.n_cells, bool)
    out[cells[cells >= 0]] = True
    return out
