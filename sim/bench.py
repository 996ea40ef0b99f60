"""`tnr bench speed`: the speed benchmark of ../shared/BENCHMARKS.md -> results/bench/speed.json.

One run on the lab scene: the bare cost of a control period (physics + one render), the whole
SSM-Nav closed-loop step, the navigator's decision latency by stage, the real-time factor over a
full repeat lap, peak RSS and the teach map's size. All figures are measured in this run.
"""
from __future__ import annotations

import argparse
import resource
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from nav.types import Command
from sim.closed_loop import RepeatConfig
from sim.trial import TrialConfig, default_extractor, make_world, run_repeat, run_teach, write_json


def bare_ms_per_step(config: TrialConfig, steps: int = 100) -> float:
    """Median wall ms of one control period of physics plus one render, nothing else."""
    world = make_world(config)
    dt = 1.0 / config.repeat.control_hz
    world.apply(Command(0.2, 0.1))
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        world.observe()
        world.advance(dt)
        times.append((time.perf_counter() - t0) * 1e3)
    world.close()
    return float(np.median(times))


def render_ms(config: TrialConfig, n: int = 50) -> float:
    world = make_world(config)
    t0 = time.perf_counter()
    for _ in range(n):
        world.render()
    ms = (time.perf_counter() - t0) / n * 1e3
    world.close()
    return ms


def dsl_speed(steps: int = 3000, frames: int = 50) -> dict:
    """The DSL diagnoser's costs: `diagnoser_ms_per_step` (the observer's EKF and both diagnoses as
    `tnr experiment dsl` runs them; `diagnoser_paper_config_ms_per_step` with the paper's defaults;
    the networks' outputs replayed, median over a synthetic `steps`-step drive of 0.15 m steps
    through a 30 m grid, a wrong cell every 40th step), and the shipped networks' `deepvo_ms` and
    `vpc_ms` per frame at each network's camera size (DeepVO 160 x 120, the classifier 320 x 240;
    medians over `frames` frames; None with the reason when the
    weights are missing)."""
    from nav.cells import CellGrid
    from nav.dsl import DSLConfig, DSLObserver
    from nav.types import Frame, Odometry
    from sim.dsl_experiments import DSLExperimentConfig

    grid = CellGrid((-120.0, -75.0), (8, 5))
    rng = np.random.default_rng(0)
    yaw = np.cumsum(rng.normal(0.0, 0.03, steps))
    xy = np.cumsum(0.15 * np.column_stack([np.cos(yaw), np.sin(yaw)]), axis=0)  # stays inside the grid
    cells = np.clip(grid.cell_of(xy), 0, grid.n_cells - 1)
    cells[::40] = (cells[::40] + 3) % grid.n_cells
    table = np.array([grid.centre(c) for c in range(grid.n_cells)])
    k = {"i": 0}
    image = np.zeros((120, 160, 3), np.uint8)
    def per_step(config: DSLConfig) -> list[float]:
        obs = DSLObserver(lambda f: np.array([0.15, 0.0, 0.01]), lambda f: (int(cells[k["i"]]), None), table, grid,
                          np.array([xy[0, 0], xy[0, 1], yaw[0]]), config)
        times = []
        for i in range(steps):
            k["i"] = i
            f = Frame(0.5 * i, image, None, Odometry(0.15 * i, 0.0, 0.15, 0.0))
            t0 = time.perf_counter()
            obs.observe(f)
            obs.telemetry()
            times.append((time.perf_counter() - t0) * 1e3)
        return times

    times = per_step(DSLExperimentConfig().dsl)  # the experiments' diagnosis: cell gate, 200 m windows
    paper = per_step(DSLConfig())
    out: dict = {"diagnoser_ms_per_step": float(np.median(times)), "diagnoser_ms_p99": float(np.percentile(times, 99)),
                 "diagnoser_paper_config_ms_per_step": float(np.median(paper))}
    try:
        from models import deepvo, place_classifier

        nets = {"deepvo_ms": deepvo.load_default(), "vpc_ms": place_classifier.load_default()}
    except Exception as exc:  # the weights are made by `tnr train deepvo | place-classifier`
        return {**out, "deepvo_ms": None, "vpc_ms": None, "networks_missing": str(exc)}
    for name, net in nets.items():  # each at its own camera size
        w, h = net.image_size
        t = []
        for f in rng.integers(0, 255, (frames, h, w, 3), dtype=np.uint8):
            t0 = time.perf_counter()
            net(f)
            t.append((time.perf_counter() - t0) * 1e3)
        out[name] = float(np.median(t[1:]))
    return out


