"""`tnr experiment NAME`: SSM-Nav's experiments (paper 002, Sec. IV) reproduced through the sweep
machinery. Each writes results/experiments/NAME.json (`rows`, one flat record per table row, plus
the resolved configurations, seeds, wall time and commit), NAME.md (our table beside the paper's
figure) and NAME.png. Protocols: ../shared/BENCHMARKS.md.
"""
from __future__ import annotations

import argparse
import json
import math
import subprocess
import time
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from nav.atomic import atomic_write, check_out_dir
from nav.errors import ConfigError
from nav.teachmap import TeachMap
from nav.types import Pose2D
from scenes.route import Route
from sim import metrics, perturb
from sim.closed_loop import RepeatConfig
from sim.scenario import scenario_from_dict, scenario_to_dict
from sim.sweep import Sweep, Trial, run_sweep, set_path, trial_id
from sim.teach import taught_path
from sim.teleop import PursuitConfig
from sim.trial import TrialConfig

LIGHTINGS = ("bright", "dark", "very-dark")
# SSM-Nav Table I: average max error over 3 laps (m)
TABLE1_PAPER = {("ssm-nav", "bright"): 0.066, ("ssm-nav", "dark"): 0.116, ("ssm-nav", "very-dark"): 0.148,
                ("bearnav", "bright"): 0.107, ("bearnav", "dark"): 0.147, ("bearnav", "very-dark"): 0.291}
RECOVER_TOL_M = 0.15  # a robot has joined the path when its lateral error stays below this for 1 m


@dataclass(frozen=True)
class Case:
    """One trial of an experiment: its row keys and its configuration."""

    keys: dict[str, Any]
    config: TrialConfig


@dataclass(frozen=True)
class Experiment:
    name: str
    paper: str
    cases: Callable[[], list[Case]]
    rows: Callable[[list[Case], list[dict], list[Path]], tuple[list[dict], dict]]
    columns: tuple[str, ...]
    figure: Callable[[list[dict], Path], None]


# --- helpers ---------------------------------------------------------------------------------

def _lab(**kw) -> TrialConfig:
    return replace(TrialConfig(), **kw)


def _log(trial_dir: Path) -> dict[str, np.ndarray]:
    with np.load(trial_dir / "log.npz") as z:
        return {k: z[k] for k in z.files}


def _taught(trial_dir: Path) -> Route:
    return taught_path(TeachMap.load(trial_dir / "teach_map.npz"))[0]


def _lateral(trial_dir: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(progress, |lateral error|, ground-truth xy) of a trial's repeat."""
    log, path = _log(trial_dir), _taught(trial_dir)
    xy = log["gt"][:, :2]
    return log["progress"], metrics.lateral_errors(path, xy), xy


def _travelled_until_rejoin(xy: np.ndarray, lateral: np.ndarray, t: np.ndarray, t_event: float,
                            hold_steps: int = 15) -> float:
    """Ground-truth distance (m) driven from `t_event` until the lateral error stays under
    RECOVER_TOL_M for `hold_steps` control steps (3 s at 5 Hz); NaN if never."""
    i0 = int(np.searchsorted(t, t_event))
    step = np.r_[0.0, np.linalg.norm(np.diff(xy, axis=0), axis=1)]
    for i in range(i0, len(t) - hold_steps):
        if np.all(lateral[i:i + hold_steps] <= RECOVER_TOL_M):
            return float(step[i0:i + 1].sum())
    return float("nan")


def _plot(rows: list[dict], x: str, ys: list[str], path: Path, title: str, kind: str = "line",
          hline: tuple[float, str] | None = None, ylabel: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    xs = [str(r[x]) for r in rows] if kind == "bar" else [r[x] for r in rows]
    for k, y in enumerate(ys):
        vals = [np.nan if r.get(y) is None else r[y] for r in rows]
        if kind == "bar":
            pos = np.arange(len(xs)) + (k - (len(ys) - 1) / 2) * 0.8 / len(ys)
            ax.bar(pos, vals, width=0.8 / len(ys), label=y)
            ax.set_xticks(np.arange(len(xs)), xs, rotation=30, ha="right", fontsize=8)
        else:
            ax.plot(xs, vals, "o-", label=y)
    if hline:
        ax.axhline(hline[0], color="g", ls="--", label=hline[1])
    ax.set_xlabel(x)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=120, bbox_inches="tight"))
    plt.close(fig)


