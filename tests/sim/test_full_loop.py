"""All three systems in one closed loop on a short route: SSM-Nav repeats 40 m of district test-1
(from 290 m: the dusk cell 22 of the test domain, into cell 14) that it was taught in the training
domain, while the DSL diagnoser watches on DeepVO, on the ORB VO with its defaults and on the ORB
VO the shipped agent retunes every 30 frames. Also: the observers' own camera and rate
(`World(observer_camera=...)`, `RepeatConfig.observe_hz`) leave the navigator's drive alone."""
from dataclasses import replace

import numpy as np
import pytest

import scenes
from nav.errors import ConfigError
from nav.types import Command
from sim.closed_loop import RepeatConfig
from sim.full_loop import COLUMNS, VOS, FullLoopConfig, run
from sim.robot import CameraConfig
from sim.world import World

STRETCH = (290.0, 330.0)


@pytest.fixture(scope="module")
def result():
    return run(FullLoopConfig(stretch_m=STRETCH), show_progress=False)


def test_the_robot_completes_the_stretch_and_every_vo_has_its_row(result):
    rows = {r["vo"]: r for r in result["rows"]}
    assert list(rows) == list(VOS)
    assert not result["gave_up"] and not result["timed_out"]
    for r in rows.values():
        assert set(COLUMNS) <= set(r)
        assert r["completion"] >= 0.95  # the drive is shared: the same in every row
        assert r["takeovers"] == 0 and r["autonomy"] == 1.0  # SSM-Nav drove all of it
        assert r["lateral_max_m"] < 0.5
        for k in ("ekf_ate_vanilla_m", "ekf_ate_dsl_m", "vo_only_ate_m"):
            assert np.isfinite(r[k]) and r[k] < 10.0  # 40 m from a known start: metres, not tens of metres
        assert r["vo_tracked"] >= 0.9
        assert 0.0 <= r["dsl_precision"] <= 1.0 and 0.0 <= r["dsl_recall"] <= 1.0


def test_the_observers_saw_their_own_frames_at_4_hz(result):
    gt = result["gt"]
    drive_s = len(gt) / 5.0  # SSM-Nav's decisions at 5 Hz
    assert result["observer_frames"] == pytest.approx(4.0 * drive_s, abs=2)
    for r in result["runs"].values():
        assert len(r.out["vo_increment"]) == result["observer_frames"]


def test_the_agent_retuned_the_vo_every_window(result):
    agent = result["agent"]
    n = result["observer_frames"]
    assert agent["window"] == 30
    assert agent["n_windows"] == 1 + (n - 1) // 30  # the first window's pick, then one per full window
    assert len({tuple(a.values()) for a in agent["actions"]}) >= 2  # it does change its settings


def _drive(observers, observe_hz, observer_camera):
    cam = CameraConfig(width=64, height=48, fovy_deg=45.0)
    world = World(scenes.build("lab"), camera=cam, observer_camera=observer_camera)

    class Nav:
        def __init__(self):
            self.frames = []

        def step(self, frame):
            self.frames.append((frame.image.shape, frame.odom.d_distance))
            return Command(0.3, 0.2)

        def telemetry(self):
            return {}

    class Watch:
        def __init__(self):
            self.frames = []

        def observe(self, frame):
            self.frames.append((frame.t, frame.image.shape, frame.depth is not None, frame.odom.d_distance))

        def telemetry(self):
            return {}

        def finish(self):
            return {}

    from scenes.route import Route
    from sim.closed_loop import repeat

    nav, watch = Nav(), Watch()
    path = Route(np.array([[0.0, 0.0], [100.0, 0.0]]), closed=False)
    log = repeat(world, nav, path, RepeatConfig(laps=1, control_hz=5.0, timeout_factor=1.0, nominal_speed=50.0,
                                                observe_hz=observe_hz),
                 show_progress=False, observers={"w": watch} if observers else None)
    world.close()
    return np.asarray(log.gt), nav.frames, watch.frames, log


