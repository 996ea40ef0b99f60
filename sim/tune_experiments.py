"""The tuning agent's experiments (Mamba-DQN, paper 001; protocols in BENCHMARKS.md): tune-grid
(do the parameters matter: best and worst of a coarse grid of fixed settings per sequence),
tune-table, tune-window, tune-cost. Each writes <out>/<name>.json and .md (and a figure)."""
from __future__ import annotations

import json
import time
from pathlib import Path

import hashlib
import multiprocessing
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np
import torch

from models.agents import AgentConfig, agent_from_file, save_agent
from nav.atomic import atomic_write
from nav.errors import ConfigError
from nav.progress import progress_bar
from nav.vo import ACTIONS, DEFAULT_ACTION, ORBVOConfig
from sim import tuning_data
from sim.agent_training import LEARN, METHODS, STEPS, make_env, rollout, train
from sim.tuning import SequenceVO

WINDOW = 30
"""Frames per agent step (Mamba-DQN Sec. 4.3: a window of 30, its real-time frame rate)."""
COARSE = tuple(ACTIONS.index(s, lv, r) for s in (1.10, 1.20, 1.30, 1.39) for lv in (2, 4, 6, 8)
               for r in (0.60, 0.70, 0.80, 0.89))
"""The coarse grid of fixed settings: scale {1.10, 1.20, 1.30, 1.39} x levels {2, 4, 6, 8} x
ratio {0.60, 0.70, 0.80, 0.89}, 64 settings spanning the action grid."""


def _write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda f: f.write(text.encode()))


def _setting(a: int) -> str:
    s, lv, r = ACTIONS.params(a)
    return f"({s:.2f}, {lv}, {r:.2f})"


def grid_rows(cache: Path = tuning_data.DEFAULT_CACHE, window: int = WINDOW, show_progress: bool = True) -> list[dict]:
    """One row per sequence: the fixed defaults' ATE, and the best and the worst of COARSE."""
    rows = []
    with progress_bar(show_progress) as bar:
        task = bar.add_task("tune-grid", total=len(tuning_data.SEQUENCES) * (len(COARSE) + 1))
        for spec in tuning_data.SEQUENCES:
            vo = SequenceVO(tuning_data.load(spec, cache))
            default = vo.run(DEFAULT_ACTION, window)[0]
            ates = {}
            for a in COARSE:
                ates[a] = vo.run(a, window)[0]
                bar.advance(task)
            bar.advance(task)
            best, worst = min(ates, key=ates.get), max(ates, key=ates.get)
            rows.append({"sequence": spec.name, "split": spec.split, "analogue": spec.analogue,
                         "handheld": spec.handheld, "frames": len(vo), "default_ate_m": default,
                         "best_ate_m": ates[best], "best_setting": _setting(best),
                         "worst_ate_m": ates[worst], "worst_setting": _setting(worst),
                         "worst_over_best": ates[worst] / max(ates[best], 1e-9),
                         "grid_ate_m": {str(a): v for a, v in ates.items()}})
    return rows


def _grid_identity() -> dict:
    """What a tune-grid result depends on: the sequences (digests), the VO's settings, the grid."""
    return {"sequences": {s.name: s.digest() for s in tuning_data.SEQUENCES}, "vo": repr(ORBVOConfig()),
            "coarse": list(COARSE), "window": WINDOW}


def load_grid(out: Path, cache: Path = tuning_data.DEFAULT_CACHE) -> list[dict]:
    """tune-grid's rows from out/tune-grid.json when it was made from these sequences and VO
    settings; otherwise tune-grid is run again (and written)."""
    path = out / "tune-grid.json"
    if path.is_file():
        data = json.loads(path.read_text())
        if data.get("identity") == json.loads(json.dumps(_grid_identity())):
            return data["rows"]
    return run_grid(out, cache)["rows"]