def _ok(rec: dict) -> bool:
    return rec.get("status") == "ok"


def _m(rec: dict, key: str) -> Any:
    return rec.get("metrics", {}).get(key) if _ok(rec) else None


# --- ssm-table1 ------------------------------------------------------------------------------

def _table1_cases() -> list[Case]:
    cases = []
    for system in ("ssm-nav", "bearnav"):
        for light in LIGHTINGS:
            N = 5 if light == "bright" else 10  # SSM-Nav Table I: 5 candidates bright, 10 dark
            cfg = _lab(navigator=system, repeat_conditions=(perturb.Lighting(level=light),))
            cfg = replace(cfg, nav=replace(cfg.nav, vpr=replace(cfg.nav.vpr, N=N)))
            cases.append(Case({"system": system, "lighting": light, "n_candidates": N if system == "ssm-nav" else None},
                              cfg))
    return cases


def _table1_rows(cases, records, dirs):
    rows = []
    for c, r in zip(cases, records):
        rows.append({**c.keys, "max_error_m": _m(r, "max_lateral_error_m_avg"), "completion": _m(r, "completion"),
                     "paper_max_error_m": TABLE1_PAPER[(c.keys["system"], c.keys["lighting"])],
                     "status": r.get("status"), "error": r.get("error")})
    return rows, {}


def _table1_figure(rows, path):
    light_rows = [{"lighting": l, **{s: next((r["max_error_m"] for r in rows if r["system"] == s and r["lighting"] == l),
                                            None) for s in ("ssm-nav", "bearnav")},
                   **{f"paper {s}": TABLE1_PAPER[(s, l)] for s in ("ssm-nav", "bearnav")}} for l in LIGHTINGS]
    _plot(light_rows, "lighting", ["ssm-nav", "paper ssm-nav", "bearnav", "paper bearnav"], path,
          "Max lateral error averaged over 3 laps (SSM-Nav Table I)", kind="bar", ylabel="m")


# --- ssm-fig4 --------------------------------------------------------------------------------

FIG4_N = (1, 2, 3, 5, 10, 20, 50)


def _fig4_cases() -> list[Case]:
    cases = [Case({"n_candidates": n}, _lab(nav=replace(TrialConfig().nav, vpr=replace(TrialConfig().nav.vpr, N=n))))
             for n in FIG4_N]
    return cases + [Case({"n_candidates": None, "system": "bearnav"}, _lab(navigator="bearnav"))]


def _fig4_rows(cases, records, dirs):
    rows, bear = [], None
    for c, r in zip(cases, records):
        if c.keys.get("system") == "bearnav":
            bear = _m(r, "max_lateral_error_m_avg")
            continue
        rows.append({"n_candidates": c.keys["n_candidates"], "max_error_m": _m(r, "max_lateral_error_m_avg"),
                     "latency_ms": _m(r, "decision_ms_median"), "completion": _m(r, "completion"),
                     "status": r.get("status"), "error": r.get("error")})
    return rows, {"bearnav_max_error_m": bear,
                  "paper": "N = 5 is the knee: max error < 10 cm at ~250 ms latency (GTX 1070)"}


def _fig4_figure(rows, path):
    _plot(rows, "n_candidates", ["max_error_m"], path, "Max error vs candidates N (SSM-Nav Fig. 4)", ylabel="m")


# --- ssm-lateral -----------------------------------------------------------------------------

LATERAL_D = (-0.8, -0.6, -0.4, -0.2, 0.2, 0.4, 0.6, 0.8)
PUSH_AT_M = 8.0  # on the east leg of the lab loop, mid-straight


def _lateral_cases() -> list[Case]:
    return [Case({"displacement_m": d}, _lab(repeat=RepeatConfig(laps=1),
                                             repeat_conditions=(perturb.SidewaysPush(at_m=PUSH_AT_M, distance_m=d),)))
            for d in LATERAL_D]


