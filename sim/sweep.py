"""Sweeps: many scenarios from one file, run in parallel, one JSON line per finished trial.

A sweep file varies any scenario field by its key path (`nav.vpr.N`, `repeat_conditions[0].level`):

    [sweep]
    scenario = "lab_bright.toml"   # the base scenario, relative to this file (optional)
    seeds = [0, 1]                  # every point once per seed (or `seeds = 2` for 0, 1)
    [base]                          # overrides of the base scenario (optional)
    repeat.laps = 1
    [grid]                          # every combination of these values
    "nav.vpr.N" = [1, 5, 10]
    [random]                        # `draws` seeded draws, each combined with every grid point
    draws = 4
    seed = 0
    [random.params]
    "nav.pf.odom_noise" = { uniform = [0.02, 0.1] }   # also loguniform, randint (inclusive), choice

A trial's id is a hash of its resolved configuration (every field, the seed included) and of the
shipped feature weights' sha256, so a sweep rerun after retraining is another sweep (the code's
version is not in it: after changing the simulator or a navigator, give the sweep a new --out). The results
live in `<out>/results.jsonl`: a header line naming the sweep (a hash of its trial ids), then one
record per finished trial, appended and fsynced as each finishes; artifacts go to
`<out>/trials/<trial_id>/`. A rerun skips the trials already recorded, so a killed sweep resumes and
loses or duplicates nothing; a trial that raises is recorded as failed and the others go on.
Records are the same whichever backend ran them, except for their `timing`.
"""
from __future__ import annotations

import copy
import fcntl
import functools
import hashlib
import itertools
import json
import multiprocessing
import os
import re
import socket
import sys
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Callable
from typing import Any

import numpy as np

from nav.atomic import atomic_write
from nav.errors import ConfigError, TnrError

FORMAT = 1
"""Version of the results file layout (header key `tnr_sweep`)."""

TrialFn = Callable[[dict, str], dict]
"""(resolved scenario as plain data, trial folder) -> metrics; an optional "timing" entry is kept apart."""

WORKER_ENV = {"OMP_NUM_THREADS": "1", "LP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""One thread each for OpenMP (torch), llvmpipe and BLAS, so parallel trials do not fight for cores."""


class ResultsError(TnrError):
    """A results file is corrupt, belongs to another sweep, or another process is writing it."""


class WorkerError(TnrError):
    """A worker process died (killed, out of memory), or a Ray task failed outside its trial."""


@dataclass(frozen=True)
class Trial:
    trial_id: str
    config: dict[str, Any]
    """The resolved scenario, every field, as plain data (`sim.scenario.scenario_to_dict`)."""
    params: dict[str, Any]
    """The values this trial's point sets, by key path (the swept fields only)."""


@dataclass(frozen=True)
class Sweep:
    source: str
    trials: tuple[Trial, ...]
    duplicates: int = 0
    """Points that resolved to a trial already in the sweep (run once)."""

    @property
    def sweep_id(self) -> str:
        """A hash of the sweep's set of trial ids: the same trials make the same sweep."""
        return _hash("\n".join(sorted(t.trial_id for t in self.trials)))


@dataclass
class SweepResult:
    results_path: Path
    records: dict[str, dict] = field(default_factory=dict)
    """The latest record of every finished trial, by trial id, in sweep order."""
    resumed: int = 0
    """Trials found finished in the results file and not run again."""

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.records.values() if r["status"] == "failed"]


# ---------------------------------------------------------------------------------------------
# the sweep file
# ---------------------------------------------------------------------------------------------

_DISTRIBUTIONS = ("uniform", "loguniform", "randint", "choice")


def load_sweep(path: str | Path) -> Sweep:
    """Read and expand a sweep TOML file; every trial's scenario is validated before anything runs."""
    from sim.scenario import read_toml

    path = Path(path)
    return sweep_from_dict(read_toml(path), source=str(path), base_dir=path.parent)