def run_grid(out: Path, cache: Path = tuning_data.DEFAULT_CACHE) -> dict:
    t0 = time.perf_counter()
    rows = grid_rows(cache)
    result = {"experiment": "tune-grid", "window": WINDOW, "coarse_grid": [_setting(a) for a in COARSE],
              "identity": _grid_identity(),
              "default_setting": _setting(DEFAULT_ACTION), "rows": rows, "wall_s": time.perf_counter() - t0}
    out.mkdir(parents=True, exist_ok=True)
    _write_text(out / "tune-grid.json", json.dumps(result, indent=1))
    lines = ["# tune-grid: do the ORB parameters matter?", "",
             f"Sequence ATE (m, Umeyama SE(3)) of the fixed defaults {_setting(DEFAULT_ACTION)} and of the best and "
             f"worst of {len(COARSE)} fixed settings (scale, levels, ratio); windows of {WINDOW} frames.", "",
             "| sequence | split | analogue | default | best | best setting | worst | worst setting | worst/best |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['sequence']} | {r['split']} | {r['analogue']} | {r['default_ate_m']:.3f} | "
                     f"{r['best_ate_m']:.3f} | {r['best_setting']} | {r['worst_ate_m']:.3f} | {r['worst_setting']} | "
                     f"{r['worst_over_best']:.1f} |")
    _write_text(out / "tune-grid.md", "\n".join(lines) + "\n")
    grid_figure(rows, out / "tune-grid.png")
    return result


def grid_figure(rows: list[dict], path: Path) -> None:
    """Per sequence: every coarse-grid setting's ATE (dots), the defaults, the best and the worst."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(12, 4.5))
    for i, r in enumerate(rows):
        v = np.array(list(r["grid_ate_m"].values()))
        ax.scatter(np.full(len(v), i) + np.linspace(-0.25, 0.25, len(v)), v, s=6, color="0.6",
                   label="64 fixed settings" if i == 0 else None)
        ax.scatter([i], [r["default_ate_m"]], marker="D", color="tab:red", label="defaults" if i == 0 else None)
        ax.scatter([i], [r["best_ate_m"]], marker="v", color="tab:green", label="best" if i == 0 else None)
    ax.set_xticks(range(len(rows)), [f"{r['sequence']} ({r['split']})" for r in rows], rotation=30, ha="right")
    ax.set_yscale("log")
    ax.set_ylabel("sequence ATE (m, log)")
    ax.set_title("tune-grid: the ORB parameters matter")
    ax.legend(fontsize=8)
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110, bbox_inches="tight"))
    plt.close(fig)


# --- trained agents, cached --------------------------------------------------------------------
AGENTS_DIR = Path("results/tuning/agents")
SEEDS = 5
"""Training seeds per agent (BENCHMARKS.md: the median of >= 5)."""


def _job_path(method: str, window: int, seed: int, head: str, agents_dir: Path) -> Path:
    cfg = AgentConfig(history=METHODS[method], head=head)
    key = json.dumps({"config": cfg.__dict__, "learn": LEARN.__dict__, "steps": STEPS, "window": window,
                      "seed": seed, "train": [s.digest() for s in tuning_data.split("train")]},
                     sort_keys=True, default=str)
    digest = hashlib.sha256(key.encode()).hexdigest()[:10]
    return agents_dir / f"{method}-{head}-w{window}-s{seed}-{digest}.pt"


def ensure_agent(job: tuple[str, int, int, str], agents_dir: Path = AGENTS_DIR,
                 cache: Path = tuning_data.DEFAULT_CACHE) -> str:
    """Train (method, window, seed, head) unless its weight file is there; returns the path. A job
    whose digest (config, learning settings, steps, window, seed, training sequences) changed is
    trained again under a new name: a finished run is never overwritten."""
    method, window, seed, head = job
    path = _job_path(method, window, seed, head, agents_dir)
    if path.is_file():
        return str(path)
    torch.set_num_threads(1)
    cfg = AgentConfig(history=METHODS[method], head=head)
    env = make_env(None, window, cfg, cache=cache)
    agent, log = train(cfg, LEARN, seed, STEPS, env, show_progress=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_agent(agent, path, {"method": method, "window": window, "seed": seed, "head": head, "steps": STEPS,
                             "train_seconds": log["wall_s"], "episode_return": log["episode_return"]})
    return str(path)


def train_agents(jobs: list[tuple[str, int, int, str]], workers: int = 2, agents_dir: Path = AGENTS_DIR,
                 show_progress: bool = True) -> dict[tuple, str]:
    """Every job's weight file, training the missing ones `workers` at a time (one torch thread each)."""
    if not (isinstance(workers, int) and workers >= 1):
        raise ConfigError(f"workers = {workers!r}: train at least 1 agent at a time (--workers N, N >= 1)")
    done = {j: str(_job_path(*j, agents_dir)) for j in jobs if _job_path(*j, agents_dir).is_file()}
    todo = [j for j in jobs if j not in done]
    with progress_bar(show_progress) as bar:
        task = bar.add_task(f"train {len(todo)} agents ({len(done)} cached)", total=len(todo))
        if todo:
            with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
                futures = {pool.submit(ensure_agent, j, agents_dir): j for j in todo}
                for f in as_completed(futures):
                    done[futures[f]] = f.result()
                    bar.advance(task)
    return done


