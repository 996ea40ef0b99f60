"""All three systems in one closed loop (issue 8, item 7): SSM-Nav repeats a district route in the
test domain while the DSL diagnoser watches, on three visual odometries side by side.

The robot is taught the route in the training domain (no shift) and repeats it with SSM-Nav in
the test domain (`sim.dsl_data.TEST_DOMAIN`, or the config's shifts). Three DSL observers watch the
same repeat drive, each on its own VO and all on the same frames and the same place classifier:

  * ``deepvo``: the shipped DeepVO (frames area-resized to its 160 x 120);
  * ``orb-default``: the ORB VO (nav.vo) with ORB-SLAM3's fixed defaults (1.2, 8, 0.89);
  * ``orb-agent``: the same ORB VO retuned every window by the shipped Mamba-DQN agent
    (sim.tuning.AgentTunedVO; window as in the agent's manifest).

What each system is given (the table states it too): SSM-Nav its 160 x 120 auto-exposed camera at
5 Hz, as in every SSM-Nav experiment; the observers the DSL networks' camera (320 x 240, 45 deg,
raw renders) with metric depth, at 4 Hz, rendered from the same camera body between SSM-Nav's
decisions (`RepeatConfig.observe_hz`). The drive runs at 1 m/s (SSM-Nav's `v_max` and the teach
cruise): the speed the DSL sessions were recorded at, so a 4 Hz frame comes every ~0.25 m as
DeepVO was trained; SSM-Nav's paper speed (0.35 m/s, indoors) would give DeepVO three times
shorter steps than it ever saw. Observers never steer, so all three rows share one drive: their
`lateral_max_m` and `completion` are the navigator's, the same in each row.

`tnr experiment full-loop` runs the whole of test-1 (1150 m, every shifted cell of the test
domain); `make demo` runs `DEMO`, a short stretch of it.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from nav.atomic import atomic_write
from nav.dsl import DSLConfig, DSLObserver
from nav.errors import ConfigError
from nav.ssm_nav import SSMNavConfig
from nav.types import Frame, Pose2D
from nav.vo import ORBVO, ORBVOConfig
from sim import metrics
from sim.closed_loop import RepeatConfig, _check_positive
from sim.dsl_data import SCENE, SESSION, TEST_DOMAIN, true_shifted_cells
from sim.dsl_experiments import (EXPERIMENT_DIAGNOSIS, RouteRun, _for_vo, dead_reckoning, path_rows, region_rows,
                                 vanilla_path)
from sim.perturb.outdoor import CellShift
from sim.robot import CAMERA_MOUNT, CameraConfig
from sim.teach import TeachConfig

VOS = ("deepvo", "orb-default", "orb-agent")
"""The DSL observers' visual odometries, one table row each."""


@dataclass(frozen=True)
class FullLoopConfig:
    """The full loop's route, domains, rates and cameras. Defaults: all of district test-1 (1150 m),
    taught in the training domain, repeated in `TEST_DOMAIN` at 1 m/s; see the module docstring."""

    route: str = "test-1"
    """A district route (scenes.district variants)."""
    stretch_m: tuple[float, float] | None = None
    """Drive only this stretch of the route (start, end arc length, m), as an open route starting
    at its start; None (default): the whole route."""
    shifts: tuple[CellShift, ...] = TEST_DOMAIN
    """The repeat's domain shifts (the teach has none)."""
    speed: float = 1.0
    """SSM-Nav's `v_max` and the teach cruise (m/s): the DSL sessions' speed (sim.dsl_data.SESSION)."""
    teach_spacing: float = 0.5
    """SSM-Nav's keyframe spacing (m): at 1 m/s, one keyframe per 0.5 s of driving."""
    camera: CameraConfig = field(default_factory=lambda: CameraConfig(width=160, height=120, fovy_deg=45.0,
                                                                      auto_exposure=True))
    """SSM-Nav's camera: that of every SSM-Nav trial (sim.trial.TrialConfig)."""
    control_hz: float = 5.0
    """SSM-Nav's decision rate (Hz; sim.closed_loop.RepeatConfig's default)."""
    observer_camera: CameraConfig = field(default_factory=lambda: replace(SESSION.camera, depth=True))
    """The observers' camera: the DSL networks' (SESSION's), with depth for the ORB VO."""
    observe_hz: float = SESSION.rate_hz
    """The observers' frame rate (Hz): the DSL sessions' 4 Hz."""
    timeout_factor: float = 3.0
    """The repeat's timeout, a multiple of the route's length at `speed`."""
    give_up_s: float = 60.0
    """A safety driver takes over once SSM-Nav has been unlocalised this long (s)..."""
    takeover_m: float = 30.0
    """... and drives it back to the taught path and this far along it (one place cell), then hands
    back (`RepeatConfig.takeover_m`): so the diagnoser sees the whole route however often the
    navigator is lost, and the rows count the takeovers and the share of the route SSM-Nav drove."""
    dsl: DSLConfig = field(default_factory=lambda: DSLConfig(diagnosis=EXPERIMENT_DIAGNOSIS, gate_updates=True))
    """The diagnoser (the DSL experiments')."""
    vos: tuple[str, ...] = VOS
    """Which observers run (a subset of `VOS`)."""
    seed: int = 0

    def __post_init__(self) -> None:
        unknown = [v for v in self.vos if v not in VOS]
        if unknown or not self.vos:
            raise ConfigError(f"FullLoopConfig.vos = {self.vos!r}: choose one or more of {', '.join(VOS)}")
        if self.stretch_m is not None:
            a, b = self.stretch_m
            if not (np.isfinite(a) and np.isfinite(b) and 0 <= a < b):
                raise ConfigError(f"FullLoopConfig.stretch_m = {self.stretch_m!r}: give (start, end) in metres "
                                  f"along the route, 0 <= start < end")
        for name in ("speed", "teach_spacing", "control_hz", "observe_hz", "timeout_factor", "give_up_s", "takeover_m"):
            _check_positive(f"FullLoopConfig.{name}", getattr(self, name))


