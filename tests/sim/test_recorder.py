"""The sequence recorder: a drive's frames, ground-truth poses and timestamps survive a save and a
load, the camera pose agrees with the base pose and the camera mount, the same seed gives the same
frames, and a file with a dropped or repeated frame or another format version is refused."""
from __future__ import annotations

import json
import math
from dataclasses import fields, replace
from pathlib import Path

import mujoco
import numpy as np
import pytest

from nav.errors import ConfigError, SequenceError
from sim.recorder import FORMAT_VERSION, RecordConfig, Sequence, make_world, record, record_route
from sim.robot import CameraConfig, husky_like

SMALL = CameraConfig(width=64, height=48, depth=True)
THREE_SECONDS = RecordConfig(rate_hz=10.0, camera=SMALL, max_frames=30)


@pytest.fixture(scope="module")
def lab_seq() -> Sequence:
    return record_route("lab", config=THREE_SECONDS)


@pytest.fixture(scope="module")
def lab_file(lab_seq: Sequence, tmp_path_factory) -> Path:
    return lab_seq.save(tmp_path_factory.mktemp("seq") / "lab.npz")


def _mount() -> tuple[np.ndarray, np.ndarray]:
    """The camera's position (m) and axes (columns x, y, z) in the robot's root frame, from its MJCF."""
    root = husky_like().load()
    cam = root.find("camera", "front")
    x, y = np.asarray(cam.xyaxes[:3], float), np.asarray(cam.xyaxes[3:], float)
    return np.asarray(cam.parent.pos, float) + np.asarray(cam.pos, float), np.stack([x, y, np.cross(x, y)], 1)


def _edited(seq: Sequence, keep: np.ndarray) -> Sequence:
    """`seq` with its frames re-indexed by `keep` (drops or repeats frames), timestamps included."""
    return replace(seq, **{n: getattr(seq, n)[keep] for n in ("t", "rgb", "depth", "base_pose", "cam_pos",
                                                               "cam_quat", "odom")})


def test_round_trip_keeps_every_array_and_the_metadata(lab_seq: Sequence, lab_file: Path) -> None:
    n, (w, h) = len(lab_seq), (SMALL.width, SMALL.height)
    assert n == 30
    np.testing.assert_allclose(np.diff(lab_seq.t), 0.1, atol=1e-9)
    assert lab_seq.rgb.shape == (n, h, w, 3) and lab_seq.rgb.dtype == np.uint8
    assert lab_seq.depth.shape == (n, h, w) and lab_seq.depth.dtype == np.float32
    assert 0.05 < float(np.median(lab_seq.depth)) < 20.0  # metres, inside the 14 m x 10 m lab
    moved = float(np.linalg.norm(lab_seq.base_pose[-1, :2] - lab_seq.base_pose[0, :2]))
    assert moved > 0.5, moved  # ~3 s at up to 0.35 m/s: the teleoperator drove
    assert lab_seq.odom[-1, 0] == pytest.approx(moved, rel=0.1)
    loaded = Sequence.load(lab_file)
    for f in fields(Sequence):
        a, b = getattr(lab_seq, f.name), getattr(loaded, f.name)
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and np.array_equal(a, b), f.name
        else:
            assert a == b, f.name
    assert loaded.scene == "lab" and loaded.route == "lab/default" and loaded.rate_hz == 10.0 and loaded.seed == 0
    assert loaded.config["camera"]["width"] == 64 and loaded.config["max_frames"] == 30
    assert loaded.frame(5).odom.d_distance == pytest.approx(loaded.odom[5, 0] - loaded.odom[4, 0])


