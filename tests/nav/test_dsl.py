"""The DSL observer with fake VO and classifier callables over the synthetic loop of test_diagnosis."""
import math

import numpy as np
import pytest

from nav.diagnosis import FAULT, DiagnosisConfig
from nav.dsl import DSLConfig, DSLObserver
from nav.ekf import EKFConfig
from nav.errors import ConfigError
from nav.types import Frame, Odometry
from test_diagnosis import drive

IMAGE = np.zeros((2, 2, 3), dtype=np.uint8)


def frames(n: int) -> list[Frame]:
    """Frames whose time is their index: the fakes look their outputs up by it."""
    return [Frame(float(k), IMAGE, None, Odometry(0.0, 0.0, 0.0, 0.0)) for k in range(n)]


def observer(d: dict, vo: np.ndarray | None = None, cells: np.ndarray | None = None, gate: str = "innovation",
             **cfg) -> DSLObserver:
    vo = d["vo"] if vo is None else vo
    cells = d["cells"] if cells is None else cells
    config = DSLConfig(ekf=EKFConfig(vpr_std_m=d["grid"].size / math.sqrt(12)),
                       diagnosis=DiagnosisConfig(vpr_gate=gate), **cfg)
    return DSLObserver(lambda f: None if vo[int(f.t)] is None else vo[int(f.t)],
                       lambda f: (cells[int(f.t)], 0.9), d["table"], d["grid"], d["pose"][0], config)


def run(obs: DSLObserver, n: int) -> tuple[list[dict], dict]:
    tele = []
    for f in frames(n):
        obs.observe(f)
        tele.append(obs.telemetry())
    return tele, obs.finish()


def rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a[:, :2] - b[:, :2]) ** 2, axis=1))))


def test_observer_tracks_a_clean_loop_and_reports_flat_telemetry():
    d = drive(0)
    tele, out = run(observer(d), len(d["s"]))
    assert rms(out["ekf_x"], d["pose"]) < 3.0  # 30 m cells, VO noise 1 cm / 0.002 rad per 0.3 m step
    assert all(isinstance(v, (int, float, bool, str)) for v in tele[-1].values())
    assert {"x", "y", "yaw", "P_trace", "vpr_cell", "d_vpr", "vpr_fault", "vo_fault", "vo_invalid"} <= set(tele[-1])
    assert sum(t["vo_decided"] for t in tele) == 11  # a window per 50 m of the 600 m loop but the last
    assert out["ekf_x"].shape == (len(d["s"]), 3) and out["map"].n_steps.sum() == len(d["s"])


def test_bad_vo_and_bad_cells_are_flagged_faults_and_the_rest_of_the_run_is_unaffected():
    d = drive(1)
    n = len(d["s"])
    vo = list(d["vo"])
    vo[100] = np.array([np.nan, 0.0, 0.0])
    vo[150] = None  # tracking failure
    vo[160] = np.array([np.inf, 0.0, 0.0])
    vo[170] = np.array([0.3, 0.0])  # not 3 numbers
    cells = d["cells"].copy()
    empty = int(np.flatnonzero(~np.all(np.isfinite(d["table"]), axis=1))[0])
    cells[200], cells[250], cells[300] = d["grid"].n_cells + 7, -5, empty
    tele, out = run(observer(d, vo=vo, cells=cells), n)
    _, clean = run(observer(d), n)

    vo_bad, vpr_bad = [100, 150, 160, 170], [200, 250, 300]
    assert [k for k in range(n) if tele[k]["vo_invalid"]] == vo_bad
    assert [k for k in range(n) if tele[k]["vpr_invalid"]] == vpr_bad
    assert [tele[k]["vpr_reason"] for k in vpr_bad] == ["cell_outside_grid", "cell_outside_grid",
                                                        "cell_without_viewpoints"]
    assert all(tele[k]["vpr_fault"] for k in vpr_bad)
    assert np.all(out["vo_state"][vo_bad] == FAULT)
    assert np.all(np.isfinite(out["ekf_x"]))
    # the lost 4 x 0.3 m of motion is corrected by the next fixes: the estimate stays within 1.5 m of
    # the clean run's, within 10 cm 500 steps later and 1 cm by the end (measured 1.03 / 0.054 / 0.0002 m)
    gap = np.hypot(*(out["ekf_x"][:, :2] - clean["ekf_x"][:, :2]).T)
    assert gap.max() < 1.5 and gap[800:].max() < 0.1 and gap[-100:].max() < 0.01
    others = np.setdiff1d(np.arange(n), vpr_bad)
    np.testing.assert_array_equal(out["vpr_fault"][others], clean["vpr_fault"][others])
    assert out["map"].n_steps.sum() == n and np.all(np.isfinite(out["map"].fraction[out["map"].n_steps > 0]))