def test_observers_at_their_own_rate_and_camera_leave_the_drive_alone():
    obs_cam = CameraConfig(width=96, height=72, fovy_deg=45.0, depth=True)
    gt0, nav0, _, _ = _drive(False, None, obs_cam)
    gt1, nav1, seen, log = _drive(True, 4.0, obs_cam)
    np.testing.assert_allclose(gt1, gt0, atol=1e-9)  # the same physics: steps only split
    assert [f[0] for f in nav1] == [f[0] for f in nav0] == [(48, 64, 3)] * len(nav0)
    np.testing.assert_allclose([f[1] for f in nav1], [f[1] for f in nav0], atol=1e-9)  # odometry increments intact
    t = np.array([f[0] for f in seen])
    np.testing.assert_allclose(np.diff(t), 0.25, atol=1e-9)
    assert all(f[1] == (72, 96, 3) and f[2] for f in seen)
    # the observers' odometry increments run from their previous frame: they add up to the distance driven
    assert sum(f[3] for f in seen) == pytest.approx(sum(f[1] for f in nav1[:-1]), rel=0.1)
    assert len(log.observed_gt) == len(seen)


def test_bad_full_loop_settings_are_refused():
    with pytest.raises(ConfigError, match="vos"):
        FullLoopConfig(vos=("orb-fancy",))
    with pytest.raises(ConfigError, match="stretch_m"):
        FullLoopConfig(stretch_m=(50.0, 10.0))
    with pytest.raises(ConfigError, match="observe_hz"):
        FullLoopConfig(observe_hz=float("nan"))
    with pytest.raises(ConfigError, match="observe_hz"):
        _drive(True, 0.0, None)
    with pytest.raises(ConfigError, match="ends at"):
        from sim.full_loop import scene_spec

        scene_spec(replace(FullLoopConfig(), stretch_m=(0.0, 5000.0)))


def test_a_navigator_lost_for_give_up_s_stops_the_run_as_not_completed():
    from scenes.route import Route
    from sim.closed_loop import repeat

    class Lost:
        def step(self, frame):
            return Command(0.0, 0.3)

        def telemetry(self):
            return {"localised": False}

    world = World(scenes.build("lab"), camera=CameraConfig(width=64, height=48, fovy_deg=45.0))
    path = Route(np.array([[0.0, 0.0], [100.0, 0.0]]), closed=False)
    log = repeat(world, Lost(), path, RepeatConfig(laps=1, give_up_s=3.0), show_progress=False)
    world.close()
    assert log.gave_up and not log.timed_out
    assert log.t[-1] == pytest.approx(3.0, abs=0.21)  # one decision period (0.2 s) of slack


def test_a_safety_driver_takes_over_a_lost_navigator_and_hands_back():
    from scenes.route import Route
    from sim.closed_loop import repeat
    from sim.teleop import PursuitConfig

    class LostAfterwards:
        """Drives straight, reports itself lost from t = 2 s until it has seen a frame after a takeover."""

        def __init__(self):
            self.t, self.gap = [], False

        def step(self, frame):
            self.gap = self.gap or (len(self.t) > 0 and frame.t - self.t[-1] > 0.5)
            self.t.append(frame.t)
            return Command(0.3, 0.0)

        def telemetry(self):
            return {"localised": self.t[-1] < 1.9 or self.gap}  # lost from the frame at 2.0 s

    world = World(scenes.build("lab"), camera=CameraConfig(width=64, height=48, fovy_deg=45.0))
    p = world.pose()
    ahead = np.array([np.cos(p.yaw), np.sin(p.yaw)])
    path = Route(np.array([[p.x, p.y], [p.x, p.y] + 4.0 * ahead]), closed=False)
    nav = LostAfterwards()
    log = repeat(world, nav, path, RepeatConfig(laps=1, give_up_s=1.0, takeover_m=1.0, timeout_factor=3.0,
                                                takeover_pursuit=PursuitConfig(speed=0.3)),
                 show_progress=False)
    world.close()
    assert len(log.takeovers) == 1 and not log.gave_up and not log.timed_out
    t = log.takeovers[0]
    assert t["t_start"] == pytest.approx(3.0, abs=0.21)  # lost from 2 s, for give_up_s = 1 s (+ one period)
    assert t["progress_end"] - t["progress_start"] == pytest.approx(1.0, abs=0.1)
    assert nav.gap  # it was handed back, and saw frames again
    assert "safety" in log.driver and log.driver[-1] == "navigator"
    assert log.final_progress >= 4.0 - 0.06