def _lateral_rows(cases, records, dirs):
    rows = []
    for c, r, d in zip(cases, records, dirs):
        conv = dist = None
        if _ok(r):
            progress, lat, _ = _lateral(d)
            dist = metrics.distance_to_recover(progress, lat, PUSH_AT_M + 0.2, tol_m=0.1)
            conv = bool(np.isfinite(dist))
        rows.append({**c.keys, "converged": conv, "distance_to_converge_m": None if dist is None or not conv else dist,
                     "completion": _m(r, "completion"), "status": r.get("status"), "error": r.get("error")})
    ok = [r for r in rows if r["converged"]]
    return rows, {"all_converged": len(ok) == len(rows), "paper": "converges within 2-4 m in all cases (up to 0.8 m)"}


def _lateral_figure(rows, path):
    _plot(rows, "displacement_m", ["distance_to_converge_m"], path,
          "Distance to rejoin the path after a sideways push (SSM-Nav Fig. 7)", ylabel="m", hline=(4.0, "paper: 2-4 m"))


# --- ssm-start -------------------------------------------------------------------------------

# 11 starts off the path, looking along it though not parallel (SSM-Nav Fig. 7): (s, lateral, heading)
START_CASES = ((2.0, 0.5, 0.2), (3.5, -0.6, -0.25), (7.5, 0.7, 0.3), (9.0, -0.5, 0.0), (13.5, 0.8, -0.2),
               (16.0, -0.7, 0.35), (19.0, 0.6, 0.0), (22.5, -0.8, -0.3), (25.0, 0.5, 0.25), (28.5, -0.6, 0.15),
               (31.5, 0.9, -0.35))


def _start_cases() -> list[Case]:
    return [Case({"case": i + 1, "s_m": s, "lateral_m": lat, "heading_deg": round(math.degrees(h), 1)},
                 _lab(repeat=RepeatConfig(laps=1, timeout_factor=4.0),
                      repeat_conditions=(perturb.StartPose(lateral_m=lat, heading_rad=h, s_m=s),)))
            for i, (s, lat, h) in enumerate(START_CASES)]


def _recovery_rows(cases, records, dirs, t_event: float):
    rows = []
    for c, r, d in zip(cases, records, dirs):
        rec = dist = None
        if _ok(r):
            _, lat, xy = _lateral(d)
            dist = _travelled_until_rejoin(xy, lat, _log(d)["t"], t_event)
            rec = bool(np.isfinite(dist)) and (r["metrics"]["completion"] or 0) >= 0.99
        rows.append({**c.keys, "recovered": rec, "distance_to_recover_m": dist if rec else None,
                     "completion": _m(r, "completion"), "status": r.get("status"), "error": r.get("error"),
                     "trial_dir": str(d)})
    return rows


def _start_rows(cases, records, dirs):
    rows = _recovery_rows(cases, records, dirs, 0.0)
    return rows, {"recovered": sum(bool(r["recovered"]) for r in rows), "of": len(rows), "paper": "10 / 11 join the path"}


