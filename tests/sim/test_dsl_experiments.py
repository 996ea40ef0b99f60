"""The DSL experiments' scoring glue on a run whose answers are known by construction."""
import numpy as np
import pytest

from nav.cells import CellGrid
from nav.diagnosis import FAULT, OK, DiagnosisConfig, dsl_map
from sim.dsl_experiments import RouteRun, aged_cells, dead_reckoning, path_rows, region_rows, true_increments

GRID = CellGrid((0.0, 0.0), (4, 1))


def _run() -> RouteRun:
    x = np.arange(0.0, 90.0, 0.5)  # a straight 90 m drive east through cells 0, 1, 2 (never 3)
    gt = np.column_stack([x, np.full_like(x, 15.0), np.zeros_like(x)])
    inc = true_increments(gt)
    cells = GRID.cell_of(gt[:, :2])
    vo_state = np.where(cells == 1, FAULT, OK)  # the diagnoser blamed cell 1 only
    vpr_fault = np.zeros(len(x), bool)
    m = dsl_map(cells, vo_state, vpr_fault, GRID.n_cells, DiagnosisConfig())
    ekf = gt.copy()
    ekf[:, 1] += 2.0  # vanilla 2 m off everywhere
    with_dsl = gt.copy()
    with_dsl[:, 1] += 0.5
    out = {"map": m, "ekf_x": ekf, "with_dsl_x": with_dsl, "vo_increment": inc,
           "vpr_xy": np.full((len(x), 2), np.nan)}  # no fixes: the vanilla replay is the VO alone
    return RouteRun("synthetic", gt, out, cells, cells, np.array([False, True, True, False]),
                    np.array([True, True, True, False]), 0.0)


def test_region_rows_score_the_map_against_the_visited_shifted_cells():
    (row,) = region_rows([_run()], DiagnosisConfig())
    # found {1}; truly shifted and visited {1, 2}: precision 1, recall 1/2
    assert row["precision"] == 1.0 and row["recall"] == 0.5 and row["f1"] == pytest.approx(2 / 3)
    assert (row["n_shifted_true"], row["n_shifted_found"], row["n_visited"]) == (2, 1, 3)
    assert (row["cells_found"], row["cells_shifted"], row["cells_aged"]) == ([1], [1, 2], [])
    # the classifier is always right and the VO exact: no network aged anywhere
    assert (row["n_aged"], row["aged_precision"], row["aged_recall"]) == (0, 0.0, 1.0)


def test_aged_cells_are_where_the_classifier_was_mostly_wrong():
    run = _run()
    in2 = run.true_cell == 2
    wrong = in2 & (np.cumsum(in2) <= 0.6 * in2.sum())  # 60 % of cell 2's steps misclassified ...
    run.vpr_cell = np.where(wrong, 0, run.vpr_cell)
    in0 = np.flatnonzero(run.true_cell == 0)
    run.vpr_cell[in0[:int(0.4 * len(in0))]] = 3  # ... and 40 % of cell 0's: below the majority
    np.testing.assert_array_equal(aged_cells(run, DiagnosisConfig()), [False, False, True, False])
    (row,) = region_rows([run], DiagnosisConfig())
    assert (row["n_aged"], row["n_aged_shifted"], row["n_aged_unshifted"]) == (1, 1, 0)
    assert row["aged_precision"] == 0.0 and row["aged_recall"] == 0.0  # the map found cell 1, not 2
    # the aged cells as a map: {2} against the shifted {1, 2}: what knowing the failures would give
    assert (row["oracle_precision"], row["oracle_recall"]) == (1.0, 0.5)


def test_a_control_drive_splits_the_hurt_cells_into_shifted_and_neighbouring_ones():
    run = _run()
    run.shifted_true = np.array([False, True, False, False])  # only cell 1 shifted
    run.vpr_cell = run.vpr_cell.copy()  # (_run shares one array for the predicted and true cells)
    for c, frac in ((1, 0.7), (2, 0.6), (0, 0.6)):  # the classifier wrong on 70 / 60 / 60 % of their steps
        idx = np.flatnonzero(run.true_cell == c)
        run.vpr_cell[idx[:int(frac * len(idx))]] = 3
    run.control_top1 = np.array([0.2, 0.9, 0.8, np.nan])  # cell 0 was weak in the training domain too
    (row,) = region_rows([run], DiagnosisConfig())
    assert (row["n_hurt_shifted"], row["n_hurt_unshifted"]) == (1, 1)  # cell 1; cell 2 (a neighbour)
    assert row["top1_per_cell"][1]["control"] == 0.9
    assert row["top1_per_cell"][1]["test"] == pytest.approx(0.3, abs=0.02)
    assert row["top1_per_cell"][0]["shifted"] is False


