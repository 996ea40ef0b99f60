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


def _stacked(sessions: list[Session], cache: Path) -> tuple[np.ndarray, np.ndarray, list[dict[str, Any]]]:
    """Every session's frames and base poses stacked, recorded (or loaded) one at a time so that
    only one recording besides the stack is in memory (the classifier's 12 training drives are
    ~5.5 GB of 320 x 240 frames), and their descriptions."""
    seqs = []
    for s in sessions:  # first pass: record what is missing, learn the sizes
        q = record_session(s, cache)
        seqs.append((len(q), q.rgb.shape[1:]))
        del q
    shapes = {shape for _, shape in seqs}
    if len(shapes) != 1:
        raise ValueError(f"sessions recorded with different cameras {sorted(shapes)}: record them with one")
    images = np.empty((sum(n for n, _ in seqs), *shapes.pop()), np.uint8)
    poses, described, k = [], [], 0
    for s in sessions:
        q = record_session(s, cache)
        images[k:k + len(q)] = q.rgb
        k += len(q)
        poses.append(q.base_pose)
        described += _describe([q], [s])
        del q
    return images, np.concatenate(poses), described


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
        try:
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
        except ValueError:
            kind = f"comma-separated {type(default[0]).__name__}s" if isinstance(default, tuple) \
                else type(default).__name__
            p.error(f"--{f.name.replace('_', '-')} {v!r}: give {kind} like the default {default!r}")
    return cls(**kw), ns.cache


def train_deepvo(rest: list[str]) -> int:
    """`tnr train deepvo [--steps N] [--max-minutes M] ...`: record, train, write weights + manifest."""
    from models import train_deepvo as td

    args, cache = _args_from_cli(td.Args, rest, "tnr train deepvo")
    t0 = time.perf_counter()
    tr, ho, drift = deepvo_sessions()
    train_seqs, held_seqs, drift_seqs = _record(tr, cache), _record(ho, cache), _record(drift, cache)
    record_s = time.perf_counter() - t0
    q = train_seqs[0]
    def describe(sessions: list[Session]) -> list[tuple]:
        return [(s.route, s.config.speed or s.config.pursuit.speed, s.config.pursuit.speed_variation,
                 round(s.config.pursuit.speed_phase, 3), s.offset_m, "reverse" if s.reverse else "forward")
                for s in sessions]

    command = " ".join(["tnr train deepvo"] + [shlex.quote(a) for a in rest])
    args = dataclasses.replace(
        args, workspace=SCENE, image_size=(q.intrinsics.width, q.intrinsics.height), rate_hz=q.rate_hz,
        command=command,
        data=f"{SCENE}, sim.dsl_data.SESSION camera and rate; training (route, m/s, speed drift, drift phase rad, "
             f"offset m, direction): {describe(tr)}; held out: {describe(ho)}, first "
             f"{ho[0].config.max_frames} frames (recorded in {record_s:.0f} s)")
    figures = td.train(args, [(s.rgb, s.base_pose) for s in train_seqs], [(s.rgb, s.base_pose) for s in held_seqs],
                       {"speed_drift": [(s.rgb, s.base_pose) for s in drift_seqs]})
    print({k: figures[k] for k in ("held_out",) if k in figures})
    return 0


def train_place_classifier(rest: list[str]) -> int:
    """`tnr train place-classifier [--steps N] ...`: record, train, write weights + manifest."""
    import scenes
    from models import train_place_classifier as tp

    args, cache = _args_from_cli(tp.Args, rest, "tnr train place-classifier")
    t0 = time.perf_counter()
    tr, ho = place_classifier_sessions()
    train_x, train_p, train_d = _stacked(tr, cache)
    held_x, held_p, held_d = _stacked(ho, cache)
    record_s = time.perf_counter() - t0
    grid = scenes.build(SCENE).cells
    figures = tp.train(args, train_x, train_p, held_x, held_p,
                       grid, SCENE, command=" ".join(["tnr train place-classifier"] + [shlex.quote(a) for a in rest]),
                       data={"train": train_d, "held_out": held_d, "record_s": record_s})
    print({k: figures[k] for k in ("held_out",) if k in figures})
    return 0
