"""The DSL diagnoser online beside the teleoperator on the district, with the shipped networks and
the diagnosis the experiments run (`EXPERIMENT_DIAGNOSIS`): a heavily shifted cell on the drive is
found by the DSL map's VPR part, and the cells before it are not. (The VO part is not asserted: its
200 m windows do not close on this 150 m stretch; see sim.dsl_experiments.EXPERIMENT_DIAGNOSIS.)
Measured: the classifier's top-1 in the shifted cell is 0.08, and 58 % of its wrong answers name a
neighbouring cell; the cell gate flags 65 % of the cell's steps (the consensus gate, used before
the scale-calibrated DeepVO, 44 %), the cells before it 0 % and 12 %."""

import numpy as np
import pytest

import scenes
from models import deepvo, place_classifier
from models.features import load_default
from nav.dsl import DSLConfig, DSLObserver
from scenes.route import Route
from sim.dsl_data import SESSION
from sim.dsl_experiments import EXPERIMENT_DIAGNOSIS, _for_vo
from sim.perturb.outdoor import CellShift
from sim.teach import TeachConfig, teach
from sim.world import World

STRETCH_M = (0.0, 150.0)  # test-1 from its start: east through cells 4, 5, 6, 7, then north into 15
SHIFTED = "cell06"  # the third cell of the stretch: 60-90 m
HEAVY = CellShift(cells=(SHIFTED,), ground="snow", foliage="removed", construction=2, dusk=0.6, seed=5)


@pytest.fixture(scope="module")
def run():
    spec = scenes.build("district", "test-1")
    full = spec.route
    spec.route = Route(full.point_at(np.arange(*STRETCH_M, 0.5)), closed=False)
    world = World(spec, camera=SESSION.camera, perturbations=(HEAVY,))
    vo = deepvo.load_default(workspace="district")
    grid = spec.cells
    vpc = place_classifier.load_default(grid=grid, workspace="district",
                                        image_size=(SESSION.camera.width, SESSION.camera.height))
    config = DSLConfig(diagnosis=EXPERIMENT_DIAGNOSIS, gate_updates=True)
    obs = DSLObserver(lambda f: vo(_for_vo(vo, f.image)), lambda f: vpc(f.image), vpc.table, grid,
                      np.array([world.pose().x, world.pose().y, world.pose().yaw]), config)
    teach_config = TeachConfig(spacing=2.0, turn_deg=90.0, pursuit=SESSION.pursuit, observe_hz=SESSION.rate_hz)
    result = teach(world, load_default(image_size=(SESSION.camera.width, SESSION.camera.height)), teach_config,
                   show_progress=False,
                   observers={"dsl": obs})
    world.close()
    return grid, result


def test_the_heavily_shifted_cell_is_found_by_the_vpr_diagnosis_and_the_cells_before_it_are_not(run):
    grid, result = run
    m = result.observer_outputs["dsl"]["map"]
    shifted = int(SHIFTED[4:])
    assert m.shifted_vpr[shifted]
    assert not m.shifted_vpr[4] and not m.shifted_vpr[5]


def test_the_observer_saw_the_drive_at_the_session_rate(run):
    _, result = run
    tel = result.observed["dsl"]
    assert len(tel) == len(result.observed_gt) >= 0.9 * (STRETCH_M[1] - STRETCH_M[0]) * SESSION.rate_hz
