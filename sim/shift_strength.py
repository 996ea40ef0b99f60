"""`tnr bench shifts`: how strong each appearance shift is -> results/bench/shifts.json.

For a scene, a route and one shift (a tuple of perturbations), views are rendered along the route
with and without it, at the same poses: the shifted view against the unshifted one gives the
mean absolute pixel difference (0-255) and the fraction of pixels that changed by more than 20;
stage-I recall@1 of the shifted views (displaced +-0.15 m sideways and +-3 deg, as a repeat sees
them) against a database of the unshifted views says how much the shift costs the shipped CNN.
Region shifts are measured at the views whose camera lies in a rectangle the shift changed
(`Perturbation.changed_rects`), so "severity" reads as "what the robot sees in a shifted place".
"""
from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import scenes
from nav.types import Pose2D
from sim import perturb
from sim.perturb import Perturbation
from nav.progress import progress_bar
from sim.robot import CameraConfig
from sim.trial import write_json
from sim.world import World

CAMERA = CameraConfig(width=160, height=120, auto_exposure=True)  # the trials' navigation camera
CHANGED_PX = 20  # a pixel "changed" when a channel differs by more than this (0-255)


@dataclass(frozen=True)
class ShiftCase:
    """One row of the table: a named shift of a scene, measured along `variant`'s route every `spacing_m`."""

    name: str
    scene: str
    variant: str
    shift: tuple[Perturbation, ...]
    spacing_m: float = 1.0
    recall_radius_m: float = 1.0
    """A retrieved database view within this arc length (m) of the query's place counts as correct."""


def _in(xy: np.ndarray, rects: list[tuple[float, float, float, float]]) -> bool:
    return any(x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1 for x0, y0, x1, y1 in rects)


def _views(world: World, poses: list[Pose2D]) -> np.ndarray:
    out = []
    for p in poses:
        world.teleport(p)
        out.append(world.render()[0])
    return np.stack(out)


def measure(case: ShiftCase, extractor, seed: int = 0) -> dict[str, Any]:
    """The shift's strength at the route's views (in the changed rectangles, if it names places)."""
    build = lambda: scenes.build(case.scene, case.variant, offscreen=(640, 480))  # noqa: E731
    plain = World(build(), camera=CAMERA)
    route = plain.scene.route
    s = np.arange(0.0, route.length, case.spacing_m)
    poses = [Pose2D(*map(float, route.point_at(si)), route.heading_at(si)) for si in s]
    rng = np.random.default_rng(seed)
    displaced = []
    for p in poses:
        d, a = rng.uniform(-0.15, 0.15), math.radians(rng.uniform(-3.0, 3.0))
        displaced.append(Pose2D(p.x - d * math.sin(p.yaw), p.y + d * math.cos(p.yaw), p.yaw + a))
    db = _views(plain, poses)
    base_q = _views(plain, displaced)
    plain.close()
    shifted = World(build(), camera=CAMERA, perturbations=case.shift)
    rects = perturb.base.changed_rects(shifted)
    names_places = any(getattr(p, "regions", None) or getattr(p, "cells", None) for p in case.shift)
    keep = np.array([_in(np.array([p.x, p.y]), rects) for p in poses]) if names_places else np.ones(len(poses), bool)
    if not keep.any():
        keep[:] = True  # nothing of the route lies in a changed place: measure it all
    idx = np.flatnonzero(keep)
    q = _views(shifted, [displaced[i] for i in idx])
    same = _views(shifted, [poses[i] for i in idx])
    shifted.close()
    diff = np.abs(same.astype(np.int16) - db[idx].astype(np.int16))
    g_db = extractor.batch(list(db))[0]

    def recall(queries: np.ndarray) -> float:
        g = extractor.batch(list(queries))[0]
        top = np.argmax(g @ g_db.T, axis=1)
        err = np.abs(s[top] - s[keep])
        if route.closed:
            err = np.minimum(err, route.length - err)
        return float(np.mean(err <= case.recall_radius_m))

    return {"shift": case.name, "scene": case.scene, "route": case.variant, "views": int(keep.sum()),
            "mean_abs_diff": float(diff.mean()),
            "changed_fraction": float((diff.max(axis=-1) > CHANGED_PX).mean()),
            "recall_at_1": recall(q), "recall_at_1_unshifted": recall(base_q[idx]),
            "changed_rects": len(rects), "only_changed_places": bool(names_places)}