def _recovery_figure(rows, path, title, t_event: float = 0.0):
    """SSM-Nav Figs. 7-8: every trial's path on the lab's plan (green: recovered, red: not; a dot
    where the robot was set down, at `t_event` s) beside the distance each drove to rejoin the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    import scenes

    fig, (plan, bars) = plt.subplots(1, 2, figsize=(13, 4.6), gridspec_kw={"width_ratios": [1.4, 1]})
    plan.add_patch(Rectangle((-7, -5), 14, 10, fill=False, edgecolor="k", lw=1.5))
    for x0, y0, x1, y1 in scenes.build("lab").footprints:
        plan.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor="0.4"))
    drawn_route = False
    for r in rows:
        d = Path(r.get("trial_dir", ""))
        if r.get("status") != "ok" or not (d / "log.npz").is_file():
            continue
        if not drawn_route:
            route = _taught(d)
            plan.plot(*route.point_at(np.linspace(0, route.length, 400)).T, "-", color="0.75", lw=4, label="taught path")
            drawn_route = True
        log = _log(d)
        xy, t = log["gt"][:, :2], log["t"]
        k = int(np.searchsorted(t, t_event))
        colour = "tab:green" if r["recovered"] else "tab:red"
        plan.plot(*xy[k:].T, "-", color=colour, lw=0.8, alpha=0.8)
        if k < len(xy):
            plan.plot(*xy[k], "o", color=colour, ms=5)
            plan.annotate(str(r["case"]), xy[k], fontsize=6, xytext=(3, 3), textcoords="offset points")
    plan.plot([], [], "-", color="tab:green", label="recovered")
    plan.plot([], [], "-", color="tab:red", label="not recovered")
    plan.set_aspect("equal")
    plan.set_xlim(-7.3, 7.3)
    plan.set_ylim(-5.3, 5.3)
    plan.legend(fontsize=7, loc="upper right")
    plan.set_title(f"{title}: every trial's path from where it was set down", fontsize=9)
    names = [str(r["case"]) for r in rows]
    vals = [np.nan if r.get("distance_to_recover_m") is None else r["distance_to_recover_m"] for r in rows]
    bars.bar(np.arange(len(rows)), vals, color=["tab:green" if r["recovered"] else "tab:red" for r in rows])
    bars.set_xticks(np.arange(len(rows)), names, rotation=30, ha="right", fontsize=7)
    bars.set_ylabel("m driven until on the path")
    bars.set_title("distance to rejoin the taught path (none: not recovered)", fontsize=9)
    bars.grid(alpha=0.3)
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=120, bbox_inches="tight"))
    plt.close(fig)


# --- ssm-kidnap ------------------------------------------------------------------------------

KIDNAP_AT_S = 25.0  # s into the repeat: the filter has long converged


def _kidnap_poses() -> list[tuple[str, Pose2D]]:
    """4 poses at the pillar's corners facing out, 4 at the lab's working-area corners facing out,
    4 random (seeded) - SSM-Nav Fig. 8. Each is where the robot, set down, can turn on the spot
    (it fits at every heading): it has no obstacle sensing, and a robot wedged against a wall or
    between table legs cannot turn round as the paper's did. Pillar and room corners are pushed
    out / in along their diagonal until that holds."""
    import scenes
    from sim.perturb import robot_collides
    from sim.world import World

    world = World(scenes.build("lab"), camera=TrialConfig().camera)

    def can_turn(x: float, y: float) -> bool:
        return not any(robot_collides(world, Pose2D(x, y, math.radians(a))) for a in range(0, 360, 10))

    out = []
    for name, corners, step in (("pillar", [(1, 1), (-1, 1), (-1, -1), (1, -1)], 1),
                                ("room", [(1, 1), (-1, 1), (-1, -1), (1, -1)], -1)):
        for sx, sy in corners:
            r = 0.9 if name == "pillar" else 6.2
            while True:
                x, y = (r * sx, r * 0.7 * sy) if name == "room" else (r * sx, r * sy)
                if can_turn(x, y):
                    break
                r += 0.05 * step
            out.append((f"{name} ({sx:+d},{sy:+d})", Pose2D(x, y, math.atan2(sy, sx))))  # facing out
    rng = np.random.default_rng(8)
    while len(out) < 12:
        pose = Pose2D(float(rng.uniform(-5.5, 5.5)), float(rng.uniform(-3.8, 3.8)), float(rng.uniform(-np.pi, np.pi)))
        if can_turn(pose.x, pose.y):
            out.append((f"random {len(out) - 7}", pose))
    world.close()
    return out


def _kidnap_cases() -> list[Case]:
    return [Case({"case": name, "x": round(p.x, 2), "y": round(p.y, 2), "yaw_deg": round(math.degrees(p.yaw), 1)},
                 _lab(repeat=RepeatConfig(laps=2, timeout_factor=4.0),
                      repeat_conditions=(perturb.Kidnap(at_s=KIDNAP_AT_S, x=p.x, y=p.y, yaw=p.yaw),)))
            for name, p in _kidnap_poses()]


def _kidnap_rows(cases, records, dirs):
    rows = _recovery_rows(cases, records, dirs, KIDNAP_AT_S)
    return rows, {"recovered": sum(bool(r["recovered"]) for r in rows), "of": len(rows), "paper": "10 / 12 recover"}


# --- ssm-outdoor -----------------------------------------------------------------------------

def _outdoor_cases() -> list[Case]:
    base = TrialConfig()
    cfg = replace(base, scene="campus", repeat=RepeatConfig(laps=1, nominal_speed=0.5),
                  teach=replace(base.teach, pursuit=replace(PursuitConfig(), speed=0.5, lookahead=0.8)),
                  nav=replace(base.nav, v_max=0.5))  # SSM-Nav Sec. IV-B: 0.5 m/s outdoors
    return [Case({}, cfg)]


def _outdoor_rows(cases, records, dirs):
    from scenes import campus

    r, d = records[0], dirs[0]
    if not _ok(r):
        return [], {"status": r.get("status"), "error": r.get("error")}
    progress, lat, _ = _lateral(d)
    cps = campus.checkpoints(_taught(d))
    errs = metrics.checkpoint_errors(progress, lat, cps)
    rows = [{"checkpoint": k + 1, "s_m": float(s), "error_m": float(e)} for k, (s, e) in enumerate(zip(cps, errs))]
    return rows, {"mean_error_m": float(np.nanmean(errs)), "max_error_m": float(np.nanmax(errs)),
                  "completion": r["metrics"]["completion"], "max_lateral_error_m": r["metrics"]["laps"][0]["max_lateral_error_m"],
                  "paper": "mean 0.15 m, max 0.38 m at 8 checkpoints"}


# --- robustness ------------------------------------------------------------------------------

SEVERITIES = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)
ROBUSTNESS_SEEDS = (0, 1, 2)
ROBUSTNESS_NAVIGATORS = ("ssm-nav", "bearnav")


def _family(name: str, severity: float) -> tuple:
    """The repeat's perturbation of `name` at `severity` in [0, 1] (0: none; 1: the worst tried)."""
    s = float(severity)
    if name == "lighting":  # continuous level: 1 bright, 0.5 dark, 0 very dark without the torch
        return (perturb.Lighting(level=round(1.0 - s, 3)),)
    if name == "domain-shift":  # props moved up to 2 m and half removed, recoloured; posters swapped from 0.5
        return (perturb.DomainShift(move=round(2.0 * s, 3), remove_fraction=round(0.5 * s, 3), recolour=s,
                                    posters="swap" if s >= 0.5 else "keep", seed=3),)
    if name == "camera":  # read noise up to 30 (0-255 units) and horizontal motion blur up to 12 px
        return (perturb.CameraEffects(noise_std=round(30.0 * s, 3), blur_px=int(round(12 * s))),)
    if name == "odometry":  # the left wheel reads up to 10 % long; up to 20 % slip on both
        return (perturb.OdometryError(scale_left=round(0.1 * s, 3), slip=round(0.2 * s, 3)),)
    raise ConfigError(f"unknown robustness family {name!r}")