def sweep_from_dict(data: dict[str, Any], source: str = "<sweep>", base_dir: Path = Path(".")) -> Sweep:
    """Expand a parsed sweep file into its trials: grid points x random draws x seeds."""
    from sim.scenario import read_toml, scenario_from_dict, scenario_to_dict

    def fail(key: str, message: str) -> ConfigError:
        return ConfigError(f"{source}: {key}: {message}")

    _only(data, ("sweep", "base", "grid", "random"), "", fail)
    head = _table(data, "sweep", fail)
    _only(head, ("scenario", "seeds"), "sweep.", fail)
    base: dict[str, Any] = {}
    if "scenario" in head:
        if not isinstance(head["scenario"], str):
            raise fail("sweep.scenario", "expected the path of a scenario file (a string)")
        base = read_toml(base_dir / head["scenario"])
    base = _merge(base, _table(data, "base", fail))
    grid = _leaves(_table(data, "grid", fail), lambda v: isinstance(v, list))
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise fail(f"grid.{key!r}", "expected a non-empty array of values")
    random = _table(data, "random", fail)
    _only(random, ("draws", "seed", "params"), "random.", fail)
    params = _leaves(_table(random, "params", lambda k, m: fail(f"random.{k}", m)),
                     lambda v: isinstance(v, dict) and len(v) == 1 and next(iter(v)) in _DISTRIBUTIONS)
    draws = _int(random.get("draws", 1 if params else 0), "random.draws", 0, fail)
    if params and draws < 1:
        raise fail("random.draws", "expected an integer >= 1 with random.params")
    rng = np.random.default_rng(_int(random.get("seed", 0), "random.seed", 0, fail))
    drawn = [{k: _draw(rng, spec, f"random.params.{k!r}", fail) for k, spec in params.items()} for _ in range(draws)]
    if both := sorted(set(grid) & set(params)):
        raise fail(f"grid.{both[0]!r}", "is also in random.params: vary a field in one of them")
    seeds = head.get("seeds")
    if seeds is not None:
        if isinstance(seeds, int) and not isinstance(seeds, bool) and seeds >= 1:
            seeds = list(range(seeds))
        elif not (isinstance(seeds, list) and seeds and all(isinstance(s, int) and not isinstance(s, bool) for s in seeds)):
            raise fail("sweep.seeds", f"expected a count >= 1 or a non-empty array of integers, got {seeds!r}")
        if "seed" in grid or "seed" in params:
            raise fail("sweep.seeds", "seed is also varied in grid or random.params: vary it in one place")

    trials: dict[str, Trial] = {}
    points = [dict(zip(grid, values)) for values in itertools.product(*grid.values())]
    for point, draw, seed in itertools.product(points, drawn or [{}], seeds or [None]):
        values = {**point, **draw, **({} if seed is None else {"seed": seed})}
        scenario = copy.deepcopy(base)
        for key, value in values.items():
            set_path(scenario, key, value, lambda m, k=key: fail(k, m))
        where = f"{source}: trial {_point(values)}" if values else source
        config = scenario_to_dict(scenario_from_dict(scenario, where))
        tid = trial_id(config)
        trials.setdefault(tid, Trial(tid, config, values))
    n_points = len(points) * max(1, len(drawn)) * len(seeds or [None])
    return Sweep(source, tuple(trials.values()), duplicates=n_points - len(trials))


def trial_id(config: dict[str, Any]) -> str:
    """The hash of a resolved scenario (plain data, every field, the seed included) and of the
    shipped feature weights it runs with: results made with other weights are another trial."""
    return _hash(json.dumps(config, sort_keys=True, separators=(",", ":")) + "\nweights " + _weights_sha256())


@functools.cache
def _weights_sha256() -> str:
    from models.features import read_manifest

    return str(read_manifest().get("sha256", "unknown"))


def set_path(data: dict[str, Any], key: str, value: Any, fail: Callable[[str], Exception]) -> None:
    """Set `data[...]` at a key path like `nav.vpr.N` or `repeat_conditions[0].level`, creating tables."""
    parts: list[str | int] = []
    for name, index in re.findall(r"([^.\[\]]+)|\[(\d+)\]", key):
        parts.append(int(index) if index else name)
    if not parts or "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in parts).lstrip(".") != key:
        raise fail("is not a key path like nav.vpr.N or repeat_conditions[0].level")
    node: Any = data
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        if isinstance(part, int):
            if not isinstance(node, list) or part >= len(node):
                raise fail(f"the base scenario has no item [{part}] there: add it in [base] or the scenario file")
            if last:
                node[part] = copy.deepcopy(value)
            node = node[part]
        else:
            if not isinstance(node, dict):
                raise fail(f"{part!r} is inside a value that is not a table")
            if last:
                node[part] = copy.deepcopy(value)
            else:
                node = node.setdefault(part, [] if isinstance(parts[i + 1], int) else {})


