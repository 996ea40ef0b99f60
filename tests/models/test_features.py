"""The shipped feature extractor: integrity, descriptor contract, and place recognition in the lab."""
from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

import scenes
import sim  # noqa: F401  (MUJOCO_GL before mujoco)
from models.features import (
    WEIGHTS_DIR,
    FeatureExtractor,
    file_sha256,
    load_default,
    read_manifest,
)
from models.vgg import VGG16Features
from nav.errors import ConfigError, WeightsError
from nav.types import Pose2D
from sim.robot import CameraConfig
from sim.world import World

LAB_PLACES = 30
# Measured with the shipped weights (seed 0): trained 30/30 places in the lab under lights x0.4
# with the query offsets below; the untrained network of the same architecture: 2/30 to 10/30
# over init seeds 0-4 (10/30 for seed 0). Tolerance: 3 misses, and a margin of 12 places.
LAB_RECALL_MIN = 0.9
UNTRAINED_MARGIN = 0.4


@pytest.fixture(scope="module")
def extractor() -> FeatureExtractor:
    return load_default()


def test_shipped_weights_match_the_manifest(extractor: FeatureExtractor) -> None:
    manifest = read_manifest()
    path = WEIGHTS_DIR / manifest["file"]
    assert file_sha256(path) == manifest["sha256"] == extractor.identity["sha256"]
    assert path.stat().st_size <= 20e6
    assert list(extractor.net.widths) == manifest["widths"]
    assert list(extractor.input_size) == manifest["input_size"] and extractor.pooling == manifest["pooling"]


def test_descriptors_are_normalised_with_documented_shapes(extractor: FeatureExtractor) -> None:
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, size=(240, 320, 3), dtype=np.uint8) for _ in range(5)]
    g, s = extractor(images[0])
    c, h, w = extractor.spatial_shape
    iw, ih = extractor.input_size
    assert g.dtype == np.float32 and g.shape == (extractor.descriptor_dim,)
    assert s.dtype == np.float32 and s.shape == (extractor.net.widths[3], ih // 8, iw // 8) == (c, h, w)
    assert abs(float(np.linalg.norm(g)) - 1.0) < 1e-5
    assert extractor.stride == pytest.approx(320 / w)
    gb, sb = extractor.batch(images)
    assert gb.shape == (5, extractor.descriptor_dim) and sb.shape == (5, c, h, w)
    np.testing.assert_allclose(np.linalg.norm(gb, axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(gb[0], g, atol=1e-5)
    np.testing.assert_allclose(sb[0], s, rtol=1e-4, atol=1e-5)
    json.dumps(extractor.identity)  # teach maps store it as JSON


def test_identity_tells_extractors_apart(extractor: FeatureExtractor) -> None:
    other = FeatureExtractor(VGG16Features(extractor.net.widths), extractor.input_size, extractor.pooling)
    assert other.identity["sha256"] != extractor.identity["sha256"]


def test_wrong_camera_size_is_refused(extractor: FeatureExtractor) -> None:
    with pytest.raises(ConfigError, match="image_size"):
        extractor(np.zeros((480, 640, 3), np.uint8))


def test_tampered_or_missing_weights_raise_with_the_fix(tmp_path: Path) -> None:
    manifest = read_manifest()
    shutil.copytree(WEIGHTS_DIR, tmp_path / "w")
    path = tmp_path / "w" / manifest["file"]
    data = bytearray(path.read_bytes())
    data[-100] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(WeightsError, match="tnr train features") as err:
        load_default(weights_dir=tmp_path / "w")
    assert str(path) in str(err.value)
    path.unlink()
    with pytest.raises(WeightsError, match="tnr train features"):
        load_default(weights_dir=tmp_path / "w")


def _lab_views() -> tuple[list[np.ndarray], list[np.ndarray]]:
    """LAB_PLACES views along the lab loop (built lighting) and, per place, a query with every light
    at 0.4 x its intensity, 0-0.15 m to the side and turned by up to 3 deg (seeded)."""
    world = World(scenes.build("lab"), camera=CameraConfig(width=320, height=240, fovy_deg=45.0))
    m = world.model
    diffuse, ambient = m.light_diffuse.copy(), m.light_ambient.copy()
    route = world.scene.route
    rng = np.random.default_rng(2020)
    db, queries = [], []
    for s in np.arange(LAB_PLACES) * route.length / LAB_PLACES:
        xy, h = route.point_at(s), route.heading_at(s)
        m.light_diffuse[:], m.light_ambient[:] = diffuse, ambient
        world.teleport(Pose2D(float(xy[0]), float(xy[1]), h))
        db.append(world.render()[0])
        side = rng.uniform(-0.15, 0.15)
        m.light_diffuse[:], m.light_ambient[:] = 0.4 * diffuse, 0.4 * ambient
        world.teleport(Pose2D(float(xy[0] - side * math.sin(h)), float(xy[1] + side * math.cos(h)),
                              h + math.radians(rng.uniform(-3.0, 3.0))))
        queries.append(world.render()[0])
    world.close()
    return db, queries


def _recall(ext: FeatureExtractor, db: list[np.ndarray], queries: list[np.ndarray]) -> float:
    dg, _ = ext.batch(db)
    qg, _ = ext.batch(queries)
    top = np.argmax(qg @ dg.T, axis=1)  # SSM-Nav stage I: cosine top-1
    return float(np.mean(top == np.arange(len(db))))


def test_trained_extractor_recognises_lab_places_under_dimming(extractor: FeatureExtractor) -> None:
    torch.manual_seed(0)
    untrained = FeatureExtractor(VGG16Features(extractor.net.widths), extractor.input_size, extractor.pooling)
    db, queries = _lab_views()

    trained_recall, untrained_recall = _recall(extractor, db, queries), _recall(untrained, db, queries)

    assert trained_recall >= LAB_RECALL_MIN, (trained_recall, untrained_recall)
    assert trained_recall >= untrained_recall + UNTRAINED_MARGIN, (trained_recall, untrained_recall)


def test_feature_eval_command_scores_the_shipped_weights_on_a_held_out_room(capsys) -> None:
    """`tnr eval features` (the manifest's held-out protocol for any weight file): on
    the first held-out room the shipped weights find the place in the dark and very dark
    (measured 0.97 dimmed, 0.95 dark, 0.92 very dark; the untrained network 0.17 / 0.35 / 0.04
    over 8 rooms)."""
    from sim.cli import main

    assert main(["eval", "features", "--eval-rooms", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["recall_at_1"]["grid2x2"] >= 0.85
    assert out["recall_at_1_dark"] >= 0.85 and out["recall_at_1_very_dark"] >= 0.8