ROBUSTNESS_FAMILIES = ("lighting", "domain-shift", "camera", "odometry")


def _robustness_cases() -> list[Case]:
    """Every family x severity x navigator x seed: one lap of the lab, each navigator with its
    defaults (SSM-Nav N = 5), taught in bright light, the perturbation on the repeat only."""
    cases = []
    for family in ROBUSTNESS_FAMILIES:
        for sev in SEVERITIES:
            for nav in ROBUSTNESS_NAVIGATORS:
                for seed in ROBUSTNESS_SEEDS:
                    cfg = _lab(navigator=nav, seed=seed, repeat=RepeatConfig(laps=1, timeout_factor=2.0),
                               repeat_conditions=_family(family, sev) if sev > 0 else ())
                    cases.append(Case({"family": family, "severity": sev, "navigator": nav, "seed": seed}, cfg))
    return cases


def _robustness_rows(cases, records, dirs):
    groups: dict[tuple, list[dict]] = {}
    for c, r in zip(cases, records):
        groups.setdefault((c.keys["family"], c.keys["severity"], c.keys["navigator"]), []).append(r)
    rows = []
    for (family, sev, nav), recs in groups.items():
        ok = [r for r in recs if _ok(r)]
        lat = [r["metrics"]["max_lateral_error_m_avg"] for r in ok]
        rows.append({"family": family, "severity": sev, "navigator": nav,
                     "success_rate": sum(bool(r["metrics"]["success"]) for r in ok) / len(recs),
                     "max_lateral_error_m": float(np.median(lat)) if lat else None,
                     "completion": float(np.median([r["metrics"]["completion"] for r in ok])) if ok else None,
                     "trials": len(recs), "failed_trials": len(recs) - len(ok)})
    breaks = {}
    for family in ROBUSTNESS_FAMILIES:
        for nav in ROBUSTNESS_NAVIGATORS:
            below = [r["severity"] for r in rows if r["family"] == family and r["navigator"] == nav
                     and r["success_rate"] < 0.5]
            breaks[f"{family} / {nav}: success below 0.5 from severity"] = min(below) if below else "never"
    return rows, breaks