def _hash(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _point(values: dict[str, Any]) -> str:
    return "{" + ", ".join(f"{k} = {json.dumps(v)}" for k, v in values.items()) + "}"


def _only(table: dict, keys: tuple[str, ...], prefix: str, fail) -> None:
    for key in table:
        if key not in keys:
            raise fail(f"{prefix}{key}", f"unknown key; expected {', '.join(keys)}")


def _table(data: dict, key: str, fail) -> dict:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise fail(key, f"expected a table, got {value!r}")
    return value


def _int(value: Any, key: str, minimum: int, fail) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise fail(key, f"expected an integer >= {minimum}, got {value!r}")
    return value


def _leaves(table: dict, is_leaf: Callable[[Any], bool], prefix: str = "") -> dict[str, Any]:
    """Flatten nested tables (`nav.vpr.N = [...]` unquoted) into key paths; leaves stop the descent."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        path = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict) and not is_leaf(value):
            out.update(_leaves(value, is_leaf, path))
        else:
            out[path] = value
    return out


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in over.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def _draw(rng: np.random.Generator, spec: Any, key: str, fail) -> Any:
    if not (isinstance(spec, dict) and len(spec) == 1 and next(iter(spec)) in _DISTRIBUTIONS):
        raise fail(key, f"expected one distribution, {{ {' | '.join(_DISTRIBUTIONS)} = [...] }}, got {spec!r}")
    kind, args = next(iter(spec.items()))
    if kind == "choice":
        if not isinstance(args, list) or not args:
            raise fail(key, "choice needs a non-empty array of values")
        return copy.deepcopy(args[int(rng.integers(len(args)))])
    if not (isinstance(args, list) and len(args) == 2 and all(isinstance(a, (int, float)) and not isinstance(a, bool)
                                                              for a in args) and args[0] <= args[1]):
        raise fail(key, f"{kind} needs [low, high] with low <= high, got {args!r}")
    lo, hi = args
    if kind == "uniform":
        return float(rng.uniform(lo, hi))
    if kind == "loguniform":
        if lo <= 0:
            raise fail(key, "loguniform needs low > 0")
        return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    if not (isinstance(lo, int) and isinstance(hi, int)):
        raise fail(key, "randint needs integer bounds")
    return int(rng.integers(lo, hi + 1))


# ---------------------------------------------------------------------------------------------
# one trial, the same in every backend
# ---------------------------------------------------------------------------------------------

def run_trial_record(config: dict[str, Any], trial_dir: str) -> dict[str, Any]:
    """The real trial: teach and repeat the resolved scenario `config`, artifacts into `trial_dir`;
    returns its key metrics and, apart, its timing."""
    from sim.scenario import scenario_from_dict
    from sim.trial import run_trial

    trial = scenario_from_dict(config, source="trial config")
    summary = run_trial(trial, _extractor(trial.camera.width, trial.camera.height), trial_dir, show_progress=False)
    return trial_metrics(summary)


def trial_metrics(summary: dict[str, Any]) -> dict[str, Any]:
    """A run_trial summary as a record's metrics: the config (already in the record) left out, wall
    times and the real-time factor moved under "timing" (they differ from run to run)."""
    metrics = {k: v for k, v in summary.items() if k not in ("config", "scene", "variant", "navigator", "seed")}
    timing = {k: metrics.pop(k) for k in list(metrics) if k.endswith("wall_s") or k == "real_time_factor"}
    return {**metrics, "timing": timing}


@functools.lru_cache(maxsize=4)
def _extractor(width: int, height: int):
    from sim.robot import CameraConfig
    from sim.trial import TrialConfig, default_extractor

    return default_extractor(TrialConfig(camera=CameraConfig(width=width, height=height)))


def init_worker() -> None:
    """Per worker process: one thread for torch, OpenMP, llvmpipe and BLAS; headless EGL."""
    os.environ.update(WORKER_ENV)
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    torch.set_num_threads(1)


def execute_trial(trial_fn: TrialFn, trial: Trial, trial_dir: str) -> dict[str, Any]:
    """Run one trial and return its record; an exception becomes a "failed" record with the error
    (traceback in `trial_dir/traceback.txt`), so the sweep goes on."""
    t0 = time.perf_counter()
    record: dict[str, Any] = {"trial_id": trial.trial_id, "status": "ok", "error": None, "params": trial.params,
                              "config": trial.config, "metrics": None}
    timing: dict[str, Any] = {}
    try:
        out = dict(trial_fn(copy.deepcopy(trial.config), trial_dir))
        timing = out.pop("timing", {}) or {}
        record["metrics"] = json.loads(json.dumps(out, default=_plain))
    except Exception as exc:  # a failing trial is a result, not the end of the sweep
        record.update(status="failed", error=f"{type(exc).__name__}: {exc}", metrics=None)
        try:
            Path(trial_dir).mkdir(parents=True, exist_ok=True)
            (Path(trial_dir) / "traceback.txt").write_text(traceback.format_exc())
        except OSError:
            pass
    record["timing"] = {**json.loads(json.dumps(timing, default=_plain)), "wall_s": time.perf_counter() - t0}
    return record


def _ray_execute(trial_fn: TrialFn, trial: Trial, trial_dir: str) -> dict[str, Any]:
    init_worker()
    return execute_trial(trial_fn, trial, trial_dir)


def _plain(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (Path, tuple)):
        return str(obj) if isinstance(obj, Path) else list(obj)
    raise TypeError(f"metric of type {type(obj).__name__} is not JSON-able")


# ---------------------------------------------------------------------------------------------
# the results file
# ---------------------------------------------------------------------------------------------

def read_results(path: str | Path, sweep: Sweep | None = None) -> tuple[dict[str, Any], dict[str, dict]]:
    """The header and the latest record of every trial in a results file. A malformed line, a
    file of another sweep (when `sweep` is given) or a trial recorded as finished twice is a
    ResultsError naming the file and line; nothing is dropped silently."""
    path = Path(path)
    raw = path.read_bytes()
    lines = raw.split(b"\n")
    if lines[-1]:
        raise ResultsError(f"{path}:{len(lines)}: the last line is incomplete (its write was cut off): "
                           f"remove that line to resume, or move the file away to start over")
    lines = lines[:-1]
    try:
        header = json.loads(lines[0]) if lines else None
    except (json.JSONDecodeError, UnicodeDecodeError):
        header = None
    if not isinstance(header, dict) or header.get("tnr_sweep") != FORMAT or "sweep_id" not in header:
        raise ResultsError(f"{path}:1: not a tnr sweep results file (no header line): move it away or choose another --out")
    if sweep is not None and header["sweep_id"] != sweep.sweep_id:
        raise ResultsError(f"{path} belongs to another sweep ({header.get('source')}, {header.get('trials')} trials, "
                           f"id {header['sweep_id']}; this one is {sweep.source}, {len(sweep.trials)} trials, "
                           f"id {sweep.sweep_id}): choose another --out, or move that results folder away")
    known = {t.trial_id for t in sweep.trials} if sweep is not None else None
    records: dict[str, dict] = {}
    for n, line in enumerate(lines[1:], start=2):
        try:
            rec = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ResultsError(f"{path}:{n}: corrupt line ({exc}): fix or remove it to resume; nothing was changed") from None
        if not (isinstance(rec, dict) and isinstance(rec.get("trial_id"), str) and rec.get("status") in ("ok", "failed")):
            raise ResultsError(f"{path}:{n}: not a trial record (needs trial_id and status): fix or remove it to resume")
        if known is not None and rec["trial_id"] not in known:
            raise ResultsError(f"{path}:{n}: trial {rec['trial_id']} is not in this sweep: the file was edited or mixed")
        earlier = records.get(rec["trial_id"])
        if earlier is not None and earlier["status"] == "ok":
            raise ResultsError(f"{path}:{n}: trial {rec['trial_id']} is recorded as finished twice: remove one of them")
        records[rec["trial_id"]] = rec
    return header, records


class _ResultsFile:
    """The one writer of `<out>/results.jsonl`: a lock against a second sweep in the same folder,
    the header once, then each record appended with one write and an fsync."""

    def __init__(self, out: Path, sweep: Sweep):
        self.path = out / "results.jsonl"
        self.sweep = sweep
        out.mkdir(parents=True, exist_ok=True)
        self._lock = open(out / ".sweep.lock", "w")
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._lock.close()
            raise ResultsError(f"another sweep is running in {out}: wait for it, or choose another --out") from None
        self._fd: int | None = None

    def existing(self) -> dict[str, dict]:
        return read_results(self.path, self.sweep)[1] if self.path.exists() else {}

    def open(self) -> None:
        if not self.path.exists():
            header = {"tnr_sweep": FORMAT, "sweep_id": self.sweep.sweep_id, "source": self.sweep.source,
                      "trials": len(self.sweep.trials), "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
            atomic_write(self.path, lambda f: f.write((json.dumps(header) + "\n").encode()))
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)

    def append(self, record: dict) -> None:
        data = memoryview((json.dumps(record, sort_keys=True) + "\n").encode())
        while data:
            data = data[os.write(self._fd, data):]
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        try:  # no stale lock file left behind (the lock itself is the flock, released by close)
            os.unlink(self._lock.name)
        except OSError:
            pass
        self._lock.close()


# ---------------------------------------------------------------------------------------------
# running
# ---------------------------------------------------------------------------------------------

def run_sweep(sweep: Sweep, out_dir: str | Path, backend: str = "local", workers: int | None = None,
              address: str | None = None, trial_fn: TrialFn = run_trial_record, show_progress: bool = True,
              retry_failed: bool = False) -> SweepResult:
    """Run the sweep's unfinished trials in parallel ("local": spawned processes; "ray": Ray tasks on
    a local instance, or on the cluster at `address`), appending each record as it finishes."""
    if backend not in ("local", "ray"):
        raise ConfigError(f"backend {backend!r} is unknown: choose local or ray")
    if address is not None and backend != "ray":
        raise ConfigError("an address is for the ray backend: add --backend ray")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ConfigError(f"workers = {workers!r}: expected an integer >= 1")
    if backend == "ray" and address not in (None, "auto"):
        _check_reachable(address)
    out = Path(out_dir).resolve()
    # Ray first: a cluster that cannot be reached fails before the results folder is made
    ray_runner = _RayRunner(workers, address) if backend == "ray" else None
    try:
        results = _ResultsFile(out, sweep)
    except BaseException:
        if ray_runner is not None:
            ray_runner.close()
        raise
    try:
        done = results.existing()
        todo = [t for t in sweep.trials if t.trial_id not in done or (retry_failed and done[t.trial_id]["status"] == "failed")]
        result = SweepResult(results.path, resumed=len(done) - sum(t.trial_id in done for t in todo))
        if not todo:
            if ray_runner is not None:
                ray_runner.close()
            result.records = {t.trial_id: done[t.trial_id] for t in sweep.trials}
            return result
        runner = ray_runner or _LocalRunner(workers or min(len(todo), os.cpu_count() or 1))
        try:
            results.open()
            with _Progress(sweep, done, todo, show_progress) as progress:
                def finished(record: dict) -> None:
                    results.append(record)
                    done[record["trial_id"]] = record
                    progress.update(record)

                runner.run(todo, trial_fn, lambda t: str(out / "trials" / t.trial_id), finished)
        finally:
            runner.close()
        result.records = {t.trial_id: done[t.trial_id] for t in sweep.trials if t.trial_id in done}
        return result
    finally:
        results.close()


class _LocalRunner:
    def __init__(self, workers: int):
        self.workers = workers

    def run(self, todo: list[Trial], trial_fn: TrialFn, trial_dir: Callable[[Trial], str],
            finished: Callable[[dict], None]) -> None:
        pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"), initializer=init_worker)
        try:
            pending = {pool.submit(execute_trial, trial_fn, t, trial_dir(t)) for t in todo}
            while pending:
                ready, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in ready:
                    finished(future.result())
        except BrokenProcessPool:
            raise WorkerError("a worker process died (killed, or out of memory) while running trials: the finished "
                              "trials are recorded; rerun the sweep to resume, with fewer --workers if memory ran out") from None
        finally:
            pool.shutdown(wait=False, cancel_futures=True)

    def close(self) -> None:
        pass


class _RayRunner:
    def __init__(self, workers: int | None, address: str | None):
        try:
            import ray
        except ImportError:
            raise ConfigError("the ray backend needs Ray: pip install ray") from None
        self.ray = ray
        self.started = False
        env = {**WORKER_ENV, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        if ray.is_initialized():
            return
        kwargs: dict[str, Any] = dict(include_dashboard=False, log_to_driver=False, logging_level="ERROR",
                                      runtime_env={"env_vars": env})
        if address is None:
            kwargs["num_cpus"] = workers or os.cpu_count() or 1
            # a local instance's workers import what this process imports, as spawned processes do
            extra = [p for p in sys.path if p and os.path.isdir(p) and not p.startswith((sys.prefix, sys.base_prefix))]
            env["PYTHONPATH"] = os.pathsep.join(extra + [p for p in [os.environ.get("PYTHONPATH")] if p])
        else:
            kwargs["address"] = address
            kwargs.pop("include_dashboard")
        try:
            ray.init(**kwargs)
        except (ConnectionError, RuntimeError, ValueError, TimeoutError) as exc:
            raise ConfigError(f"cannot connect to a Ray cluster at {address or 'a new local instance'}: "
                              f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
        self.started = True

    def run(self, todo: list[Trial], trial_fn: TrialFn, trial_dir: Callable[[Trial], str],
            finished: Callable[[dict], None]) -> None:
        ray = self.ray
        task = ray.remote(num_cpus=1, max_retries=0)(_ray_execute)
        fn = ray.put(trial_fn)
        pending = [task.remote(fn, t, trial_dir(t)) for t in todo]
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                for ref in ready:
                    try:
                        record = ray.get(ref)
                    except ray.exceptions.RayError as exc:
                        raise WorkerError(f"a Ray task failed outside its trial ({_last_line(exc)}): "
                                          f"the finished trials are recorded; rerun the sweep to resume") from None
                    finished(record)
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)

    def close(self) -> None:
        if self.started:
            self.ray.shutdown()


def _last_line(exc: BaseException) -> str:
    """The line of a Ray error that says what went wrong (its first lines name the task and node)."""
    lines = [ln.strip() for ln in re.sub(r"\x1b\[[0-9;]*m", "", str(exc)).splitlines() if ln.strip()]
    return lines[-1] if lines else type(exc).__name__


def _check_reachable(address: str, timeout_s: float = 3.0) -> None:
    """Fail fast, with one line, when nothing listens at a Ray address (ray.init would retry for a minute)."""
    m = re.fullmatch(r"(?:ray://)?\[?([^\]/]+?)\]?:(\d+)", address)
    if m is None:
        raise ConfigError(f"Ray address {address!r} is not HOST:PORT (or ray://HOST:PORT, or auto)")
    try:
        socket.create_connection((m.group(1), int(m.group(2))), timeout=timeout_s).close()
    except OSError as exc:
        raise ConfigError(f"cannot reach a Ray cluster at {address} ({exc.strerror or exc}): start one with "
                          f"`ray start --head`, or check the address") from None


class _Progress:
    """A rich bar: trials done, failed and remaining (finished in earlier runs count as done)."""

    def __init__(self, sweep: Sweep, done: dict[str, dict], todo: list[Trial], enabled: bool):
        self.enabled = enabled
        todo_ids = {t.trial_id for t in todo}
        self.ok = sum(r["status"] == "ok" for k, r in done.items() if k not in todo_ids)
        self.failed = sum(r["status"] == "failed" for k, r in done.items() if k not in todo_ids)
        self.total = len(sweep.trials)

    def __enter__(self) -> "_Progress":
        if self.enabled:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, \
                TimeRemainingColumn

            self.bar = Progress(TextColumn("sweep"), BarColumn(), MofNCompleteColumn(),
                                TextColumn("[green]{task.fields[ok]} done[/] [red]{task.fields[failed]} failed[/] "
                                           "{task.fields[remaining]} remaining"), TimeElapsedColumn(), TimeRemainingColumn())
            self.bar.__enter__()
            self.task = self.bar.add_task("sweep", total=self.total, completed=self.ok + self.failed, **self._fields())
        return self

    def _fields(self) -> dict[str, int]:
        return {"ok": self.ok, "failed": self.failed, "remaining": self.total - self.ok - self.failed}

    def update(self, record: dict) -> None:
        self.ok += record["status"] == "ok"
        self.failed += record["status"] == "failed"
        if self.enabled:
            self.bar.update(self.task, completed=self.ok + self.failed, **self._fields())

    def __exit__(self, *exc) -> None:
        if self.enabled:
            self.bar.__exit__(*exc)
