"""`tnr train deepvo` and `tnr train place-classifier`: the DSL diagnoser's networks, trained on the
district's training sessions (training domain only) and scored on held-out training-domain drives.

The sessions are recorded by `sim.dsl_data` (cached under --cache, so the second network and a
rerun reuse them); models/ receives arrays only (frames and ground-truth base poses).
"""
from __future__ import annotations

import argparse
import dataclasses
import shlex
import time
from pathlib import Path
from typing import Any

import numpy as np

from sim.dsl_data import SCENE, Session, deepvo_sessions, place_classifier_sessions, record_session
from sim.recorder import Sequence

CACHE = Path("results/dsl/recordings")


def _record(sessions: list[Session], cache: Path) -> list[Sequence]:
    return [record_session(s, cache) for s in sessions]


def _describe(seqs: list[Sequence], sessions: list[Session]) -> list[dict[str, Any]]:
    return [{"route": s.route, "offset_m": s.offset_m, "seed": s.config.seed, "frames": len(q),
             "metres": float(np.sum(np.linalg.norm(np.diff(q.base_pose[:, :2], axis=0), axis=1))),
             "rate_hz": q.rate_hz, "camera": [q.intrinsics.width, q.intrinsics.height], "digest": s.digest()}
            for q, s in zip(seqs, sessions)]


def _args_from_cli(cls, rest: list[str], prog: str) -> tuple[Any, Path]:
    """The Args dataclass `cls` with --field value overrides (ints, floats, bools, tuples as 'a,b')."""
    p = argparse.ArgumentParser(prog=prog)
    p.add_argument("--cache", type=Path, default=CACHE, help="where the recorded sessions are kept")
    for f in dataclasses.fields(cls):
        p.add_argument(f"--{f.name.replace('_', '-')}", default=None, help=f"default {f.default!r}")
    ns = p.parse_args(rest)
    kw = {}
    for f in dataclasses.fields(cls):
        v = getattr(ns, f.name)
        if v is None:
            continue
        default = f.default
        if isinstance(default, bool):
            kw[f.name] = v.lower() in ("1", "true", "yes")
        elif isinstance(default, tuple):
            kw[f.name] = tuple(type(default[0])(x) for x in v.split(","))
        elif isinstance(default, (int, float)):
            kw[f.name] = type(default)(v)
        elif isinstance(default, Path) or f.name == "out":
            kw[f.name] = None if v.lower() == "none" else Path(v)
        else:
            kw[f.name] = v
    return cls(**kw), ns.cache


def train_deepvo(rest: list[str]) -> int:
    """`tnr train deepvo [--steps N] [--max-minutes M] ...`: record, train, write weights + manifest."""
    from models import train_deepvo as td

    args, cache = _args_from_cli(td.Args, rest, "tnr train deepvo")
    t0 = time.perf_counter()
    tr, ho = deepvo_sessions()
    train_seqs, held_seqs = _record(tr, cache), _record(ho, cache)
    record_s = time.perf_counter() - t0
    q = train_seqs[0]
    describe = lambda ss: [(s.route, s.config.speed, s.offset_m, "reverse" if s.reverse else "forward")  # noqa: E731
                           for s in ss]
    args = dataclasses.replace(args, workspace=SCENE, image_size=(q.intrinsics.width, q.intrinsics.height),
                               rate_hz=q.rate_hz, command=" ".join(["tnr train deepvo"] + [shlex.quote(a) for a in rest]),
                               data=f"{SCENE}, sim.dsl_data.SESSION camera and rate; training (route, m/s, offset m, "
                                    f"direction): {describe(tr)}; held out: {describe(ho)}, first "
                                    f"{ho[0].config.max_frames} frames (recorded in {record_s:.0f} s)")
    figures = td.train(args, [(s.rgb, s.base_pose) for s in train_seqs], [(s.rgb, s.base_pose) for s in held_seqs])
    print({k: figures[k] for k in ("held_out",) if k in figures})
    return 0


def train_place_classifier(rest: list[str]) -> int:
    """`tnr train place-classifier [--steps N] ...`: record, train, write weights + manifest."""
    import scenes
    from models import train_place_classifier as tp

    args, cache = _args_from_cli(tp.Args, rest, "tnr train place-classifier")
    t0 = time.perf_counter()
    tr, ho = place_classifier_sessions()
    train_seqs, held_seqs = _record(tr, cache), _record(ho, cache)
    record_s = time.perf_counter() - t0
    grid = scenes.build(SCENE).cells
    figures = tp.train(args, np.concatenate([s.rgb for s in train_seqs]), np.concatenate([s.base_pose for s in train_seqs]),
                       np.concatenate([s.rgb for s in held_seqs]), np.concatenate([s.base_pose for s in held_seqs]),
                       grid, SCENE, command=" ".join(["tnr train place-classifier"] + [shlex.quote(a) for a in rest]),
                       data={"train": _describe(train_seqs, tr), "held_out": _describe(held_seqs, ho),
                             "record_s": record_s})
    print({k: figures[k] for k in ("held_out",) if k in figures})
    return 0