def _robustness_figure(rows, path):
    """Per family: the success rate (top) and the median max lateral error (bottom) against severity."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(ROBUSTNESS_FAMILIES)
    fig, axes = plt.subplots(2, n, figsize=(3.6 * n, 5.6), sharex=True, squeeze=False)
    for k, family in enumerate(ROBUSTNESS_FAMILIES):
        top, bottom = axes[0][k], axes[1][k]
        for nav, colour in zip(ROBUSTNESS_NAVIGATORS, ("tab:blue", "tab:orange")):
            sel = sorted((r for r in rows if r["family"] == family and r["navigator"] == nav),
                         key=lambda r: r["severity"])
            sev = [r["severity"] for r in sel]
            top.plot(sev, [r["success_rate"] for r in sel], "o-", color=colour, label=nav)
            bottom.plot(sev, [np.nan if r["max_lateral_error_m"] is None else r["max_lateral_error_m"] for r in sel],
                        "x-", color=colour, label=nav)
        top.axhline(0.5, color="grey", lw=0.8, ls=":")
        bottom.axhline(metrics.SuccessCriteria().max_lateral_m, color="grey", lw=0.8, ls=":")
        top.set_ylim(-0.05, 1.05)
        top.set_title(family, fontsize=9)
        bottom.set_xlabel("severity")
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
        if k == 0:
            top.set_ylabel("success rate (3 seeds)")
            bottom.set_ylabel("median max lateral error (m)")
            top.legend(fontsize=7)
    fig.suptitle("robustness: where each navigator breaks (lab, 1 lap per trial; dotted: 0.5 and the 0.5 m "
                 "success limit)", fontsize=10)
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110, bbox_inches="tight"))
    plt.close(fig)


EXPERIMENTS: dict[str, Experiment] = {e.name: e for e in (
    Experiment("ssm-table1", "SSM-Nav 0.066 / 0.116 / 0.148 m; Bear-Nav 0.107 / 0.147 / 0.291 m", _table1_cases,
               _table1_rows, ("system", "lighting", "n_candidates", "max_error_m", "paper_max_error_m", "completion"),
               _table1_figure),
    Experiment("ssm-fig4", "N = 5 is the knee, < 10 cm", _fig4_cases, _fig4_rows,
               ("n_candidates", "max_error_m", "latency_ms", "completion"), _fig4_figure),
    Experiment("ssm-lateral", "converges within 2-4 m, all cases", _lateral_cases, _lateral_rows,
               ("displacement_m", "converged", "distance_to_converge_m", "completion"), _lateral_figure),
    Experiment("ssm-start", "10 / 11 join the path", _start_cases, _start_rows,
               ("case", "s_m", "lateral_m", "heading_deg", "recovered", "distance_to_recover_m", "completion"),
               lambda rows, p: _recovery_figure(rows, p, "Starts off the path (SSM-Nav Fig. 7)", 0.0)),
    Experiment("ssm-kidnap", "10 / 12 recover", _kidnap_cases, _kidnap_rows,
               ("case", "x", "y", "yaw_deg", "recovered", "distance_to_recover_m", "completion"),
               lambda rows, p: _recovery_figure(rows, p, "Kidnapping (SSM-Nav Fig. 8)", KIDNAP_AT_S)),
    Experiment("robustness", "no paper figure: where each navigator breaks, per perturbation family",
               _robustness_cases, _robustness_rows,
               ("family", "severity", "navigator", "success_rate", "max_lateral_error_m", "completion", "failed_trials"),
               _robustness_figure),
    Experiment("ssm-outdoor", "mean 0.15 m, max 0.38 m", _outdoor_cases, _outdoor_rows,
               ("checkpoint", "s_m", "error_m"),
               lambda rows, p: _plot(rows, "checkpoint", ["error_m"], p, "Campus: error at 8 checkpoints",
                                     kind="bar", ylabel="m")),
)}


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _markdown(exp: Experiment, rows: list[dict], extra: dict, timing: str) -> str:
    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return "-" if not math.isfinite(v) else f"{v:.3f}"
        return "-" if v is None else str(v)

    lines = [f"# {exp.name}", "", f"Paper: {exp.paper}.", "", "| " + " | ".join(exp.columns) + " |",
             "|" + "---|" * len(exp.columns)]
    lines += ["| " + " | ".join(fmt(r.get(c)) for c in exp.columns) + " |" for r in rows]
    lines += ["", *(f"- {k}: {fmt(v)}" for k, v in extra.items()), f"- wall time: {timing}", ""]
    failed = [r for r in rows if r.get("status") == "failed"]
    if failed:
        lines += ["Failed trials:", *(f"- {r.get('case', r)}: {r.get('error')}" for r in failed), ""]
    return "\n".join(lines)


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """`KEY=VALUE` strings (a scenario key path, a TOML value: `nav.search="creep-turn"`,
    `nav.vpr.N=10`) -> {key: value}."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set {item!r}: write KEY=VALUE, e.g. --set nav.search='\"creep-turn\"' or nav.vpr.N=10")
        try:
            out[key.strip()] = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"--set {item!r}: the value is not TOML ({exc}); quote strings: "
                              f"{key.strip()}='\"{value}\"'") from None
    return out


