"""The user's own robot through the front door (issue 9, item 2): the `[robot]` table of a scenario,
and `tnr robot check FILE.toml`.

    [robot]
    mjcf = "my_rover.xml"                    # relative to the scenario file
    left_joints = ["fl_j", "rl_j"]           # every wheel of a side (skid steer: several)
    right_joints = ["fr_j", "rr_j"]
    left_actuators = ["fl_m", "rl_m"]        # their velocity actuators
    right_actuators = ["fr_m", "rr_m"]
    wheel_radius = 0.12
    track_width = "calibrate"                # or a number (m): the effective track
    camera_pos = [0.3, 0.0, 0.25]            # when the MJCF has no camera: where to mount one (m,
    camera_pitch_deg = 0.0                   # in the root body's frame), looking along its +x

The file is used as it is (sim.robot.prepare: its <option>, free joint and lights are dropped;
the world sets it on the ground by its lowest collision geom). A skid-steer robot turns less than
its geometric track predicts, because its wheels scrub: "calibrate" measures the effective track
on a flat floor (the sides' wheels driven at opposite speeds: track = 2 v_wheel / yaw rate).

`tnr robot check` compiles the robot, drives it through `COMMANDS` on a flat floor, prints the
achieved against the commanded (v, omega) and the wheel odometry's error, the calibrated track,
and writes a snapshot of what its camera sees.
"""
from __future__ import annotations

import argparse
import functools
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np

from nav.errors import ConfigError
from nav.types import Command, Pose2D
from sim.robot import CameraConfig, RobotSpec

COMMANDS = ((0.3, 0.0), (0.6, 0.0), (0.0, 0.5), (0.3, 0.3), (0.3, -0.3), (-0.2, 0.0))
"""The check's (v m/s, omega rad/s) commands, each held `HOLD_S` s and measured over its second half."""
HOLD_S = 4.0
TOLERANCE = (0.1, 0.03, 0.15, 0.05)
"""A command passes when |achieved - commanded| <= 10 % of |v| + 0.03 m/s and 15 % of |omega| +
0.05 rad/s, for the robot's motion and for its odometry's."""


@dataclass(frozen=True)
class RobotConfig:
    """A robot given as an MJCF file (see the module docstring). Defaults: the track calibrated, a
    camera mounted 0.3 m ahead of and 0.3 m above the root body's origin when the file has none."""

    mjcf: Path
    left_joints: tuple[str, ...]
    right_joints: tuple[str, ...]
    left_actuators: tuple[str, ...]
    right_actuators: tuple[str, ...]
    wheel_radius: float
    track_width: float | Literal["calibrate"] = "calibrate"
    camera: str | None = None
    """The MJCF's own camera, by name; None: mount one (`camera_pos`, `camera_pitch_deg`)."""
    camera_pos: tuple[float, float, float] = (0.3, 0.0, 0.3)
    camera_pitch_deg: float = 0.0
    max_wheel_speed: float = 12.0
    """Wheel-speed limit (rad/s)."""

    def __post_init__(self) -> None:
        for name in ("left_joints", "right_joints", "left_actuators", "right_actuators"):
            if not getattr(self, name):
                raise ConfigError(f"robot.{name} is empty: name at least one (the MJCF's names)")
        if not (isinstance(self.wheel_radius, (int, float)) and math.isfinite(self.wheel_radius)
                and self.wheel_radius > 0):
            raise ConfigError(f"robot.wheel_radius = {self.wheel_radius!r}: give the wheels' radius in metres (> 0)")
        if self.track_width != "calibrate" and not (isinstance(self.track_width, (int, float))
                                                     and math.isfinite(self.track_width) and self.track_width > 0):
            raise ConfigError(f"robot.track_width = {self.track_width!r}: give it in metres (> 0) or \"calibrate\"")

    def spec(self, track_width: float | None = None) -> RobotSpec:
        """The RobotSpec; the track is `track_width`, the configured one, or calibrated (cached)."""
        track = track_width if track_width is not None else (
            calibrated_track(self) if self.track_width == "calibrate" else float(self.track_width))
        return RobotSpec(Path(self.mjcf), tuple(self.left_joints), tuple(self.right_joints),
                         tuple(self.left_actuators), tuple(self.right_actuators), self.camera, float(self.wheel_radius),
                         track, self.max_wheel_speed, tuple(self.camera_pos), float(self.camera_pitch_deg))


