"""Scenario files map one to one onto TrialConfig, and every mistake in one names the file and key."""
import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Literal, Optional

import pytest
from sweep_fixtures import Dim

from nav.errors import ConfigError
from nav.ssm_nav import SSMNavConfig
from nav.vpr import VPRConfig
from sim.closed_loop import RepeatConfig
from sim.perturb import PERTURBATIONS
from sim.robot import CameraConfig
from sim.scenario import dumps_scenario, from_data, load_scenario, loads_scenario, save_scenario, scenario_from_dict, \
    scenario_to_dict
from sim.sweep import trial_metrics
from sim.trial import TrialConfig

REPO = Path(__file__).resolve().parents[2]
EXAMPLES = REPO / "sim" / "examples"


@pytest.fixture
def dim(monkeypatch):
    """A typed perturbation registered under "test-dim" for the length of one test."""
    monkeypatch.setitem(PERTURBATIONS, "test-dim", Dim)
    return Dim


def test_scenario_file_round_trip(tmp_path, dim):
    config = TrialConfig(variant="short", camera=CameraConfig(width=320, height=240, fovy_deg=50.0),
                         repeat=RepeatConfig(laps=2), nav=SSMNavConfig(vpr=VPRConfig(N=10, mutual=False), v_max=0.3),
                         teach_conditions=(dim("bright", 1.0),), repeat_conditions=(dim("dark"), dim("dark", 0.25)),
                         seed=7)
    path = save_scenario(config, tmp_path / "s.toml")
    assert load_scenario(path) == config
    assert scenario_from_dict(json.loads(json.dumps(scenario_to_dict(config)))) == config
    text = path.read_text()
    assert 'type = "test-dim", level = "dark", factor = 0.25' in text and "[nav.vpr]\nN = 10" in text


def test_a_partial_table_keeps_the_trials_defaults():
    # TrialConfig's camera defaults to 160x120 while CameraConfig's own default is 320x240
    assert loads_scenario("[camera]\nwidth = 200").camera == dataclasses.replace(TrialConfig().camera, width=200)
    assert loads_scenario("") == TrialConfig()


@pytest.mark.parametrize("text, message", [
    ("navigtor = 'ssm-nav'", "s.toml: navigtor: unknown key (did you mean 'navigator'?)"),
    ("[nav.vpr]\nNN = 5", "s.toml: nav.vpr.NN: unknown key (did you mean 'N'?)"),
    ("seed = 'one'", "s.toml: seed: expected an integer, got 'one' (string)"),
    ("[repeat]\nlaps = 2.5", "s.toml: repeat.laps: expected an integer, got 2.5 (float)"),
    ("[nav.vpr]\nmutual = 1", "s.toml: nav.vpr.mutual: expected true or false"),
    ("camera = 3", "s.toml: camera: expected a table of CameraConfig fields"),
    ("[nav.vpr]\nN = 0", "s.toml: nav.vpr.N: VPRConfig.N = 0 is invalid"),
    ("[nav.pf]\nM = 3", "s.toml: nav.pf.M: particle filter field 'M' = 3"),
    ("[camera]\nfovy_deg = 200.0", "s.toml: camera.fovy_deg: camera fovy_deg must be in [10, 150]"),
    ("[nav]\nv_min = 1.0", "s.toml: nav.v_min: SSMNavConfig.v_min must be in [0, v_max=0.35]"),
    ("[[repeat_conditions]]\ntype = 'test-dimm'", "s.toml: repeat_conditions[0].type: unknown perturbation "
                                                 "'test-dimm' (did you mean 'test-dim'?)"),
    ("[[repeat_conditions]]\nlevel = 'dark'", "s.toml: repeat_conditions[0].type: missing key"),
    ("[[teach_conditions]]\ntype = 'test-dim'\nlevel = 'dusk'", "s.toml: teach_conditions[0].level: expected one of "
                                                               "'bright', 'dark', got 'dusk'"),
    ("[[repeat_conditions]]\ntype = 'test-dim'\nfactr = 1.0", "s.toml: repeat_conditions[0].factr: unknown key"),
    ("scene = 'moon'", "s.toml: scene: unknown scene 'moon'"),
    ("variant = 'long'", "s.toml: variant: scene 'lab' has no variant 'long'"),
    ("navigator = 'magic'", "s.toml: navigator: unknown navigator 'magic'"),
    ("[repeat", "s.toml: not valid TOML"),
])
def test_each_mistake_is_one_config_error_naming_file_and_key(dim, text, message):
    with pytest.raises(ConfigError) as err:
        loads_scenario(text, "s.toml")
    assert str(err.value).startswith(message), str(err.value)