# --- tune-table ----------------------------------------------------------------------------------
TABLE_METHODS = ("default", "best-fixed", "oracle", "dqn", "drqn", "dqn-transformer", "mamba-dqn")


def _best_fixed(grid: list[dict]) -> int:
    """The coarse-grid setting with the lowest mean log(ATE / default ATE) over the training split."""
    train = [r for r in grid if r["split"] == "train"]
    score = {int(a): float(np.mean([np.log(r["grid_ate_m"][a] / r["default_ate_m"]) for r in train]))
             for a in train[0]["grid_ate_m"]}
    return min(score, key=score.get)


def _iqr(v: list[float]) -> float:
    q1, q3 = np.percentile(v, [25, 75])
    return float(q3 - q1)


def evaluate_agents(paths: dict[tuple, str], cache: Path = tuning_data.DEFAULT_CACHE,
                    show_progress: bool = True) -> tuple[dict[tuple, dict[str, dict]], dict[tuple, float]]:
    """Greedy rollouts of every agent on every test sequence, with the window it was trained for:
    ({job: {sequence: rollout}}, {job: its training time, s})."""
    names = [s.name for s in tuning_data.split("test")]
    out: dict[tuple, dict[str, dict]] = {}
    train_s: dict[tuple, float] = {}
    env = None
    with progress_bar(show_progress) as bar:
        task = bar.add_task("evaluate agents", total=len(paths) * len(names))
        for job, path in sorted(paths.items()):
            agent, meta = agent_from_file(path)
            train_s[job] = float(meta.get("train_seconds", float("nan")))
            if env is None or env.frame_size != tuple(agent.config.frame_size) or env.window != job[1]:
                env = make_env(names, job[1], agent.config, cache=cache)
            out[job] = {}
            for i, name in enumerate(names):
                r = rollout(agent, env, i)
                out[job][name] = {"ate_m": r["ate_m"], "mean_reward": r["mean_reward"],
                                  "actions": [list(ACTIONS.params(a)) for a in r["actions"]]}
                bar.advance(task)
    return out, train_s


