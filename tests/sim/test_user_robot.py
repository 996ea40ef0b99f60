"""The user's own robot through the front door (issue 9, item 2): a four-wheel skid-steer MJCF
that is not Husky-shaped (its origin 0.3 m above the ground, its own <option>, free joint and
light, no camera) is taken as it is: `tnr robot check` passes, one RobotSpec builds two Worlds,
it stands on the ground, and a short teach and repeat in the lab completes with it."""
import numpy as np
import pytest

import scenes
from nav.types import Command
from sim import cli
from sim.scenario import load_scenario
from sim.trial import default_extractor, run_trial
from sim.world import World

SKID = """<mujoco model="rover4">
  <option timestep="0.002" gravity="0 0 -9.81" integrator="RK4"/>
  <default><joint damping="0.05"/></default>
  <worldbody>
    <light name="rover_light" pos="0 0 3" dir="0 0 -1"/>
    <body name="chassis" pos="0 0 0.30">
      <freejoint name="root"/>
      <geom name="hull" type="box" size="0.30 0.20 0.06" mass="20" rgba="0.2 0.4 0.8 1"/>
      <body name="fl" pos="0.15 0.25 -0.17"><joint name="fl_j" type="hinge" axis="0 1 0"/>
        <geom type="cylinder" size="0.12 0.04" euler="90 0 0" mass="1" friction="1.0 0.01 0.001"/></body>
      <body name="rl" pos="-0.15 0.25 -0.17"><joint name="rl_j" type="hinge" axis="0 1 0"/>
        <geom type="cylinder" size="0.12 0.04" euler="90 0 0" mass="1" friction="1.0 0.01 0.001"/></body>
      <body name="fr" pos="0.15 -0.25 -0.17"><joint name="fr_j" type="hinge" axis="0 1 0"/>
        <geom type="cylinder" size="0.12 0.04" euler="90 0 0" mass="1" friction="1.0 0.01 0.001"/></body>
      <body name="rr" pos="-0.15 -0.25 -0.17"><joint name="rr_j" type="hinge" axis="0 1 0"/>
        <geom type="cylinder" size="0.12 0.04" euler="90 0 0" mass="1" friction="1.0 0.01 0.001"/></body>
    </body>
  </worldbody>
  <actuator>
    <velocity name="fl_m" joint="fl_j" kv="20" forcerange="-15 15" forcelimited="true"/>
    <velocity name="rl_m" joint="rl_j" kv="20" forcerange="-15 15" forcelimited="true"/>
    <velocity name="fr_m" joint="fr_j" kv="20" forcerange="-15 15" forcelimited="true"/>
    <velocity name="rr_m" joint="rr_j" kv="20" forcerange="-15 15" forcelimited="true"/>
  </actuator>
</mujoco>
"""

ROBOT = """
[robot]
mjcf = "rover4.xml"
left_joints = ["fl_j", "rl_j"]
right_joints = ["fr_j", "rr_j"]
left_actuators = ["fl_m", "rl_m"]
right_actuators = ["fr_m", "rr_m"]
wheel_radius = 0.12
track_width = "calibrate"
camera_pos = [0.3, 0.0, 0.2]
"""


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("rover")
    (d / "rover4.xml").write_text(SKID)
    (d / "scenario.toml").write_text('scene = "lab"\nvariant = "short"\n[repeat]\nlaps = 1\n' + ROBOT)
    return d


def test_robot_check_passes_and_writes_a_snapshot(folder, capsys):
    assert cli.main(["robot", "check", str(folder / "scenario.toml"), "--out", str(folder / "check")]) == 0
    out = capsys.readouterr().out
    for said in ("dropped its <option>", "removed the free joint 'root'", "removed the light", "added a camera",
                 "calibrated", "PASS"):
        assert said in out
    assert (folder / "check" / "camera.png").stat().st_size > 1000


def test_one_spec_builds_two_worlds_and_the_robot_stands_on_the_ground(folder):
    config = load_scenario(folder / "scenario.toml")
    spec = config.robot.spec()
    assert 0.5 < spec.track_width < 3.0  # calibrated: a skid steer's effective track exceeds its 0.5 m
    worlds = [World(scenes.build("lab"), robot=spec) for _ in range(2)]
    for w in worlds:
        z0 = float(w.data.qpos[w._free_q + 2])
        w.advance(1.0)
        assert abs(float(w.data.qpos[w._free_q + 2]) - z0) < 0.005  # set on its wheels: no fall, no sinking
        w.apply(Command(0.3, 0.0))
        x0 = w.pose().x
        w.advance(2.0)
        assert w.pose().x - x0 == pytest.approx(0.6, rel=0.1)
        assert w.render()[0].mean() > 5  # its mounted camera sees the lab
        w.close()


def test_a_short_teach_and_repeat_completes_with_it(folder, tmp_path):
    config = load_scenario(folder / "scenario.toml")
    summary = run_trial(config, default_extractor(config), tmp_path, show_progress=False)
    assert summary["laps"][0]["completion"] >= 0.95
    assert summary["max_lateral_error_m_avg"] < 0.3
    log = np.load(tmp_path / "log.npz")
    assert len(log["t"]) > 10