def flat_scene():
    """An empty floor (60 m x 60 m, textured) with a light: where a robot is checked and calibrated."""
    from dm_control import mjcf

    from scenes.route import Route
    from scenes.spec import SceneSpec

    root = mjcf.RootElement(model="flat")
    root.visual.quality.shadowsize = 0
    root.visual.quality.offsamples = 0
    tex = root.asset.add("texture", name="grid", type="2d", builtin="checker", width=256, height=256,
                         rgb1=[0.55, 0.55, 0.5], rgb2=[0.35, 0.35, 0.3])
    mat = root.asset.add("material", name="grid", texture=tex, texrepeat=[30, 30])
    root.worldbody.add("geom", name="floor", type="plane", size=[30, 30, 0.1], material=mat)
    root.worldbody.add("light", name="sun", pos=[0, 0, 10], dir=[0, 0, -1], directional=True)
    for i, (x, y) in enumerate(((4, 0), (4, 2), (4, -2))):  # something for the camera snapshot
        root.worldbody.add("geom", name=f"marker{i}", type="box", size=[0.2, 0.2, 0.5], pos=[x, y, 0.5],
                           rgba=[0.8, 0.2 + 0.3 * i, 0.2, 1])
    return SceneSpec("flat", "default", root, Route(np.array([[0.0, 0.0], [1.0, 0.0]]), False), Pose2D(0.0, 0.0, 0.0))


def _measure(world, command: Command | None, wheel: tuple[float, float] | None = None) -> dict[str, float]:
    """Hold a command (or wheel speeds) for HOLD_S s; the second half's achieved and odometric v, omega."""
    if wheel is not None:
        world.set_wheel_speeds(*wheel)
    else:
        world.apply(command)
    world.advance(HOLD_S / 2)
    p0, o0, t0 = world.pose(), world.odometry.read(), world.t
    world.advance(HOLD_S / 2)
    p1, o1 = world.pose(), world.odometry.read()
    dt = world.t - t0
    d = np.array([p1.x - p0.x, p1.y - p0.y])
    heading = np.array([math.cos(p0.yaw), math.sin(p0.yaw)])
    dyaw = (p1.yaw - p0.yaw + math.pi) % (2 * math.pi) - math.pi
    return {"v": float(d @ heading) / dt, "omega": dyaw / dt,
            "odo_v": (o1.distance - o0.distance) / dt, "odo_omega": (o1.heading - o0.heading) / dt}


def _world(spec: RobotSpec, camera: CameraConfig = CameraConfig(width=160, height=120)):
    from sim.world import World

    return World(flat_scene(), robot=spec, camera=camera)


CALIBRATION_WHEEL_SPEEDS = ((-3.0, 3.0), (3.0, -3.0), (1.5, 3.5), (3.5, 1.5), (2.0, 3.0), (3.0, 2.0))
"""(left, right) wheel speeds (rad/s) the track is calibrated over: turns on the spot and arcs both ways."""


def calibrate(config: RobotConfig) -> float:
    """The effective track width (m) on a flat floor: the least-squares b of yaw rate = r (w_r -
    w_l) / b over `CALIBRATION_WHEEL_SPEEDS`, each held `HOLD_S` s (a skid-steer's b depends on
    the motion: this is its fit over turns on the spot and arcs)."""
    world = _world(config.spec(track_width=1.0))
    try:
        x, y = [], []
        for wl, wr in CALIBRATION_WHEEL_SPEEDS:
            m = _measure(world, None, (wl, wr))
            x.append(config.wheel_radius * (wr - wl))
            y.append(m["omega"])
            world.set_wheel_speeds(0.0, 0.0)
            world.advance(1.0)
    finally:
        world.close()
    x, y = np.asarray(x), np.asarray(y)
    if float(x @ y) <= 1e-6 or np.max(np.abs(y)) < 1e-3:
        raise ConfigError(f"robot {config.mjcf}: it does not turn as its sides' wheels are driven apart (yaw rates "
                          f"{np.round(y, 4).tolist()} rad/s): check the joints' sides, the actuators and their gains")
    return float(x @ x / (x @ y))


@functools.lru_cache(maxsize=16)
def calibrated_track(config: RobotConfig) -> float:
    """`calibrate`, once per configuration in a process."""
    return calibrate(config)


