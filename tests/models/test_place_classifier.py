"""The visual place classifier (DSL Sec. II-B): cell -> position table, learning, API and weight checks."""
from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from models.place_classifier import FILE, NAME, PlaceClassifier, PlaceNet, cell_positions, distance_to_border
from models.train_place_classifier import Args, train
from models.features import load_default
from nav.cells import CellGrid
from nav.errors import ConfigError, WeightsError

GRID = CellGrid((0.0, 0.0), (3, 2), 10.0)  # 6 cells of 10 m
EMPTY = 5  # the cell no training frame lies in
CAMERA = (80, 60)  # camera images (width, height) px, resized to INPUT
INPUT = (64, 48)
STEPS = 40
# Measured: held-out top-1 1.0 after 40 steps for seeds 0-4; the same start untrained (shipped backbone,
# fresh head) 0.17-0.23. Chance is 1/5 (five cells have frames).
LEARNED_TOP1 = 0.9
UNTRAINED_TOP1_MAX = 0.5


def synthetic(n_per_cell: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Frames whose look depends on their cell (a colour and a stripe pattern per cell, shifted and
    noisy per frame), and poses inside cells 0..4 (none in cell EMPTY)."""
    h, w = CAMERA[1], CAMERA[0]
    yy, xx = np.mgrid[0:h, 0:w]
    images, poses = [], []
    for c in range(GRID.n_cells):
        if c == EMPTY:
            continue
        colour = np.array([(c * 97) % 256, (c * 53 + 80) % 256, (c * 151 + 40) % 256], float)
        angle, period = c * math.pi / 5, 6.0 + 2 * c
        x0, y0, x1, y1 = GRID.rect(c)
        for _ in range(n_per_cell):
            phase = rng.uniform(0, 2 * math.pi)
            stripes = np.sin((xx * math.cos(angle) + yy * math.sin(angle)) * 2 * math.pi / period + phase)
            img = colour * (0.75 + 0.2 * stripes[..., None]) + rng.normal(0, 12, (h, w, 3))
            images.append(np.clip(img, 0, 255).astype(np.uint8))
            poses.append((rng.uniform(x0 + 0.5, x1 - 0.5), rng.uniform(y0 + 0.5, y1 - 0.5), rng.uniform(-math.pi, math.pi)))
    return np.stack(images), np.asarray(poses)


ARGS = Args(seed=0, input_size=INPUT, init="shipped", frozen_blocks=2, hidden=0, dropout=0.0, steps=STEPS,
            batch_size=16, lr=3e-3, backbone_lr=1e-3, zoom=0.0, shift_px=6.0, max_minutes=2.0, show_progress=False)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Train once on the synthetic cells into a temp weights folder that already has other keys."""
    out = tmp_path_factory.mktemp("weights")
    (out / "manifest.json").write_text(json.dumps({"name": "vgg16_tnr", "file": "vgg16_tnr.pt",
                                                   "deepvo": {"sha256": "abc"}}))
    rng = np.random.default_rng(0)
    x, p = synthetic(12, rng)
    xh, ph = synthetic(6, rng)
    torch.set_num_threads(1)
    figures = train(replace(ARGS, out=out), x, p, xh, ph, GRID, "synthetic",
                    command="pytest")
    return figures, out, (x, p, xh, ph)


def test_cell_positions_are_the_mean_viewpoint_with_circular_mean_yaw():
    poses = np.array([[1.0, 2.0, 3.1], [3.0, 4.0, -3.1],         # cell 0: yaws straddle +-pi
                      [12.0, 1.0, 0.5], [14.0, 3.0, 1.0], [16.0, 8.0, 1.5],  # cell 1
                      [5.0, 15.0, -1.0]])                         # cell 3
    cells = GRID.cell_of(poses[:, :2])
    assert cells.tolist() == [0, 0, 1, 1, 1, 3]
    table = cell_positions(poses, cells, GRID.n_cells)
    assert table.shape == (6, 3)
    np.testing.assert_allclose(table[0], [2.0, 3.0, math.pi], atol=1e-12)  # not the arithmetic mean 0
    np.testing.assert_allclose(table[1], [14.0, 4.0, 1.0], atol=1e-12)    # symmetric yaws: the middle one
    np.testing.assert_allclose(table[3], [5.0, 15.0, -1.0], atol=1e-12)
    assert np.isnan(table[[2, 4, 5]]).all()


def test_distance_to_border_counts_only_lines_between_cells():
    d = distance_to_border(GRID, np.array([[1.0, 1.0], [9.0, 5.0], [15.0, 10.5], [29.0, 19.0]]))
    np.testing.assert_allclose(d, [9.0, 1.0, 0.5, 9.0])  # the grid's outer edges (x = 0, 30; y = 0, 20) do not count


def test_training_on_synthetic_cells_learns(trained):
    figures, _, (x, p, xh, ph) = trained
    assert figures["held_out"]["top1"] >= LEARNED_TOP1
    assert figures["train"]["steps"] == STEPS
    clf = figures["classifier"]
    torch.manual_seed(ARGS.seed)  # the same start: the shipped backbone and a fresh head
    fresh = PlaceNet(load_default().net, GRID.n_cells, hidden=0, dropout=0.0, frozen_blocks=2)
    untrained = PlaceClassifier(fresh, GRID, "synthetic", clf.table, INPUT, CAMERA)
    pred, _ = untrained.batch(list(xh))
    assert (pred == GRID.cell_of(ph[:, :2])).mean() <= UNTRAINED_TOP1_MAX


def test_classifier_api_shapes_and_positions(trained):
    figures, _, (x, p, xh, ph) = trained
    clf = figures["classifier"]
    cell, probs = clf(xh[0])
    assert isinstance(cell, int) and probs.shape == (GRID.n_cells,) and probs.dtype == np.float32
    assert abs(float(probs.sum()) - 1.0) < 1e-5 and probs[EMPTY] == 0.0 and cell == int(probs.argmax())
    cells, probs_b = clf.batch(list(xh[:5]))
    np.testing.assert_allclose(probs_b[0], probs, atol=1e-6)
    labels = GRID.cell_of(p[:, :2])
    for c in (0, 3):
        x_, y_, yaw = clf.position(c)
        np.testing.assert_allclose([x_, y_], p[labels == c, :2].mean(0), atol=1e-9)
        assert math.isclose(yaw, math.atan2(np.sin(p[labels == c, 2]).mean(), np.cos(p[labels == c, 2]).mean()),
                            abs_tol=1e-9)
    assert all(math.isnan(v) for v in clf.position(EMPTY))
    with pytest.raises(ConfigError, match="cell"):
        clf.position(GRID.n_cells)
    ident = clf.identity
    assert ident["grid"] == GRID.as_dict() and ident["workspace"] == "synthetic"
    assert ident["input_size"] == list(INPUT) and ident["image_size"] == list(CAMERA) and len(ident["sha256"]) == 64
    assert figures["held_out"]["n_near_border"] + figures["held_out"]["n_elsewhere"] == len(xh)


def test_saved_weights_round_trip_and_manifest_keeps_other_keys(trained):
    figures, out, (_, _, xh, _) = trained
    clf = PlaceClassifier.load(out / FILE, grid=GRID, workspace="synthetic", image_size=CAMERA, input_size=INPUT)
    np.testing.assert_allclose(clf(xh[3])[1], figures["classifier"](xh[3])[1], atol=1e-6)
    np.testing.assert_array_equal(clf.table, figures["classifier"].table)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["name"] == "vgg16_tnr" and manifest["deepvo"] == {"sha256": "abc"}
    entry = manifest[NAME]
    assert entry["sha256"] == clf.sha256 and entry["held_out"]["top1"] == figures["held_out"]["top1"]
    assert entry["seed"] == 0 and entry["command"] == "pytest" and entry["train"]["frames"] == 60


@pytest.mark.parametrize("field, kwargs", [
    ("grid", {"grid": CellGrid((0.0, 0.0), (3, 2), 30.0)}),
    ("grid", {"grid": CellGrid((0.0, 0.0), (2, 3), 10.0)}),
    ("workspace", {"workspace": "district"}),
    ("input_size", {"input_size": (128, 96)}),
    ("image_size", {"image_size": (320, 240)}),
])
def test_weights_for_another_grid_size_or_workspace_are_refused(trained, field, kwargs):
    _, out, _ = trained
    with pytest.raises(WeightsError, match=f"field '{field}'.*Fix"):
        PlaceClassifier.load(out / FILE, **kwargs)


def test_wrong_shaped_image_is_refused(trained):
    clf = trained[0]["classifier"]
    for bad in (np.zeros((CAMERA[0], CAMERA[1], 3), np.uint8), np.zeros((CAMERA[1], CAMERA[0]), np.uint8),
                np.zeros((CAMERA[1], CAMERA[0], 3), np.float32)):
        with pytest.raises(ConfigError, match="field 'image'"):
            clf(bad)


def test_missing_or_corrupt_weight_file_is_refused(tmp_path):
    with pytest.raises(WeightsError, match="does not exist"):
        PlaceClassifier.load(tmp_path / FILE)
    (tmp_path / FILE).write_bytes(b"not a torch file")
    with pytest.raises(WeightsError, match="corrupt"):
        PlaceClassifier.load(tmp_path / FILE)


def test_shipped_weights_load_and_meet_the_bar():
    """The shipped district classifier: its manifest entry, sha256, grid and held-out top-1 >= 0.9."""
    from models.features import WEIGHTS_DIR, read_manifest
    from models.place_classifier import load_default as load_classifier

    entry = read_manifest().get(NAME)
    if entry is None:
        pytest.skip("no place classifier shipped yet")
    clf = load_classifier(grid=CellGrid.from_dict(entry["grid"]), workspace=entry["workspace"])
    assert clf.identity["sha256"] == entry["sha256"] and clf.workspace == "district"
    assert clf.grid == CellGrid((-120.0, -75.0), (8, 5), 30.0)  # scenes.district_roads.GRID, DSL Sec. III
    assert np.isfinite(clf.table).all()  # the training drives visit every cell
    assert entry["held_out"]["top1"] >= 0.9 and (WEIGHTS_DIR / FILE).stat().st_size < 5e6
    cell, probs = clf(np.zeros((240, 320, 3), np.uint8))
    assert probs.shape == (40,) and 0 <= cell < 40
    with pytest.raises(WeightsError, match="field 'workspace'"):
        load_classifier(workspace="campus")