def run_table(out: Path, workers: int = 2, seeds: int = SEEDS, cache: Path = tuning_data.DEFAULT_CACHE) -> dict:
    """tune-table: one row per (test sequence, method); see BENCHMARKS.md."""
    t0 = time.perf_counter()
    grid = load_grid(out, cache)
    best = _best_fixed(grid)
    paths = train_agents(table_jobs(seeds), workers)
    evals, train_s = evaluate_agents(paths, cache)
    rows, by_seq = [], {r["sequence"]: r for r in grid}
    for spec in tuning_data.split("test"):
        g = by_seq[spec.name]
        fixed = {"default": g["default_ate_m"], "best-fixed": g["grid_ate_m"][str(best)], "oracle": g["best_ate_m"]}
        for m, v in fixed.items():
            rows.append({"sequence": spec.name, "method": m, "ate_m": v, "ate_iqr_m": 0.0, "seeds": 1,
                         "setting": {"default": _setting(DEFAULT_ACTION), "best-fixed": _setting(best),
                                     "oracle": g["best_setting"]}[m]})
        for m in METHODS:
            v = [evals[(m, WINDOW, s, "factorised")][spec.name]["ate_m"] for s in range(seeds)]
            rows.append({"sequence": spec.name, "method": m, "ate_m": float(np.median(v)), "ate_iqr_m": _iqr(v),
                         "seeds": seeds, "ate_per_seed_m": v})
        flat = evals[("mamba-dqn", WINDOW, 0, "flat")][spec.name]["ate_m"]
        rows.append({"sequence": spec.name, "method": "mamba-dqn-flat-head", "ate_m": flat, "ate_iqr_m": 0.0,
                     "seeds": 1})
    summary = {}
    names = [s.name for s in tuning_data.split("test")]
    ate = {(r["sequence"], r["method"]): r["ate_m"] for r in rows}
    for m in [*TABLE_METHODS[1:], "mamba-dqn-flat-head"]:
        below = [ate[(n, m)] < ate[(n, "default")] for n in names]
        closed = [(ate[(n, "default")] - ate[(n, m)]) / (ate[(n, "default")] - ate[(n, "oracle")])
                  for n in names if ate[(n, "default")] > ate[(n, "oracle")]]
        best_of_agents = [min(METHODS, key=lambda k: ate[(n, k)]) == m for n in names] if m in METHODS else None
        summary[m] = {"below_default": float(np.mean(below)), "n_below_default": int(np.sum(below)),
                      "headroom_closed_median": float(np.median(closed)),
                      "best_agent_fraction": None if best_of_agents is None else float(np.mean(best_of_agents))}
    result = {"experiment": "tune-table", "window": WINDOW, "seeds": seeds, "best_fixed_setting": _setting(best),
              "rows": rows, "summary": summary, "wall_s": time.perf_counter() - t0,
              "train_seconds": {f"{j[0]}-{j[3]}-s{j[2]}": v for j, v in train_s.items()}}
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "tune-table.json", lambda f: f.write(json.dumps(result, indent=1).encode()))
    _write_text(out / "tune-table.md", _table_md(result, names))
    _table_figure(result, names, out / "tune-table.png")
    return result


def _table_md(result: dict, names: list[str]) -> str:
    ate = {(r["sequence"], r["method"]): r for r in result["rows"]}
    methods = [*TABLE_METHODS, "mamba-dqn-flat-head"]
    lines = ["# tune-table: ATE (m) per test sequence and method", "",
             f"Sequence ATE (Umeyama SE(3) RMSE, m); agents: median over {result['seeds']} training seeds (IQR in "
             f"brackets), windows of {result['window']} frames. best-fixed = {result['best_fixed_setting']} "
             "(the coarse "
             "grid's best on the training split); oracle = the coarse grid's best on that very sequence (hindsight). "
             "mamba-dqn-flat-head: the paper's 6300-output head, one seed.", "",
             "| sequence | " + " | ".join(methods) + " |", "|---" * (len(methods) + 1) + "|"]
    for n in names:
        cells = []
        for m in methods:
            r = ate[(n, m)]
            cells.append(f"{r['ate_m']:.3f}" + (f" ({r['ate_iqr_m']:.3f})" if r["seeds"] > 1 else ""))
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    lines += ["", "| method | below default | headroom closed (median) | best of the agents |", "|---|---|---|---|"]
    for m, s in result["summary"].items():
        best = "" if s["best_agent_fraction"] is None else f"{s['best_agent_fraction']:.0%}"
        lines.append(f"| {m} | {s['n_below_default']}/{len(names)} ({s['below_default']:.0%}) | "
                     f"{s['headroom_closed_median']:.0%} | {best} |")
    lines += ["", "Paper (Mamba-DQN, EuRoC / TUM-VI): Mamba-DQN best on 72 % of sequences; MH01 0.007 vs 0.013 (DQN), "
              "0.016 (no agent)."]
    return "\n".join(lines) + "\n"


def _table_figure(result: dict, names: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ate = {(r["sequence"], r["method"]): r for r in result["rows"]}
    methods = list(TABLE_METHODS)
    fig, ax = plt.subplots(figsize=(12, 4.5))
    width = 0.8 / len(methods)
    for j, m in enumerate(methods):
        v = [ate[(n, m)]["ate_m"] for n in names]
        err = [ate[(n, m)]["ate_iqr_m"] / 2 for n in names]
        ax.bar(np.arange(len(names)) + (j - len(methods) / 2 + 0.5) * width, v, width, yerr=err, label=m)
    ax.set_xticks(np.arange(len(names)), names, rotation=30, ha="right")
    ax.set_yscale("log")
    ax.set_ylabel("sequence ATE (m, log)")
    ax.legend(ncol=4, fontsize=8)
    ax.set_title("tune-table: ORB VO error per test sequence")
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110, bbox_inches="tight"))
    plt.close(fig)


