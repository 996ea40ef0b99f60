"""The tuning agent's sequences (sim/tuning_data.py): the set and its split, the hand-held camera's
6-DoF walk, lighting that changes mid-sequence, the corridor scene."""
from __future__ import annotations

import numpy as np
import pytest

import scenes
from nav.errors import ConfigError
from sim import tuning_data
from sim.perturb import LightingChange
from sim.recorder import RecordConfig, record_route
from sim.tuning import camera_poses


def test_the_sequence_set_spans_the_difficulties_and_is_split():
    seqs = tuning_data.SEQUENCES
    assert len(seqs) >= 12 and len({s.name for s in seqs}) == len(seqs)
    assert sum(s.handheld for s in seqs) >= 3
    train, test = tuning_data.split("train"), tuning_data.split("test")
    assert len(train) == 4 and len(test) == len(seqs) - 4
    assert {s.scene for s in seqs} >= {"room", "lab", "corridor", "district"}
    with pytest.raises(ConfigError, match="no tuning sequence"):
        tuning_data.by_name("MH01")


def test_a_handheld_walk_moves_the_camera_in_six_degrees_of_freedom():
    spec = tuning_data.TuningSequence("hh", "test", "a walk", "lab", handheld=True, frames=40, seed=3)
    seq = tuning_data.record_sequence(spec)
    T = camera_poses(seq)
    z = seq.cam_pos[:, 2]
    up = T[:, :3, 1] @ np.array([0.0, 0.0, -1.0])  # OpenCV's y points down: -y . world z = cos(tilt)
    roll = np.degrees(np.arctan2(T[:, 2, 0], -T[:, 2, 1]))
    assert z.min() > 1.0 and np.ptp(z) > 0.03  # hand height 1.35 +- 0.15 m
    assert np.degrees(np.arccos(np.clip(up, -1, 1))).max() > 2.0  # it tilts
    assert np.ptp(roll) > 2.0  # and rolls
    assert np.hypot(*np.diff(seq.cam_pos[:, :2], axis=0).T).mean() > 0.03  # walking: 0.6 m/s at 10 Hz
    # the robot body that carries the camera is hidden: nothing nearer than the lab's walls and furniture
    assert float(np.median(seq.depth[:, -10:, :])) > 0.5
    assert np.all(seq.odom == 0.0)


def test_lighting_can_change_mid_sequence():
    cfg = RecordConfig(rate_hz=10.0, camera=tuning_data.CAMERA, max_frames=25)
    seq = record_route("lab", "default", cfg, perturbations=(LightingChange(at_s=0.5, duration_s=1.0, factor=0.1),))
    brightness = seq.rgb.reshape(len(seq), -1).mean(axis=1)
    # measured: 145 before the change, ~25 after it
    assert brightness[:5].min() > 100 and brightness[-5:].max() < 0.35 * brightness[:5].mean()
    assert LightingChange(at_s=1.0, duration_s=2.0, factor=0.5).level_at(2.0) == pytest.approx(0.75)
    with pytest.raises(ConfigError, match="lighting-change.factor"):
        LightingChange(factor=-1.0)


def test_the_corridor_is_feature_sparse_plain_and_repetitive_with_doors():
    from sim.recorder import make_world
    from nav.orb import detect, ORBSettings
    import cv2

    counts = {}
    for variant in ("plain", "repetitive"):
        w = make_world("corridor", variant, RecordConfig(camera=tuning_data.CAMERA))
        img = cv2.cvtColor(w.observe().image, cv2.COLOR_RGB2GRAY)
        counts[variant] = len(detect(ORBSettings(213, edge_threshold=19).make(), img))
        w.close()
    # measured: 105 and 213 (the budget) keypoints
    assert counts["plain"] < 0.7 * counts["repetitive"]
    assert scenes.build("corridor", "default").variant == "plain"