def test_a_viewpoint_table_for_another_grid_is_one_config_error():
    d = drive(0)
    with pytest.raises(ConfigError, match="viewpoints.*cells"):
        DSLObserver(lambda f: None, lambda f: (0, None), d["table"][:-1], d["grid"], d["pose"][0])
    with pytest.raises(ConfigError, match="viewpoints"):
        DSLObserver(lambda f: None, lambda f: (0, None), d["table"][:, :1], d["grid"], d["pose"][0])


def test_a_classifier_for_another_grid_is_a_config_error():
    d = drive(0)
    obs = DSLObserver(lambda f: None, lambda f: (0, np.full(d["grid"].n_cells + 1, 0.1)), d["table"], d["grid"],
                      d["pose"][0])
    with pytest.raises(ConfigError, match="classifier"):
        obs.observe(frames(1)[0])


def test_dsl_map_localises_the_cell_whose_images_are_misclassified():
    """Every frame in one 30 m cell classified 3 cells away (a domain-shifted cell), innovation gate.
    Vanilla (every fix applied), the wrong fixes drag the EKF ~29 m off, into the next cell, so the
    EKF-charged map finds the cell and smears into that neighbour; gated online, the estimate stays
    within 1.5 m and the cell is the only one the VPR map declares shifted. (The combined map with
    30 m cells is flooded by the VO diagnosis: see test_diagnosis.)"""
    d = drive(0)
    shifted = int(d["cells"][400])
    cells = d["cells"].copy()
    inside = cells == shifted
    cells[inside] += 3
    _, vanilla = run(observer(d, cells=cells), len(d["s"]))
    _, gated = run(observer(d, cells=cells, gate_updates=True), len(d["s"]))
    err = lambda out: np.hypot(*(out["ekf_x"][inside, :2] - d["pose"][inside, :2]).T).max()
    assert err(vanilla) > 15.0 and err(gated) < 1.5
    assert shifted in np.flatnonzero(vanilla["map"].shifted_vpr).tolist()
    assert np.flatnonzero(gated["map"].shifted_vpr).tolist() == [shifted]
    assert gated["map"].vpr_fraction[shifted] > 0.9


def test_with_dsl_path_is_closer_to_the_truth_than_the_vanilla_path():
    """VO 1.5x long over [265, 365) m and 60 wrong fixes (3 cells away) at 450-468 m, VPR on 10 m
    cells: the replay without the diagnosed portion at least halves the vanilla path's RMS error
    over the drift and its next 50 m, and is better overall (measured 2.5 vs 4.1 m: the wrong fixes
    also make the VO diagnosis blame the VO there, so the replay leans on the fixes it kept)."""
    d = drive(3, size=10.0, drift=(265.0, 365.0), wrong=(1500, 1560))
    _, out = run(observer(d), len(d["s"]))
    near = (d["s"] >= 250.0) & (d["s"] < 400.0)
    assert rms(out["with_dsl_x"][near], d["pose"][near]) < 0.5 * rms(out["ekf_x"][near], d["pose"][near])
    assert rms(out["with_dsl_x"], d["pose"]) < 0.75 * rms(out["ekf_x"], d["pose"])