DEMO = FullLoopConfig(stretch_m=(290.0, 420.0), vos=("orb-default", "orb-agent"))
"""`make demo`'s short shifted stretch of test-1: 130 m through cells 22 (dusk), 14, 13 (fallen
leaves, autumn trees) and 21, with the DSL diagnoser on the ORB VO with its defaults and retuned
by the agent (DeepVO is in the experiment). Chosen because SSM-Nav completes it: on the stretch
before it (235-400 m) it lost itself looking into cell 30 (trees, hedges and cars removed), and on
555-725 m in cell 19 (construction sites, cars added); measured, see the issue 8 note."""


def scene_spec(config: FullLoopConfig):
    """The district built for the config's route, cut to its stretch (the robot's start at the
    stretch's start, facing along it)."""
    import scenes
    from scenes.route import Route

    spec = scenes.build(SCENE, config.route)
    if config.stretch_m is not None:
        full = spec.route
        a, b = config.stretch_m
        if b > full.length:
            raise ConfigError(f"FullLoopConfig.stretch_m ends at {b} m, but route {config.route!r} is "
                              f"{full.length:.0f} m long: end the stretch inside it")
        x, y = full.point_at(a)
        spec.route = Route(full.point_at(np.arange(a, b, 0.5)), closed=False)
        spec.start = Pose2D(float(x), float(y), float(full.heading_at(a)))
    return spec


class _Timed:
    """An observer wrapper that keeps each frame's wall time (ms) without the shared classifier's,
    so the rows can say what each VO and its EKF cost."""

    def __init__(self, observer, classifier: "_SharedClassifier") -> None:
        self.observer, self.classifier, self.ms = observer, classifier, []

    def observe(self, frame: Frame) -> None:
        t0, c0 = time.perf_counter(), self.classifier.total_ms
        self.observer.observe(frame)
        self.ms.append((time.perf_counter() - t0) * 1e3 - (self.classifier.total_ms - c0))

    def telemetry(self) -> dict[str, Any]:
        return self.observer.telemetry()

    def finish(self) -> dict[str, Any]:
        return self.observer.finish()


class _SharedClassifier:
    """The place classifier once per frame, however many observers ask (they see the same frame)."""

    def __init__(self, vpc) -> None:
        self.vpc, self._frame, self._out = vpc, None, None
        self.cells: list[int] = []
        self.ms: list[float] = []
        self.total_ms = 0.0

    def __call__(self, frame: Frame):
        if frame is not self._frame:
            t0 = time.perf_counter()
            self._frame, self._out = frame, self.vpc(frame.image)
            self.cells.append(int(self._out[0]))
            self.ms.append((time.perf_counter() - t0) * 1e3)
            self.total_ms += self.ms[-1]
        return self._out