WINDOWS = (15, 30, 60)
WINDOW_SEEDS = 2
"""Training seeds per window in tune-window (its windows of 30 reuse tune-table's first seeds)."""


def table_jobs(seeds: int = SEEDS) -> list[tuple[str, int, int, str]]:
    return [(m, WINDOW, s, "factorised") for s in range(seeds) for m in METHODS] + [("mamba-dqn", WINDOW, 0, "flat")]


def window_jobs(seeds: int = WINDOW_SEEDS) -> list[tuple[str, int, int, str]]:
    return [("mamba-dqn", w, s, "factorised") for s in range(seeds) for w in WINDOWS]


# --- tune-window ------------------------------------------------------------------------------------
def run_window(out: Path, workers: int = 2, cache: Path = tuning_data.DEFAULT_CACHE) -> dict:
    """tune-window: Mamba-DQN trained and run with windows of 15, 30 and 60 frames (WINDOW_SEEDS
    seeds each). ate_m: the median over the test sequences of each sequence's median over seeds;
    wall_s: the greedy rollouts over the whole test split with seed 0's agent, the VO computed afresh."""
    t0 = time.perf_counter()
    jobs = window_jobs()
    paths = train_agents(jobs, workers)
    evals, _ = evaluate_agents(paths, cache)
    names = [s.name for s in tuning_data.split("test")]
    rows = []
    for w in WINDOWS:
        per_seq = {n: float(np.median([evals[("mamba-dqn", w, s, "factorised")][n]["ate_m"]
                                       for s in range(WINDOW_SEEDS)])) for n in names}
        wall = _timed_rollouts(paths[("mamba-dqn", w, 0, "factorised")], w, cache)
        rows.append({"window": w, "ate_m": float(np.median(list(per_seq.values()))),
                     "ate_mean_m": float(np.mean(list(per_seq.values()))), "wall_s": wall, "seeds": WINDOW_SEEDS,
                     "ate_per_sequence_m": per_seq})
    result = {"experiment": "tune-window", "rows": rows, "wall_s": time.perf_counter() - t0}
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "tune-window.json", lambda f: f.write(json.dumps(result, indent=1).encode()))
    lines = ["# tune-window: frames per agent step", "",
             f"Mamba-DQN, {WINDOW_SEEDS} seeds per window. ate_m: median over the {len(names)} test sequences of the "
             "median over seeds; wall_s: seed 0's greedy run over the whole test split (VO + agent).", "",
             "| window | ate_m | mean | wall_s |", "|---|---|---|---|"]
    lines += [f"| {r['window']} | {r['ate_m']:.3f} | {r['ate_mean_m']:.3f} | {r['wall_s']:.1f} |" for r in rows]
    lines += ["", "Paper: 30 the best trade-off (MH01 0.028 / 0.007 / 0.008 m for 15 / 30 / 60; 220 s at 30 vs 249 s "
              "at 60)."]
    _write_text(out / "tune-window.md", "\n".join(lines) + "\n")
    return result


def _timed_rollouts(path: str, window: int, cache: Path) -> float:
    """Wall time (s) of greedy rollouts over the test split with a fresh VO (no memoised windows),
    without the sequences' scoring."""
    agent, _ = agent_from_file(path)
    env = make_env([s.name for s in tuning_data.split("test")], window, agent.config, cache=cache)
    t0 = time.perf_counter()
    for i in range(len(env.vos)):
        rollout(agent, env, i, score=False)
    return time.perf_counter() - t0


# --- tune-cost -------------------------------------------------------------------------------------
COST_RUNS = ("vo+agent", "vo-agent-actions", "vo-default")
"""tune-cost's runs, in order: vo+agent first, it writes the actions vo-agent-actions replays."""