def speed(out: Path, show_progress: bool = True) -> dict:
    config = TrialConfig(repeat=RepeatConfig(laps=1))
    extractor = default_extractor(config)
    bare = bare_ms_per_step(config)
    rend = render_ms(config)
    teach = run_teach(config, extractor, show_progress)
    map_path = out.parent / "bench_teach_map.npz"
    teach.teach_map.save(map_path)
    log, summary, wall, world = run_repeat(config, extractor, teach.teach_map, show_progress)
    world.close()
    bear_log, bear_summary, _, bear_world = run_repeat(replace(config, navigator="bearnav"), extractor,
                                                       teach.teach_map, show_progress)
    bear_world.close()
    lat = [d["latency_ms"] for d in log.telemetry if "latency_ms" in d]
    latency = {k: float(np.median([d[k] for d in lat])) for k in lat[0]}
    latency = {"render": rend, **latency}
    repeat_ms = float(np.median(log.step_ms))
    result = {
        "scene": config.scene,
        "resolution": [config.camera.width, config.camera.height],
        "control_hz": config.repeat.control_hz,
        "bare_ms_per_step": bare,
        "repeat_ms_per_step": repeat_ms,
        "bearnav_ms_per_step": float(np.median(bear_log.step_ms)),
        "bearnav_decision_ms": float(np.median([d["latency_ms"]["total"] for d in bear_log.telemetry])),
        "bearnav_lap_max_lateral_error_m": bear_summary["laps"][0]["max_lateral_error_m"],
        "overhead_ratio": repeat_ms / bare,
        "real_time_factor": float(log.t[-1] + 1.0 / config.repeat.control_hz) / wall,
        "bearnav_over_ssm_step_ratio": float(np.median(bear_log.step_ms)) / repeat_ms,
        "latency_ms": latency,
        "decision_hz_capacity": 1e3 / latency["total"],
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "teach_map_mb": map_path.stat().st_size / 1e6,
        "teach_map_in_memory_mb": teach.teach_map.nbytes / 1e6,
        "route_length_m": summary.get("laps") and float(teach.teach_map.route_length),
        "lap_max_lateral_error_m": summary["laps"][0]["max_lateral_error_m"],
        "lap_completion": summary["laps"][0]["completion"],
        "extractor": extractor.identity,
        **dsl_speed(),
    }
    write_json(out, result)
    return result


def main(argv: list[str] | None = None) -> int:
    argv = list(argv or [])
    if argv[:1] == ["shifts"]:
        from sim import shift_strength

        return shift_strength.main(argv[1:])
    p = argparse.ArgumentParser(prog="tnr bench", description=__doc__.splitlines()[0])
    p.add_argument("which", choices=["speed", "shifts"])
    p.add_argument("--out", type=Path, default=Path("results/bench/speed.json"))
    args = p.parse_args(argv)
    from nav.atomic import check_out_file

    r = speed(check_out_file(args.out))
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"speed benchmark -> {args.out}")
    t.add_column("measure")
    t.add_column("value", justify="right")
    t.add_column("target", justify="right")
    targets = {"real_time_factor": ">= 30 (issue: >= 10)", "overhead_ratio": "<= 3", "peak_rss_mb": "<= 1024",
               "teach_map_mb": "<= 20"}
    targets["diagnoser_ms_per_step"] = "<= 2"
    for k in ("bare_ms_per_step", "repeat_ms_per_step", "bearnav_ms_per_step", "overhead_ratio", "real_time_factor", "peak_rss_mb",
              "teach_map_mb", "diagnoser_ms_per_step", "deepvo_ms", "vpc_ms"):
        t.add_row(k, "-" if r.get(k) is None else f"{r[k]:.2f}", targets.get(k, ""))
    for k, v in r["latency_ms"].items():
        t.add_row(f"latency {k} (ms)", f"{v:.2f}", "<= 15 (decision)" if k == "total" else "")
    Console().print(t)
    return 0