def observers(config: FullLoopConfig, intrinsics, grid, start: np.ndarray):
    """The DSL observers (by VO name, wrapped to time them), the shared classifier and the online
    agent-tuned VO (None unless "orb-agent" runs)."""
    from models import agents, deepvo, place_classifier

    cam = config.observer_camera
    vpc = place_classifier.load_default(grid=grid, workspace=SCENE, image_size=(cam.width, cam.height))
    classify = _SharedClassifier(vpc)
    base = ORBVOConfig(mount_xyz=CAMERA_MOUNT)
    out, tuned = {}, None
    for name in config.vos:
        if name == "deepvo":
            net = deepvo.load_default(workspace=SCENE)
            net.reset()

            def read_vo(frame: Frame, net=net):
                return net(_for_vo(net, frame.image))
        elif name == "orb-default":
            read_vo = ORBVO(intrinsics, base)
        else:
            from sim.tuning import AgentTunedVO

            agent, section = agents.load_default()
            tuned = read_vo = AgentTunedVO(intrinsics, agent, window=int(section["window"]), base=base)
        out[name] = _Timed(DSLObserver(read_vo, classify, vpc.table, grid, start, config.dsl), classify)
    return out, classify, tuned, vpc


def run(config: FullLoopConfig = FullLoopConfig(), show_progress: bool = True) -> dict[str, Any]:
    """Teach in the training domain, repeat in the test domain with the DSL observers watching;
    the rows (one per VO) and everything the figure needs."""
    from models.features import load_default
    from sim.closed_loop import repeat
    from sim.navigators import make_navigator
    from sim.teach import taught_path, teach
    from sim.trial import TrialConfig
    from sim.world import World

    t_start = time.perf_counter()
    spec = scene_spec(config)
    grid = spec.cells
    pursuit = replace(SESSION.pursuit, speed=config.speed)
    trial = TrialConfig(scene=SCENE, variant=config.route, camera=config.camera, seed=config.seed,
                        nav=SSMNavConfig(v_max=config.speed),
                        teach=TeachConfig(spacing=config.teach_spacing, pursuit=pursuit,
                                          timeout_s=config.timeout_factor * spec.route.length / config.speed),
                        repeat=RepeatConfig(laps=1, control_hz=config.control_hz, nominal_speed=config.speed,
                                            timeout_factor=config.timeout_factor, observe_hz=config.observe_hz,
                                            give_up_s=config.give_up_s, takeover_m=config.takeover_m,
                                            takeover_pursuit=pursuit))
    for shift in config.shifts:
        shift.check(spec)
    extractor = load_default(image_size=(config.camera.width, config.camera.height))
    world = World(spec, camera=config.camera, seed=config.seed)
    try:
        taught = teach(world, extractor, trial.teach, show_progress)
    finally:
        world.close()
    teach_s = time.perf_counter() - t_start
    world = World(scene_spec(config), camera=config.camera, seed=config.seed + 1,
                  perturbations=config.shifts, observer_camera=config.observer_camera)
    try:
        p0 = world.pose()
        obs, classify, tuned, vpc = observers(config, world.observer_intrinsics, grid, np.array([p0.x, p0.y, p0.yaw]))
        nav = make_navigator(trial, extractor, world)
        nav.start(taught.teach_map)
        path, _ = taught_path(taught.teach_map)
        t0 = time.perf_counter()
        log = repeat(world, nav, path, trial.repeat, show_progress, obs)
        repeat_s = time.perf_counter() - t0
    finally:
        world.close()
    a = log.arrays()
    lateral = metrics.lateral_errors(path, a["gt"][:, :2])
    lateral_nav = lateral[~a["takeover"]]  # the safety driver's steps are not the navigator's error
    goal = path.length - 0.05 if not path.closed else path.length
    completion = float(np.clip(log.final_progress / goal, 0.0, 1.0))
    driven_by_safety = sum(t["progress_end"] - t["progress_start"] for t in log.takeovers)
    autonomy = float(np.clip(1.0 - driven_by_safety / goal, 0.0, 1.0))
    gt = np.asarray(log.observed_gt, dtype=float)
    shifted_true = (true_shifted_cells(config.shifts, grid, config.route) if config.shifts
                    else np.zeros(grid.n_cells, bool))
    true_cell = grid.cell_of(gt[:, :2])
    visited = np.zeros(grid.n_cells, bool)
    visited[true_cell[true_cell >= 0]] = True
    runs: dict[str, RouteRun] = {}
    rows = []
    for name, o in obs.items():
        out = log.observer_outputs[name]
        r = RouteRun(config.route, gt, out, np.asarray(classify.cells), true_cell, shifted_true, visited, 0.0)
        runs[name] = r
        p = path_rows([r])[0]
        reg = region_rows([r], config.dsl.diagnosis)[0]
        inc = out["vo_increment"]
        rows.append({
            "vo": name, "lateral_max_m": float(np.max(lateral_nav)) if len(lateral_nav) else float("nan"),
            "completion": completion, "takeovers": len(log.takeovers), "autonomy": autonomy, "ekf_ate_vanilla_m": p["ate_vanilla_m"], "ekf_ate_dsl_m": p["ate_dsl_m"],
            "vo_only_ate_m": p["ate_vo_only_m"], "dsl_precision": reg["precision"], "dsl_recall": reg["recall"],
            "cells_found": reg["cells_found"], "cells_shifted": reg["cells_shifted"],
            "vo_tracked": float(np.mean(np.all(np.isfinite(inc[1:]), axis=1))) if len(inc) > 1 else float("nan"),
            "observer_ms_median": float(np.median(o.ms)) if o.ms else float("nan"),
        })
    agent = None
    if tuned is not None:
        from nav.vo import ACTIONS

        picked = [ACTIONS.params(i) for i in tuned.actions]
        agent = {"window": tuned.window, "n_windows": len(tuned.actions),
                 "actions": [{"scale_factor": round(float(s), 3), "n_levels": int(n), "ratio": round(float(q), 3)}
                             for s, n, q in picked]}
    return {
        "rows": rows, "runs": runs, "path": path, "gt": a["gt"], "lateral": lateral, "agent": agent,
        "grid": grid, "gave_up": log.gave_up, "timed_out": log.timed_out, "route_length_m": path.length,
        "takeovers": log.takeovers, "takeover": a["takeover"],
        "keyframes": len(taught.teach_map), "teach_s": teach_s, "repeat_s": repeat_s,
        "observer_frames": len(gt), "wall_s": time.perf_counter() - t_start,
        "given": given(config), "classifier": vpc.identity,
        "classifier_ms_median": float(np.median(classify.ms)) if classify.ms else float("nan"),
    }


