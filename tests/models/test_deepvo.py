"""DeepVO: shapes, the stateful wrapper, DSL eq. (3), flip augmentation, learning, weight files."""
from __future__ import annotations

import json
from dataclasses import replace

import cv2
import numpy as np
import pytest
import torch

from models import vo_metrics
from models.deepvo import (
    DeepVO,
    DeepVOConfig,
    DeepVONet,
    compose_torch,
    deepvo_loss,
    load_weights,
    round_to_storage,
    save_weights,
)
from models.train_deepvo import (
    Args,
    calibrate_scale,
    fit,
    flip_labels,
    label_stats,
    make_batch,
    prepare,
    train,
    write_manifest_section,
)
from nav.errors import ConfigError, WeightsError

SMALL = DeepVOConfig(input_size=(64, 64), widths=(8, 8, 16, 16, 16, 16, 32, 32, 32), squeeze=16, hidden=32)
CAMERA = (80, 60)


@pytest.fixture(autouse=True)
def one_thread():
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


def moving_texture(n: int, seed: int, size: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """A synthetic drive: crops of a smooth random texture that pan left/right by dyaw and slide
    up/down by dx each frame, with (dx, dy, dyaw) drawn per frame; returns (frames, poses)."""
    rng = np.random.default_rng(seed)
    tex = cv2.GaussianBlur(rng.integers(0, 256, (600, 600, 3), dtype=np.uint8), (0, 0), 2.0)
    tex = cv2.normalize(tex, None, 0, 255, cv2.NORM_MINMAX)
    su = rng.integers(-3, 4, n - 1)  # px of pan per frame
    sv = rng.integers(0, 4, n - 1)   # px of slide per frame
    u = 250 + np.concatenate([[0], np.cumsum(su)])
    v = 250 + np.concatenate([[0], np.cumsum(sv)])
    ar = np.arange(size)
    frames = np.stack([tex[(b + ar)[:, None] % 600, (a + ar)[None, :] % 600] for a, b in zip(u, v)])  # wraps
    incs = np.stack([0.1 * sv, np.zeros(n - 1), 0.02 * su], 1)  # a pan is a turn, a slide a forward step
    return frames, vo_metrics.compose(incs)


def test_network_maps_pairs_to_increments_and_starts_at_the_prior():
    cfg = replace(SMALL, label_mean=(0.25, 0.0, 0.01))
    net = DeepVONet(cfg).eval()
    out, (h, c) = net(torch.randn(2, 5, 6, 64, 64))
    assert out.shape == (2, 5, 3) and h.shape == (cfg.lstm_layers, 2, cfg.hidden)
    np.testing.assert_allclose(out.detach().numpy(), np.broadcast_to([0.25, 0.0, 0.01], (2, 5, 3)), atol=1e-7)


def test_default_network_is_small():
    net = DeepVONet()
    assert sum(p.numel() for p in net.parameters()) < 1.3e6  # < 2.6 MB as stored (float16)
    assert net.feature_hw == (2, 2)  # 72 and 96 px after six stride-2 stages


def test_input_smaller_than_64_px_is_refused():
    with pytest.raises(ConfigError, match="input_size"):
        DeepVOConfig(input_size=(64, 48))


def test_wrapper_returns_none_first_then_increments_and_resets():
    vo = DeepVO(DeepVONet(SMALL), image_size=CAMERA)
    frames = np.random.default_rng(0).integers(0, 256, (6, CAMERA[1], CAMERA[0], 3), dtype=np.uint8)
    assert vo(frames[0]) is None
    incs = [vo(f) for f in frames[1:]]
    assert all(isinstance(d, np.ndarray) and d.shape == (3,) and d.dtype == np.float64 for d in incs)
    vo.reset()
    assert vo(frames[0]) is None
    again = [vo(f) for f in frames[1:]]
    np.testing.assert_allclose(again, incs, atol=1e-6)  # reset forgets the LSTM state too


@pytest.mark.parametrize("reset_every", [None, 2])
def test_batch_evaluation_equals_frame_by_frame_calls(reset_every):
    net = DeepVONet(replace(SMALL, label_scale=(1.0, 1.0, 1.0)))
    torch.nn.init.normal_(net.head.weight, std=0.5)  # a non-trivial head, so the LSTM state matters
    vo = DeepVO(net, image_size=CAMERA, reset_every=reset_every)
    frames = np.random.default_rng(1).integers(0, 256, (7, CAMERA[1], CAMERA[0], 3), dtype=np.uint8)
    vo(frames[0])
    steps = np.stack([vo(f) for f in frames[1:]])
    np.testing.assert_allclose(vo.sequence(frames), steps, atol=1e-5)
    assert np.abs(np.diff(steps, axis=0)).max() > 1e-4


def test_wrapper_refuses_frames_of_another_size_or_type():
    vo = DeepVO(DeepVONet(SMALL), image_size=CAMERA)
    with pytest.raises(ConfigError, match="image_size"):
        vo(np.zeros((240, 320, 3), np.uint8))
    with pytest.raises(ConfigError, match="uint8"):
        vo(np.zeros((CAMERA[1], CAMERA[0], 3), np.float32))
    assert vo.identity["input_size"] == [64, 64] and len(vo.identity["sha256"]) == 64


def test_loss_is_dsl_eq3_with_alpha_100():
    pred = torch.tensor([[[0.3, 0.1, 0.02], [0.2, 0.0, -0.01]]])
    target = torch.tensor([[[0.25, 0.0, 0.0], [0.2, 0.05, 0.01]]])
    # frame 1: 0.05^2 + 0.1^2 + 100 * 0.02^2; frame 2: 0.05^2 + 100 * 0.02^2; summed over frames
    hand = (0.0025 + 0.01 + 0.04) + (0.0025 + 0.04)
    assert float(deepvo_loss(pred, target)) == pytest.approx(hand, rel=1e-5)
    assert float(deepvo_loss(pred, target, alpha=1.0)) == pytest.approx(0.015 + 0.0004 + 0.0004, rel=1e-5)


def test_loss_wraps_yaw_across_pi():
    pred, target = torch.tensor([[[0.0, 0.0, np.pi - 0.01]]]), torch.tensor([[[0.0, 0.0, -np.pi + 0.01]]])
    assert float(deepvo_loss(pred, target)) == pytest.approx(100 * 0.02 ** 2, rel=1e-3)


def test_composed_poses_match_numpy_composition():
    incs = np.random.default_rng(2).normal(0, [0.3, 0.05, 0.1], (1, 9, 3))
    np.testing.assert_allclose(compose_torch(torch.tensor(incs))[0].numpy(), vo_metrics.compose(incs[0])[1:], atol=1e-9)


def test_flip_mirrors_the_labels_of_a_mirrored_drive():
    frames, poses = moving_texture(30, seed=3)
    mirrored = poses * [1.0, -1.0, -1.0]  # the world reflected in the robot's start x-axis
    labels = torch.tensor(vo_metrics.increments(poses))
    np.testing.assert_allclose(flip_labels(labels).numpy(), vo_metrics.increments(mirrored), atol=1e-12)

    data = prepare([(frames, poses)], (64, 64))
    args = Args(flip=True, brightness=0.0, seq_len=4)
    starts = np.array([[0, 5]] * 16)
    x, y = make_batch(data, starts, 4, args, torch.Generator().manual_seed(0))
    plain, plain_y = make_batch(data, starts[:1], 4, replace(args, flip=False), torch.Generator().manual_seed(0))
    flipped = np.array([not torch.equal(x[b], plain[0]) for b in range(16)])
    assert 0 < flipped.sum() < 16
    for b in range(16):
        want_x, want_y = (plain[0].flip(-1), flip_labels(plain_y[0])) if flipped[b] else (plain[0], plain_y[0])
        assert torch.equal(x[b], want_x) and torch.allclose(y[b], want_y)


def test_stride_two_pairs_frames_two_apart_with_their_composed_increment():
    frames, poses = moving_texture(30, seed=4)
    data = prepare([(frames, poses)], (64, 64))
    args = Args(flip=False, brightness=0.0, seq_len=4, strides=(1, 2))
    starts = np.array([[0, 3]] * 24)
    x, y = make_batch(data, starts, 4, args, torch.Generator().manual_seed(0))
    one, _ = make_batch(data, starts[:1], 4, replace(args, strides=(1,)), torch.Generator().manual_seed(0))
    two, _ = make_batch(data, starts[:1], 4, replace(args, strides=(2,)), torch.Generator().manual_seed(0))
    want = {1: vo_metrics.increments(poses[3:8]), 2: vo_metrics.increments(poses[3:12:2])}
    seen = set()
    for b in range(24):
        k = 1 if torch.equal(x[b], one[0]) else 2
        assert k == 1 or torch.equal(x[b], two[0])
        np.testing.assert_allclose(y[b].numpy(), want[k], atol=1e-6)
        seen.add(k)
    assert seen == {1, 2}
    assert float(want[2][:, 0].mean()) > 1.5 * float(want[1][:, 0].mean())  # the steps are longer
    with pytest.raises(ConfigError, match="strides"):
        Args(strides=(0,))
    mean2 = label_stats(data, flip=False, strides=(1, 2))[0]
    assert mean2[0] == pytest.approx(0.5 * (vo_metrics.increments(poses)[:14, 0].mean()
                                            + vo_metrics.increments(poses[::2])[:, 0].mean()), rel=1e-9)


def test_a_few_dozen_steps_learn_the_motion_of_a_moving_texture():
    # measured (seed 0): the held-out loss falls from 0.73 (the constant prior) to 0.085 in 40 steps;
    # with GroupNorm instead of BatchNorm it stays at 0.73, without the encoder skip into the head
    # it needs ~200 steps
    train_data = prepare([moving_texture(400, seed=4)], (64, 64))
    held = prepare([moving_texture(60, seed=5)], (64, 64))
    args = Args(seed=0, steps=40, batch=4, seq_len=4, lr=1e-2, flip=False, brightness=0.0, compose_weight=0.0,
                input_size=(64, 64))
    mean, std = label_stats(train_data, flip=False)
    torch.manual_seed(0)
    net = DeepVONet(replace(SMALL, dropout=0.0, label_mean=tuple(mean), label_scale=tuple(std)))
    x, y = make_batch(held, np.array([[0, s] for s in range(0, 55, 5)]), 4, args, torch.Generator())

    def held_loss() -> float:
        net.eval()
        with torch.no_grad():
            return float(deepvo_loss(net(x)[0], y))

    before = held_loss()
    stats = fit(net, train_data, args)
    after = held_loss()
    assert stats["steps"] == 40 and not stats["stopped_by_time_budget"]
    assert after < before / 3, (before, after)


def test_weights_round_trip_and_refusals(tmp_path):
    net = DeepVONet(SMALL)
    torch.nn.init.normal_(net.head.weight, std=0.5)
    round_to_storage(net)  # the file stores float16: a rounded network reloads exactly
    path = save_weights(net, tmp_path / "vo.pt", {"workspace": "campus", "image_size": list(CAMERA)})
    loaded, meta = load_weights(path, input_size=(64, 64), workspace="campus")
    x = torch.randn(1, 3, 6, 64, 64)
    net.eval()
    assert torch.equal(loaded(x)[0], net(x)[0]) and meta["image_size"] == list(CAMERA)

    with pytest.raises(WeightsError, match=r"input_size.*--input-size 128x96"):
        load_weights(path, input_size=(128, 96))
    with pytest.raises(WeightsError, match="workspace 'campus'"):
        load_weights(path, workspace="district")
    torch.save({"features.0.weight": torch.zeros(3)}, tmp_path / "vgg.pt")
    with pytest.raises(WeightsError, match="not a DeepVO weight file"):
        load_weights(tmp_path / "vgg.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(WeightsError, match="corrupt"):
        load_weights(tmp_path / "junk.pt")
    with pytest.raises(WeightsError, match="does not exist"):
        load_weights(tmp_path / "missing.pt")


def test_manifest_section_leaves_other_keys_alone(tmp_path):
    original = {"name": "vgg16_tnr", "sha256": "abc", "widths": [16, 32]}
    (tmp_path / "manifest.json").write_text(json.dumps(original, indent=2) + "\n")
    write_manifest_section(tmp_path, {"file": "deepvo.pt", "sha256": "def"})
    after = json.loads((tmp_path / "manifest.json").read_text())
    assert {k: after[k] for k in original} == original and after["deepvo"]["file"] == "deepvo.pt"
    assert (tmp_path / "manifest.json").read_text().startswith('{\n  "name": "vgg16_tnr"')


def test_train_writes_weights_and_figures(tmp_path):
    (tmp_path / "manifest.json").write_text(json.dumps({"name": "vgg16_tnr"}, indent=2) + "\n")
    drive = moving_texture(40, seed=6)
    args = Args(steps=2, batch=2, seq_len=4, input_size=(64, 64), widths=SMALL.widths, hidden=16, threads=1,
                out=tmp_path, workspace="synthetic", progress=False)
    fig = train(args, [drive], [moving_texture(30, seed=7)])
    assert fig["held_out"]["segments"] == 0 and fig["train"]["steps"] == 2  # 30 frames of 0.1 m: no 50 m segment
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["name"] == "vgg16_tnr" and manifest["deepvo"]["sha256"] == fig["sha256"]
    net, meta = load_weights(tmp_path / "deepvo.pt", workspace="synthetic")
    assert meta["image_size"] == [64, 64] and net.config.hidden == 16


def test_scale_calibration_fits_the_step_length_on_the_training_drives_and_survives_the_file(tmp_path):
    drive = moving_texture(60, seed=8)
    data = prepare([drive], (64, 64))
    true_dx = float(np.concatenate(data.labels)[:, 0].mean())
    net = DeepVONet(replace(SMALL, label_mean=(0.8 * true_dx, 0.0, 0.0)))  # untrained: 20 % short steps
    round_to_storage(net)
    fig = calibrate_scale(net, data, reset_every=4)
    assert fig["dx_gain"] == pytest.approx(1.25, rel=1e-3)
    assert fig["train_dx_bias_before_m"] == pytest.approx(-0.2 * true_dx, rel=1e-3)
    assert abs(fig["train_dx_bias_after_m"]) < 1e-3 * true_dx
    net.eval()
    x = torch.randn(1, 2, 6, 64, 64)
    np.testing.assert_allclose(net(x)[0][0, :, 0].detach().numpy(), true_dx, rtol=1e-3)
    loaded, _ = load_weights(save_weights(net, tmp_path / "vo.pt", {}))
    assert loaded.config.output_gain == net.config.output_gain and torch.equal(loaded(x)[0], net(x)[0])
    with pytest.raises(ConfigError, match="output_gain"):
        replace(SMALL, output_gain=(0.0, 1.0, 1.0))
    blob = torch.load(tmp_path / "vo.pt", weights_only=True)
    blob["config"]["output_gain"] = [float("nan"), 1.0, 1.0]
    torch.save(blob, tmp_path / "bad.pt")
    with pytest.raises(WeightsError, match=r"bad\.pt.*output_gain"):
        load_weights(tmp_path / "bad.pt")