def run_experiment(name: str, out_dir: Path = Path("results/experiments"), backend: str = "local",
                   workers: int | None = None, address: str | None = None, show_progress: bool = True,
                   overrides: dict[str, Any] | None = None) -> dict:
    """Run experiment `name` through the sweep machinery; write NAME.json, NAME.md and NAME.png.
    `overrides` ({scenario key path: value}) change every case's configuration the same way, e.g.
    the paper's lost-robot search: {"nav.search": "creep-turn", "nav.lost_score": 0.0}."""
    if name not in EXPERIMENTS:
        raise ConfigError(f"unknown experiment {name!r}: choose one of {', '.join(EXPERIMENTS)}")
    exp = EXPERIMENTS[name]
    t0 = time.perf_counter()
    cases = exp.cases()
    trials = []
    if overrides:
        cases = [Case(c.keys, _overridden(c.config, overrides)) for c in cases]
    for c in cases:
        data = scenario_to_dict(c.config)
        trials.append(Trial(trial_id(data), data, {k: v for k, v in c.keys.items()}))
    sweep = Sweep(f"experiment {name}", tuple(trials))
    folder = out_dir / name
    result = run_sweep(sweep, folder, backend=backend, workers=workers, address=address, show_progress=show_progress)
    records = [result.records.get(t.trial_id, {"status": "missing"}) for t in trials]
    dirs = [folder / "trials" / t.trial_id for t in trials]
    rows, extra = exp.rows(cases, records, dirs)
    wall = time.perf_counter() - t0
    trial_s = sum(float(r.get("timing", {}).get("wall_s", 0.0)) for r in records)
    out = {"experiment": name, "paper": exp.paper, "rows": rows, **extra, "overrides": overrides or {}, "wall_s": wall,
           "trials_resumed": result.resumed, "trials_wall_s_sum": trial_s, "commit": _commit(),
           "seeds": sorted({c.config.seed for c in cases}), "configs": [t.config for t in trials],
           "trial_ids": [t.trial_id for t in trials], "results": str(result.results_path)}
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write(out_dir / f"{name}.json", lambda f: f.write(json.dumps(out, indent=2, default=str).encode()))
    timing = (f"{wall:.0f} s on this machine ({len(trials) - result.resumed} trials run, {result.resumed} resumed "
              f"from {result.results_path.name}; the trials' own wall times sum to {trial_s:.0f} s)")
    atomic_write(out_dir / f"{name}.md", lambda f: f.write(_markdown(exp, rows, extra, timing).encode()))
    exp.figure(rows, out_dir / f"{name}.png")
    return out