def lab_cases() -> list[ShiftCase]:
    """The lab's shifts of FINDINGS.md's table, on the lab loop every 0.5 m."""
    L, D = perturb.Lighting, perturb.DomainShift
    kinds = ("table", "shelf", "cabinet", "crate")
    cases = {"dark": (L(level="dark"),), "very dark + torch": (L(level="very-dark"),),
             "props moved 1 m": (D(move=1.0, kinds=kinds),), "all props removed": (D(remove_fraction=1.0),),
             "5 boxes added": (D(add=((2.0, -2.2), (-2.5, -2.2), (4.2, 1.0), (-4.2, -1.0), (0.5, 2.2))),),
             "posters swapped": (D(posters="swap"),), "floor snow": (D(floor="snow"),),
             "floor leaves": (D(floor="leaves"),),
             "props moved + removed + posters + leaves": (D(move=1.0, remove_fraction=0.3, posters="new",
                                                           floor="leaves"),)}
    return [ShiftCase(k, "lab", "default", v, spacing_m=0.5, recall_radius_m=0.5) for k, v in cases.items()]


def district_cases() -> list[ShiftCase]:
    """Each kind of the district's outdoor shift (`sim.perturb.CellShift`), alone, on cells 09 and 10
    along route train-1 every 2 m; then the test domain of the DSL experiments as a whole."""
    from sim.dsl_data import TEST_DOMAIN
    from sim.perturb.outdoor import CellShift

    cells = ("cell09", "cell10")
    kinds = {"snow": dict(ground="snow"), "snow, half cover": dict(ground="snow", ground_cover=0.5),
             "fallen leaves": dict(ground="leaves"), "wet ground": dict(ground="wet"),
             "autumn trees": dict(foliage="autumn"), "bare trees": dict(foliage="bare"),
             "trees felled": dict(foliage="removed"), "hedges removed": dict(hedges="removed"),
             "cars removed": dict(cars_removed=1.0), "3 cars added": dict(cars_added=3),
             "2 construction sites": dict(construction=2), "dusk 0.8": dict(dusk=0.8)}
    cases = [ShiftCase(k, "district", "train-1", (CellShift(cells=cells, **kw),), spacing_m=2.0, recall_radius_m=2.0)
             for k, kw in kinds.items()]
    cases.append(ShiftCase("DSL test domain (9 cells)", "district", "test-1", TEST_DOMAIN, spacing_m=2.0,
                           recall_radius_m=2.0))
    return cases


CASES = {"lab": lab_cases, "district": district_cases}
"""Case lists by scene name (`tnr bench shifts --scene NAME`)."""


def main(argv: list[str] | None = None) -> int:
    from models.features import load_default

    p = argparse.ArgumentParser(prog="tnr bench shifts", description=__doc__.splitlines()[0])
    p.add_argument("--scene", choices=sorted(CASES) + ["all"], default="all")
    p.add_argument("--out", type=Path, default=Path("results/bench/shifts.json"))
    args = p.parse_args(argv)
    extractor = load_default(image_size=(CAMERA.width, CAMERA.height))
    cases = [c for name, make in CASES.items() if args.scene in (name, "all") for c in make()]
    rows, t0 = [], time.perf_counter()
    with progress_bar() as bar:
        task = bar.add_task("shift strength", total=len(cases))
        for c in cases:
            rows.append(measure(c, extractor))
            bar.advance(task)
    write_json(args.out, {"rows": rows, "camera": [CAMERA.width, CAMERA.height], "changed_px": CHANGED_PX,
                          "extractor": extractor.identity, "wall_s": time.perf_counter() - t0})
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"shift strength -> {args.out}")
    for col in ("scene", "shift", "views", "mean |diff|", f"px > {CHANGED_PX}", "recall@1", "unshifted"):
        t.add_column(col, justify="right" if col not in ("scene", "shift") else "left")
    for r in rows:
        t.add_row(r["scene"], r["shift"], str(r["views"]), f"{r['mean_abs_diff']:.1f}",
                  f"{100 * r['changed_fraction']:.0f} %", f"{r['recall_at_1']:.3f}", f"{r['recall_at_1_unshifted']:.3f}")
    Console().print(t)
    return 0