def cost_run(kind: str, agent_path: str, window: int = WINDOW, cache: Path = tuning_data.DEFAULT_CACHE) -> dict:
    """One tune-cost measurement, in its own process (peak RSS is the process's): the VO over the
    whole test split with the defaults, with the agent's actions replayed (no network), or with the
    agent choosing each window's action online (the sequences' scoring left out of every run)."""
    import resource

    torch.set_num_threads(1)
    agent, _ = agent_from_file(agent_path)
    env = make_env([s.name for s in tuning_data.split("test")], window, agent.config, cache=cache)
    actions = json.loads(Path(agent_path + ".actions.json").read_text()) if kind == "vo-agent-actions" else None
    t0 = time.perf_counter()
    chosen = []
    for i, vo in enumerate(env.vos):
        spans = vo.windows(window)
        if kind == "vo-default":
            for s, e in spans:
                vo.window(s, e, DEFAULT_ACTION)
        elif kind == "vo-agent-actions":
            for (s, e), a in zip(spans, actions[i]):
                vo.window(s, e, a)
        else:
            chosen.append(rollout(agent, env, i, score=False)["actions"])
    wall = time.perf_counter() - t0
    if kind == "vo+agent":
        Path(agent_path + ".actions.json").write_text(json.dumps(chosen))
    return {"method": kind, "wall_s": wall, "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


COST_REPEATS = 3
"""Processes per tune-cost run; the table gives the median wall time (one run of ~6 s varied by
+-0.3 s between two measurements) and the largest peak memory."""


def run_cost(out: Path, cache: Path = tuning_data.DEFAULT_CACHE, repeats: int = COST_REPEATS) -> dict:
    """tune-cost: wall time and peak memory of the VO alone and with the agent (seed 0's
    Mamba-DQN), each in fresh processes (`repeats` of each, interleaved; the median wall time);
    the agent's own cost is vo+agent against vo-agent-actions (the same VO settings replayed
    without the network)."""
    t0 = time.perf_counter()
    path = train_agents([("mamba-dqn", WINDOW, 0, "factorised")], 1)[("mamba-dqn", WINDOW, 0, "factorised")]
    runs: dict[str, list[dict]] = {kind: [] for kind in COST_RUNS}
    for _ in range(repeats):
        for kind in COST_RUNS:
            code = (f"import json, sim.tune_experiments as t; print(json.dumps(t.cost_run({kind!r}, {path!r}, "
                    f"{WINDOW}, __import__('pathlib').Path({str(cache)!r}))))")
            res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
            runs[kind].append(json.loads(res.stdout.strip().splitlines()[-1]))
    rows = [{"method": kind, "wall_s": float(np.median([r["wall_s"] for r in rs])),
             "wall_s_runs": [r["wall_s"] for r in rs], "peak_rss_mb": max(r["peak_rss_mb"] for r in rs)}
            for kind, rs in runs.items()]
    by = {r["method"]: r for r in rows}
    overhead = by["vo+agent"]["wall_s"] / by["vo-agent-actions"]["wall_s"] - 1.0
    result = {"experiment": "tune-cost", "rows": rows, "agent_overhead": overhead,
              "vs_default": by["vo+agent"]["wall_s"] / by["vo-default"]["wall_s"] - 1.0,
              "wall_s": time.perf_counter() - t0}
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "tune-cost.json", lambda f: f.write(json.dumps(result, indent=1).encode()))
    lines = ["# tune-cost: the agent's cost", "",
             "The ORB VO over the whole test split (one process each, one torch thread): with the fixed defaults, "
             "with the agent's chosen settings replayed without the network, and with the agent (Mamba-DQN, seed 0) "
             f"choosing every window online. wall_s: the median of {repeats} processes each (all runs in brackets).",
             "", "| method | wall_s | peak_rss_mb |", "|---|---|---|"]
    lines += [f"| {r['method']} | {r['wall_s']:.2f} ({', '.join(f'{w:.2f}' for w in r['wall_s_runs'])}) | "
              f"{r['peak_rss_mb']:.0f} |" for r in rows]
    lines += ["", f"The agent adds {overhead:+.1%} to the VO's wall time on the same settings "
              f"({result['vs_default']:+.1%} against the VO with the defaults). Paper: runtime comparable to "
              "ORB-SLAM3 alone."]
    _write_text(out / "tune-cost.md", "\n".join(lines) + "\n")
    return result


EXPERIMENTS = {"tune-grid": run_grid, "tune-table": run_table, "tune-window": run_window, "tune-cost": run_cost}