def _overridden(config: TrialConfig, overrides: dict[str, Any]) -> TrialConfig:
    data = scenario_to_dict(config)
    for key, value in overrides.items():
        set_path(data, key, value, lambda m, k=key: ConfigError(f"--set {k}: {m}"))
    return scenario_from_dict(data, "--set")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="tnr experiment", description=__doc__.splitlines()[0])
    from sim.dsl_experiments import COLUMNS as DSL_EXPERIMENTS
    from sim.tune_experiments import EXPERIMENTS as TUNE_EXPERIMENTS

    p.add_argument("name", choices=sorted(EXPERIMENTS) + sorted(DSL_EXPERIMENTS) + sorted(TUNE_EXPERIMENTS)
                   + ["full-loop", "dsl", "tune", "all"],
                   help="an experiment, `dsl` (the three DSL ones, sharing one run per test route), `tune` (the "
                        "tuning agent's four), `full-loop` (SSM-Nav, the DSL diagnoser and the tuning agent in one "
                        "closed loop) or `all`")
    p.add_argument("--out", type=Path, default=Path("results/experiments"))
    p.add_argument("--backend", default="local", choices=["local", "ray"])
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--address", default=None)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="change every case's scenario field KEY (a TOML value), e.g. --set nav.vpr.N=10; "
                        "write into another --out")
    args = p.parse_args(argv)
    check_out_dir(args.out)  # before any work: a file or a read-only folder would lose a finished run
    overrides = parse_overrides(args.set)
    names = {"all": list(EXPERIMENTS) + list(DSL_EXPERIMENTS) + list(TUNE_EXPERIMENTS) + ["full-loop"],
             "dsl": list(DSL_EXPERIMENTS),
             "tune": list(TUNE_EXPERIMENTS)}.get(args.name, [args.name])
    dsl = [n for n in names if n in DSL_EXPERIMENTS]
    tune = [n for n in names if n in TUNE_EXPERIMENTS]
    if "full-loop" in names and overrides:
        raise ConfigError("--set changes SSM-Nav scenario fields; full-loop takes its configuration from "
                          "sim.full_loop.FullLoopConfig")
    if tune and overrides:
        raise ConfigError("--set changes SSM-Nav scenario fields; the tuning experiments take theirs from "
                          "sim.tune_experiments and sim.agent_training")
    for name in tune:
        run = TUNE_EXPERIMENTS[name]
        # tune-table and tune-window train missing agents: `--workers` at a time (default 2)
        takes_workers = name in ("tune-table", "tune-window") and args.workers is not None
        result = run(args.out, workers=args.workers) if takes_workers else run(args.out)
        print((args.out / f"{name}.md").read_text())
        print(f"wrote {args.out / name}.json / .md in {result.get('wall_s', 0):.0f} s")
    if dsl and overrides:
        raise ConfigError("--set changes SSM-Nav scenario fields; the DSL experiments take their configuration "
                          "from sim.dsl_experiments.DSLExperimentConfig")
    if dsl:
        from sim import dsl_experiments

        dsl_experiments.run(dsl, args.out)
        for name in dsl:
            print((args.out / f"{name}.md").read_text())
        print(f"wrote {', '.join(dsl)} (.json / .md / .png) in {args.out}")
    for name in (n for n in names if n in EXPERIMENTS):
        out = run_experiment(name, args.out, args.backend, args.workers, args.address, overrides=overrides)
        print((args.out / f"{name}.md").read_text())
        print(f"wrote {args.out / name}.json / .md / .png in {out['wall_s']:.0f} s")
    if "full-loop" in names:
        from sim import full_loop

        out = full_loop.run_experiment(args.out)
        print((args.out / "full-loop.md").read_text())
        print(f"wrote {args.out / 'full-loop'}.json / .md / .png in {out['wall_s']:.0f} s")
    return 0