def given(config: FullLoopConfig) -> list[dict[str, Any]]:
    """What each system was given: camera, rate, and what it sees (the comparison's fairness note)."""
    c, o = config.camera, config.observer_camera
    return [
        {"system": "SSM-Nav (drives)", "camera": f"{c.width}x{c.height}, {c.fovy_deg:g} deg, auto exposure"
         if c.auto_exposure else f"{c.width}x{c.height}, {c.fovy_deg:g} deg", "rate_hz": config.control_hz,
         "sees": "image, wheel odometry, time; taught in the training domain"},
        *({"system": f"DSL on {v}", "camera": f"{o.width}x{o.height}, {o.fovy_deg:g} deg, raw"
           + (", depth" if v != "deepvo" else " (area-resized to DeepVO's 160x120)"),
           "rate_hz": config.observe_hz,
           "sees": {"deepvo": "DeepVO (shipped) + place classifier (shipped)",
                    "orb-default": "ORB VO, ORB-SLAM3 defaults (1.2, 8, 0.89) + place classifier",
                    "orb-agent": "ORB VO retuned each window by Mamba-DQN (shipped) + place classifier"}[v]}
          for v in config.vos),
    ]


# --- figure and report ----------------------------------------------------------------------------

def figure(result: dict[str, Any], path: Path, title: str) -> None:
    """One panel per VO over the district's plan: the DSL map (each cell's faulty fraction; thick
    outline: declared shifted; red dashes: truly shifted), the taught route, SSM-Nav's path and the
    EKF paths (vanilla and with DSL)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    runs, grid = result["runs"], result["grid"]
    fig, axes = plt.subplots(1, len(runs), figsize=(6.2 * len(runs), 5.4), squeeze=False)
    gt = result["gt"]
    pts = np.vstack([result["path"].point_at(np.linspace(0, result["path"].length, 400)), gt[:, :2]])
    lo, hi = pts.min(axis=0) - 20, pts.max(axis=0) + 20
    for ax, (name, r) in zip(axes[0], runs.items()):
        m = r.out["map"]
        for c in range(grid.n_cells):
            x0, y0, x1, y1 = grid.rect(c)
            f = m.fraction[c]
            colour = (0.93, 0.93, 0.93) if not np.isfinite(f) else plt.cm.Reds(0.15 + 0.7 * float(f))
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=colour, edgecolor="grey", lw=0.4))
            if r.shifted_true[c]:
                ax.add_patch(Rectangle((x0 + 1.5, y0 + 1.5), x1 - x0 - 3, y1 - y0 - 3, fill=False, edgecolor="tab:red",
                                       lw=1.2, ls="--"))
            if m.shifted[c]:
                ax.add_patch(Rectangle((x0 + 0.5, y0 + 0.5), x1 - x0 - 1, y1 - y0 - 1, fill=False, edgecolor="k",
                                       lw=2.0))
        ax.plot(*result["path"].point_at(np.linspace(0, result["path"].length, 800)).T, "-", color="0.6", lw=3,
                label="taught route")
        nav_xy, safety_xy = gt[:, :2].copy(), gt[:, :2].copy()
        nav_xy[result["takeover"]] = np.nan
        safety_xy[~result["takeover"]] = np.nan
        ax.plot(*nav_xy.T, "k-", lw=0.9, label="SSM-Nav's path")
        if result["takeover"].any():
            ax.plot(*safety_xy.T, "-", color="tab:purple", lw=1.6, label="safety driver (SSM-Nav lost)")
        ax.plot(*dead_reckoning(r)[:, :2].T, ":", color="tab:grey", lw=0.8, label="VO alone")
        ax.plot(*vanilla_path(r)[:, :2].T, "-", color="tab:orange", lw=0.9, label="EKF, vanilla")
        ax.plot(*r.out["with_dsl_x"][:, :2].T, "-", color="tab:blue", lw=0.9, label="EKF, with DSL")
        row = next(x for x in result["rows"] if x["vo"] == name)
        ax.set_title(f"DSL on {name}: ATE vanilla {row['ekf_ate_vanilla_m']:.1f} m, with DSL "
                     f"{row['ekf_ate_dsl_m']:.1f} m\nmap precision {row['dsl_precision']:.2f}, recall "
                     f"{row['dsl_recall']:.2f} (black: declared shifted; red dashes: shifted)", fontsize=8)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.legend(fontsize=6, loc="best")
    fig.suptitle(title, fontsize=10)
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110, bbox_inches="tight"))
    plt.close(fig)


COLUMNS = ["vo", "lateral_max_m", "completion", "takeovers", "autonomy", "ekf_ate_vanilla_m", "ekf_ate_dsl_m", "vo_only_ate_m",
           "dsl_precision", "dsl_recall", "vo_tracked", "observer_ms_median"]


def summary(result: dict[str, Any], config: FullLoopConfig) -> dict[str, Any]:
    """The JSON-able part of a result (no arrays)."""
    from sim.scenario import to_data

    keep = ("rows", "agent", "gave_up", "timed_out", "takeovers", "route_length_m", "keyframes", "teach_s", "repeat_s",
            "observer_frames", "wall_s", "given", "classifier", "classifier_ms_median")
    out = {k: result[k] for k in keep}
    out["config"] = to_data(config)
    return out


def markdown(result: dict[str, Any], config: FullLoopConfig) -> str:
    def fmt(v):
        return f"{v:.3f}" if isinstance(v, float) else str(v)

    lines = [f"# full-loop: SSM-Nav repeating district {config.route}"
             + (f" {config.stretch_m[0]:g}-{config.stretch_m[1]:g} m" if config.stretch_m else "")
             + " in the test domain, the DSL diagnoser on three VOs", "",
             f"Route {result['route_length_m']:.0f} m, {result['keyframes']} keyframes; "
             f"{result['observer_frames']} observer frames; timed out: {result['timed_out']}; wall "
             f"{result['wall_s']:.0f} s. SSM-Nav was lost for {config.give_up_s:g} s "
             f"{len(result['takeovers'])} times; each time a safety driver drove it {config.takeover_m:g} m on"
             + (" (at " + ", ".join(f"{t['progress_start']:.0f}" for t in result["takeovers"]) + " m)"
                if result["takeovers"] else "") + "; `autonomy` is the share of the route SSM-Nav drove. "
             "lateral_max_m and completion are the drive's, the same in every row; observer_ms_median is "
             f"each VO and its EKF per frame, beside the shared place classifier's "
             f"{result['classifier_ms_median']:.1f} ms.", "",
             "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(fmt(r[c]) for c in COLUMNS) + " |" for r in result["rows"]]
    lines += ["", "What each was given:", "", "| system | camera | rate_hz | sees |", "|---|---|---|---|"]
    lines += [f"| {g['system']} | {g['camera']} | {g['rate_hz']:g} | {g['sees']} |" for g in result["given"]]
    if result["agent"]:
        acts = result["agent"]["actions"]
        lines += ["", f"The agent picked {len(acts)} window settings (window {result['agent']['window']} frames); "
                  f"first: {acts[0]}, last: {acts[-1]}."]
    return "\n".join(lines) + "\n"


def run_experiment(out_dir: Path = Path("results/experiments"), config: FullLoopConfig = FullLoopConfig(),
                   show_progress: bool = True) -> dict[str, Any]:
    """`tnr experiment full-loop`: writes full-loop.json / .md / .png into `out_dir`."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(f"--out {out_dir} is a file: give a directory for full-loop.json / .md / .png")
    out_dir.mkdir(parents=True, exist_ok=True)
    result = run(config, show_progress)
    data = summary(result, config)
    data["experiment"] = "full-loop"
    atomic_write(out_dir / "full-loop.json", lambda f: f.write(json.dumps(data, indent=1, default=str).encode()))
    atomic_write(out_dir / "full-loop.md", lambda f: f.write(markdown(result, config).encode()))
    figure(result, out_dir / "full-loop.png", f"full loop: SSM-Nav on district {config.route} (test domain), "
                                              f"DSL on each VO")
    return data