def test_path_rows_give_the_aligned_ate_of_both_paths_and_the_vo_alone():
    (row,) = path_rows([_run()])
    # a constant offset is removed by the SE(2) alignment: both paths and the exact VO score 0
    assert row["ate_vanilla_m"] == pytest.approx(0.0, abs=1e-9)
    assert row["ate_dsl_m"] == pytest.approx(0.0, abs=1e-9)
    assert row["ate_vo_only_m"] == pytest.approx(0.0, abs=1e-9)
    assert row["length_m"] == pytest.approx(89.5)
    np.testing.assert_allclose(dead_reckoning(_run()), _run().gt, atol=1e-9)


def test_path_rows_rank_a_path_with_a_smaller_excursion_better():
    run = _run()
    bump = (run.gt[:, 0] >= 30) & (run.gt[:, 0] < 60)
    run.out["with_dsl_x"] = run.gt.copy()
    run.out["with_dsl_x"][bump, 1] += 3.0
    run.out["vo_increment"] = run.out["vo_increment"].copy()
    run.out["vo_increment"][1:, 2] += 0.01  # the VO turns left by 0.6 deg a step: the vanilla replay curls away
    (row,) = path_rows([run])
    # unaligned RMS of a 3 m excursion over a third of the samples is 3 / sqrt(3); alignment only lowers it
    assert 0.5 < row["ate_dsl_m"] <= 3.0 / np.sqrt(3) + 1e-9
    assert row["ate_vanilla_m"] > row["ate_dsl_m"]
    assert row["ate_vanilla_m"] == pytest.approx(row["ate_vo_only_m"], rel=1e-6)  # no fixes: the same path
    assert row["reduction_pct"] == pytest.approx(100.0 * (1 - row["ate_dsl_m"] / row["ate_vanilla_m"]))


def test_replay_reproduces_the_online_observer_and_sees_an_injected_drift():
    """`replay` (the injected-fault rows of dsl-table1) runs the DSL observer on logged outputs: on a
    run's own increments it gives that run's outputs exactly; with the VO 1.5x long over cells 1-3
    of a 400 m drive (50 m cells, K_t = 200 m) its VO diagnosis flags most steps there and none
    100 m past it."""
    from nav.diagnosis import slack_for
    from nav.dsl import DSLConfig, DSLObserver
    from nav.ekf import EKFConfig
    from nav.types import Frame, Odometry
    from sim.dsl_experiments import replay

    grid = CellGrid((0.0, 0.0), (8, 1), 50.0)
    x = np.arange(0.0, 400.0, 0.25)
    gt = np.column_stack([x, np.full_like(x, 25.0), np.zeros_like(x)])
    inc = true_increments(gt)
    cells = grid.cell_of(gt[:, :2])
    table = np.array([[50.0 * c + 25.0, 25.0] for c in range(8)])
    cfg = DSLConfig(ekf=EKFConfig(vpr_std_m=50.0 / np.sqrt(12)),
                    diagnosis=DiagnosisConfig(vpr_gate="consensus", vo_slack_m=slack_for(50.0 / np.sqrt(12), 1.0),
                                              K_t=200.0, vo_reference="accepted"), gate_updates=True)
    k = {"i": 0}
    obs = DSLObserver(lambda f: None if k["i"] == 0 else inc[k["i"]], lambda f: (int(cells[k["i"]]), None), table, grid,
                      gt[0], cfg)
    for i in range(len(x)):
        k["i"] = i
        obs.observe(Frame(float(i), np.zeros((1, 1, 3), np.uint8), None, Odometry(0.0, 0.0, 0.0, 0.0)))
    out = obs.finish()
    run = RouteRun("synthetic", gt, out, cells, cells, np.zeros(8, bool), np.ones(8, bool), 0.0)
    again = replay(run, inc, table, grid, cfg)
    np.testing.assert_array_equal(again.out["vo_state"], out["vo_state"])
    np.testing.assert_allclose(again.out["with_dsl_x"], out["with_dsl_x"])
    assert not np.any(out["vo_state"] == FAULT)
    bad = inc.copy()
    bad[(cells >= 1) & (cells <= 3), :2] *= 1.5
    state = replay(run, bad, table, grid, cfg).out["vo_state"]
    assert np.mean(state[(cells >= 1) & (cells <= 3)] == FAULT) > 0.5
    assert not np.any(state[cells >= 6] == FAULT)  # 100 m past the drift (a window is 200 m of VO distance)