def test_fields_map_from_their_type_hints_without_code_changes():
    @dataclasses.dataclass(frozen=True)
    class Inner:
        gain: float = 1.0

    @dataclasses.dataclass(frozen=True)
    class NewConfig:
        mode: Literal["fast", "slow"] = "fast"
        limit: Optional[int] = None
        window: tuple[float, float] = (0.0, 1.0)
        names: tuple[str, ...] = ()
        inner: Inner = dataclasses.field(default_factory=Inner)

    got = from_data(NewConfig, {"mode": "slow", "limit": 3, "window": [1, 2.5], "names": ["a"], "inner": {"gain": 2}}, "x")
    assert got == NewConfig("slow", 3, (1.0, 2.5), ("a",), Inner(2.0))
    with pytest.raises(ConfigError, match=r"^x: window: expected an array of 2 values, got 3$"):
        from_data(NewConfig, {"window": [1, 2, 3]}, "x")
    with pytest.raises(ConfigError, match=r"^x: limit: expected an integer, got 'many'"):
        from_data(NewConfig, {"limit": "many"}, "x")


def test_missing_scenario_file_is_named(tmp_path):
    with pytest.raises(ConfigError, match="none.toml: no such file"):
        load_scenario(tmp_path / "none.toml")


def test_examples_load():
    assert load_scenario(EXAMPLES / "lab_bright.toml").repeat.laps == 3
    assert load_scenario(EXAMPLES / "lab_short.toml").variant == "short"
    assert dumps_scenario(load_scenario(EXAMPLES / "lab_bright.toml"))
    eight = load_scenario(EXAMPLES / "lab_figure_eight.toml")  # its route is checked against the lab as it loads
    assert eight.route.closed and len(eight.route.waypoints) == 4 and eight.repeat.laps == 2


def _tnr(*args: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sim.cli", *args], capture_output=True, text=True, cwd=cwd,
                          env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=300)


def test_tnr_run_with_a_bad_file_prints_one_line_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[nav.vpr]\nN = 'five'\n")
    r = _tnr("run", str(bad), "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip() == f"error: {bad}: nav.vpr.N: expected an integer, got 'five' (string)"
    assert not (tmp_path / "out").exists()


def test_tnr_run_teaches_and_repeats_the_short_route(tmp_path):
    out = tmp_path / "out"
    r = _tnr("run", str(EXAMPLES / "lab_short.toml"), "--out", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert {"summary.json", "trajectory.png", "log.npz", "teach_map.npz", "scenario.toml"} <= {p.name for p in out.iterdir()}
    summary = json.loads((out / "summary.json").read_text())
    # the bar for the lab in bright light (the paper's SSM-Nav: 0.066 m)
    assert summary["completion"] == 1.0 and summary["max_lateral_error_m_avg"] <= 0.10 and summary["success"]
    assert load_scenario(out / "scenario.toml") == load_scenario(EXAMPLES / "lab_short.toml")
    metrics = trial_metrics(summary)
    assert {"teach_wall_s", "repeat_wall_s", "total_wall_s", "real_time_factor"} <= set(metrics["timing"])
    assert not any(k.endswith("wall_s") for k in metrics if k != "timing") and "config" not in metrics
    # a second run into the same folder refuses to overwrite the first
    again = _tnr("run", str(EXAMPLES / "lab_short.toml"), "--out", str(out), cwd=tmp_path)
    assert again.returncode == 2 and "--force" in again.stderr
    assert json.loads((out / "summary.json").read_text()) == summary