# --- the main job's part (make demo) ---------------------------------------------------------------

def demo_sections(result: dict[str, Any], config: FullLoopConfig = DEMO) -> dict[str, Any]:
    """summary.json's "diagnoser" and "agent" sections from a full-loop run (`make demo`)."""
    rows = {r["vo"]: r for r in result["rows"]}
    drive = {"route": config.route, "stretch_m": list(config.stretch_m or (0.0, result["route_length_m"])),
             "completion": result["rows"][0]["completion"], "lateral_max_m": result["rows"][0]["lateral_max_m"],
             "gave_up": result["gave_up"], "takeovers": len(result["takeovers"]),
             "observer_frames": result["observer_frames"],
             "wall_s": result["wall_s"]}
    diag = {**drive, "cells_shifted": result["rows"][0]["cells_shifted"],
            "per_vo": {name: {k: r[k] for k in ("ekf_ate_vanilla_m", "ekf_ate_dsl_m", "dsl_precision", "dsl_recall",
                                                "cells_found")} for name, r in rows.items()}}
    agent = None
    if result["agent"] is not None:
        agent = {**result["agent"],
                 "vo_only_ate_m": {name: r["vo_only_ate_m"] for name, r in rows.items() if name.startswith("orb")},
                 "vo_ms_per_frame": {name: r["observer_ms_median"] for name, r in rows.items()
                                     if name.startswith("orb")}}
    return {"diagnoser": diag, "agent": agent}


