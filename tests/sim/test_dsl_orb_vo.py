"""The DSL diagnoser can run on the ORB VO instead of DeepVO (sim.dsl_experiments.DSLExperimentConfig.vo):
the sessions get depth, and the observer's VO increments come from nav.vo.ORBVO."""
from __future__ import annotations

import numpy as np
import pytest

from models import vo_metrics
from nav.cells import CellGrid
from nav.dsl import DSLConfig, DSLObserver
from nav.vo import ORBVO
from sim.dsl_data import SESSION
from sim.dsl_experiments import DSLExperimentConfig, session_for
from sim.recorder import RecordConfig, record_route


def test_orb_sessions_record_depth_and_deepvo_sessions_do_not():
    assert not session_for(DSLExperimentConfig()).camera.depth
    orb = session_for(DSLExperimentConfig(vo="orb"))
    assert orb.camera.depth and orb.rate_hz == SESSION.rate_hz and orb.camera.width == SESSION.camera.width
    with pytest.raises(Exception, match="deepvo"):
        session_for(DSLExperimentConfig(vo="lidar"))


def test_the_observer_runs_on_the_orb_vo_of_a_district_drive():
    """60 frames (15 s, 15 m) of test-1 at the sessions' 4 Hz (0.25 m steps) with depth. Measured:
    every frame tracked; the observer's composed VO path ends 1.13 m from the truth, almost all of it
    along the track (7.5 % too long: a frame-to-frame VO outdoors at 4 Hz). Tolerance 2 m."""
    cfg = DSLExperimentConfig(vo="orb")
    seq = record_route("district", "test-1", RecordConfig(**{**session_for(cfg).__dict__, "max_frames": 60}))
    grid = CellGrid((-120.0, -75.0), (8, 5), 30.0)
    vo = ORBVO(seq.intrinsics, cfg.orb)
    obs = DSLObserver(vo, lambda f: (-1, np.zeros(grid.n_cells)), np.full((grid.n_cells, 2), np.nan), grid,
                      seq.base_pose[0], DSLConfig())
    for i in range(len(seq)):
        obs.observe(seq.frame(i))
    out = obs.finish()
    incs = out["vo_increment"][1:]
    assert np.isfinite(incs).all()
    est = vo_metrics.compose(incs, seq.base_pose[0])
    assert np.hypot(*(est[-1, :2] - seq.base_pose[-1, :2])) < 2.0