def check(config: RobotConfig, out: Path | None = None) -> dict:
    """Compile, calibrate (if asked), drive `COMMANDS`, snapshot; returns the report."""
    from dm_control import mjcf

    from sim.robot import prepare

    path = Path(config.mjcf)
    if not path.is_file():
        raise ConfigError(f"robot.mjcf {path} does not exist: give the path of the robot's MJCF file (relative to "
                          f"the scenario file)")
    notes = prepare(mjcf.from_path(str(path)), config.spec(track_width=1.0))
    track = calibrated_track(config) if config.track_width == "calibrate" else float(config.track_width)
    camera = CameraConfig(width=320, height=240)
    world = _world(config.spec(track_width=track), camera)
    try:
        z0 = float(world.data.qpos[world._free_q + 2])
        world.advance(1.0)
        settled = z0 - float(world.data.qpos[world._free_q + 2])
        rows = []
        for v, w in COMMANDS:
            m = _measure(world, Command(v, w))
            tv, tv0, tw, tw0 = TOLERANCE
            ok_v = abs(m["v"] - v) <= tv * abs(v) + tv0 and abs(m["odo_v"] - m["v"]) <= tv * abs(v) + tv0
            ok_w = abs(m["omega"] - w) <= tw * abs(w) + tw0 and abs(m["odo_omega"] - m["omega"]) <= tw * abs(w) + tw0
            rows.append({"v_cmd": v, "omega_cmd": w, **m, "pass": bool(ok_v and ok_w)})
            world.apply(Command(0.0, 0.0))
            world.advance(1.0)
        world.reset(Pose2D(0.0, 0.0, 0.0))
        rgb, _ = world.render()
    finally:
        world.close()
    report = {"mjcf": str(path), "notes": notes, "track_width_m": track,
              "calibrated": config.track_width == "calibrate", "sank_m": settled, "rows": rows,
              "pass": all(r["pass"] for r in rows)}
    if out is not None:
        import cv2

        from nav.atomic import atomic_write

        ok, png = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        atomic_write(out / "camera.png", lambda f: f.write(png.tobytes()))
        report["snapshot"] = str(out / "camera.png")
    return report


def load_robot(path: Path) -> RobotConfig:
    """The `[robot]` table of a TOML file (a scenario, or a file with only that table), its mjcf
    path taken relative to the file."""
    from sim.scenario import from_data, read_toml

    data = read_toml(path)
    if "robot" not in data:
        raise ConfigError(f"{path}: no [robot] table: see `sim.robot_check` for its keys")
    config = from_data(RobotConfig, data["robot"], str(path), ("robot",))
    return resolve(config, path)


def resolve(config: RobotConfig, scenario_path: Path) -> RobotConfig:
    """`config` with its mjcf path taken relative to the scenario file (when it is relative)."""
    p = Path(config.mjcf)
    return config if p.is_absolute() else replace(config, mjcf=(Path(scenario_path).parent / p))


def main(argv: list[str]) -> int:
    from nav.atomic import check_out_dir
    from rich.console import Console
    from rich.table import Table

    p = argparse.ArgumentParser(prog="tnr robot", description="check a robot given as MJCF ([robot] in a TOML file)")
    p.add_argument("which", choices=["check"])
    p.add_argument("file", type=Path, help="a TOML file with a [robot] table (a scenario file will do)")
    p.add_argument("--out", type=Path, default=Path("results/robot-check"))
    args = p.parse_args(argv)
    out = check_out_dir(args.out)
    config = load_robot(args.file)
    report = check(config, out)
    c = Console()
    for note in report["notes"]:
        c.print(f"  {note}")
    c.print(f"track width: {report['track_width_m']:.3f} m ({'calibrated' if report['calibrated'] else 'as given'}); "
            f"settled {report['sank_m'] * 100:+.1f} cm in its first second on the ground")
    t = Table(title=f"tnr robot check {args.file}: commanded vs achieved (flat floor, second half of {HOLD_S:g} s)")
    for col in ("v cmd", "v", "odo v", "omega cmd", "omega", "odo omega", ""):
        t.add_column(col, justify="right")
    for r in report["rows"]:
        t.add_row(f"{r['v_cmd']:.2f}", f"{r['v']:.3f}", f"{r['odo_v']:.3f}", f"{r['omega_cmd']:.2f}",
                  f"{r['omega']:.3f}", f"{r['odo_omega']:.3f}", "ok" if r["pass"] else "FAIL")
    c.print(t)
    c.print(f"camera snapshot: {report['snapshot']}; {'PASS' if report['pass'] else 'FAIL'}")
    return 0 if report["pass"] else 1