def demo_table(result: dict[str, Any], config: FullLoopConfig = DEMO):
    """A rich table of the full loop's rows for the terminal."""
    from rich.table import Table

    a, b = config.stretch_m or (0.0, result["route_length_m"])
    t = Table(title=f"SSM-Nav + DSL diagnoser + tuning agent: district {config.route} {a:g}-{b:g} m, test domain "
                    f"(completion {result['rows'][0]['completion']:.2f}, max lateral "
                    f"{result['rows'][0]['lateral_max_m']:.2f} m)")
    for col in ("DSL on", "VO", "EKF", "EKF+DSL", "prec.", "recall", "found / shifted"):
        t.add_column(col, justify="right", no_wrap=True)
    for r in result["rows"]:
        t.add_row(r["vo"], f"{r['vo_only_ate_m']:.2f}", f"{r['ekf_ate_vanilla_m']:.2f}", f"{r['ekf_ate_dsl_m']:.2f}",
                  f"{r['dsl_precision']:.2f}", f"{r['dsl_recall']:.2f}",
                  f"{' '.join(map(str, r['cells_found'])) or '-'} / {' '.join(map(str, r['cells_shifted'])) or '-'}")
    t.caption = ("VO, EKF, EKF+DSL: ATE (m, aligned RMSE) of the VO alone, the vanilla EKF and the EKF with DSL; "
                 "prec. / recall: the DSL map's shifted cells against the truly shifted ones")
    return t