def test_camera_pose_is_base_pose_plus_the_turned_mount_offset(lab_seq: Sequence) -> None:
    """Camera position = base position + R(yaw) * mount offset, to 1 cm, and the camera looks along
    the base's heading, to 1 deg, once the start-up pitch has settled (t >= 1 s: accelerating from
    rest the chassis pitches on its sprung casters by up to 2.5 deg, 2.6 cm at the camera, measured).
    At every frame, pitch or not, the base pose recovered from the 6-DoF camera pose through the
    rigid mount is the recorded one to 1 mm and 0.05 deg: image, camera and base share an instant."""
    mount, R_cb = _mount()
    assert mount == pytest.approx([0.45, 0.0, 0.55])
    base, yaw = lab_seq.base_pose[:, :2], lab_seq.base_pose[:, 2]
    np.testing.assert_allclose(np.linalg.norm(lab_seq.cam_quat, axis=1), 1.0, atol=1e-9)
    forward = []
    for k, (q, p) in enumerate(zip(lab_seq.cam_quat, lab_seq.cam_pos)):
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, q)
        R_base = R.reshape(3, 3) @ R_cb.T  # the robot's orientation, from the camera's
        origin = p - R_base @ mount
        assert np.linalg.norm(origin[:2] - base[k]) < 1e-3, k
        assert abs(math.remainder(math.atan2(R_base[1, 0], R_base[0, 0]) - yaw[k], math.tau)) < math.radians(0.05), k
        forward.append(-R.reshape(3, 3)[:, 2])  # MuJoCo cameras look along their -z
    level = lab_seq.t >= 1.0
    c, s = np.cos(yaw), np.sin(yaw)
    expect = np.stack([base[:, 0] + c * mount[0] - s * mount[1], base[:, 1] + s * mount[0] + c * mount[1],
                       np.full(len(yaw), mount[2])], 1)  # the lab floor is at z = 0
    err = np.linalg.norm(lab_seq.cam_pos - expect, axis=1)
    assert err[level].max() < 0.01, err
    heading = np.stack([c, s, np.zeros_like(c)], 1)
    angle = np.degrees(np.arccos(np.clip(np.sum(np.asarray(forward) * heading, axis=1), -1.0, 1.0)))
    assert angle[level].max() < 1.0, angle


def test_same_seed_gives_identical_frames_and_another_seed_other_noise() -> None:
    noisy = RecordConfig(rate_hz=10.0, camera=CameraConfig(width=48, height=36, auto_exposure=True), max_frames=8)
    a = record_route("lab", config=replace(noisy, seed=3))
    b = record_route("lab", config=replace(noisy, seed=3))
    c = record_route("lab", config=replace(noisy, seed=4))
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.base_pose, b.base_pose)
    assert not np.array_equal(a.rgb, c.rgb)  # the sensor's read noise is drawn from the seed
    np.testing.assert_array_equal(a.base_pose, c.base_pose)  # noise in the image, not in the drive


def test_a_dropped_frame_is_refused_naming_the_frame(lab_seq: Sequence, tmp_path: Path) -> None:
    path = _edited(lab_seq, np.delete(np.arange(len(lab_seq)), 7)).save(tmp_path / "dropped.npz")
    with pytest.raises(SequenceError, match=r"frame 7 .*1 frame\(s\) dropped") as err:
        Sequence.load(path)
    assert str(path) in str(err.value) and "re-record" in str(err.value)


def test_a_duplicated_frame_is_refused_naming_the_frame(lab_seq: Sequence, tmp_path: Path) -> None:
    path = _edited(lab_seq, np.insert(np.arange(len(lab_seq)), 8, 7)).save(tmp_path / "duplicated.npz")
    with pytest.raises(SequenceError, match=r"frame 8 .*repeats frame 7") as err:
        Sequence.load(path)
    assert str(path) in str(err.value)


def test_another_format_version_is_refused(lab_file: Path, tmp_path: Path) -> None:
    with np.load(lab_file) as z:
        arrays = {k: z[k] for k in z.files}
    header = json.loads(bytes(arrays["header"]).decode())
    header["format_version"] = FORMAT_VERSION + 98
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    path = tmp_path / "future.npz"
    np.savez_compressed(path, **arrays)
    with pytest.raises(SequenceError, match=f"format_version {FORMAT_VERSION + 98}.*re-record") as err:
        Sequence.load(path)
    assert str(path) in str(err.value)


def test_a_wrong_shape_or_a_missing_file_names_the_field_or_the_path(lab_seq: Sequence, tmp_path: Path) -> None:
    with pytest.raises(SequenceError, match="field 'rgb' must be a uint8 array"):
        replace(lab_seq, rgb=lab_seq.rgb.astype(np.float32))
    with pytest.raises(SequenceError, match="no sequence at .*nothing.npz"):
        Sequence.load(tmp_path / "nothing.npz")


def test_a_world_with_another_camera_or_an_off_grid_rate_is_refused() -> None:
    world = make_world("lab", config=RecordConfig(camera=CameraConfig(width=32, height=24)))
    try:
        with pytest.raises(ConfigError, match="camera=config.camera"):
            record(world, RecordConfig(camera=CameraConfig(width=64, height=48)))
        with pytest.raises(ConfigError, match="rate_hz.*whole number of physics steps"):
            record(world, RecordConfig(rate_hz=30.0, camera=CameraConfig(width=32, height=24)))
    finally:
        world.close()
