"""The ORB visual odometry (nav/vo.py) on rendered lab frames with depth: it recovers the robot's
known motion; and its failures are reported, not raised."""
from __future__ import annotations

import numpy as np
import pytest

from models import vo_metrics
from nav.errors import ConfigError
from nav.types import CameraIntrinsics
from nav.vo import ORBVO, ORBVOConfig
from sim.recorder import RecordConfig, record_route
from sim.robot import CameraConfig
from sim.teleop import PursuitConfig

MOUNT = (0.45, 0.0, 0.55)  # the testbed robot's camera in its base frame (sim.robot.husky_like)


@pytest.fixture(scope="module")
def lab():
    cfg = RecordConfig(rate_hz=5.0, camera=CameraConfig(width=640, height=480, depth=True), max_frames=40,
                       pursuit=PursuitConfig(speed=0.35))
    return record_route("lab", "default", cfg)


def _run(seq, config: ORBVOConfig) -> tuple[np.ndarray, list]:
    vo = ORBVO(seq.intrinsics, config)
    results = [vo.step(seq.rgb[i], seq.depth[i]) for i in range(len(seq))]
    incs = np.array([r.increment if r.ok else np.full(3, np.nan) for r in results[1:]])
    return incs, results


def test_vo_recovers_the_known_motion_of_the_robot(lab):
    """Measured (640 x 480, 5 Hz, 0.35 m/s, 40 frames of the lab loop): every frame tracked with
    ~550 PnP inliers; per-step RMS error dx 3.6 mm, dy 12 mm, yaw 0.12 deg on 70 mm steps; composed
    over the 2.7 m driven, 3.1 cm and 0.3 deg off at the end. Tolerances: about 3x those."""
    incs, results = _run(lab, ORBVOConfig(mount_xyz=MOUNT))
    assert all(r.ok for r in results[1:]) and results[0].reason == "first_frame"
    assert min(r.n_inliers for r in results[1:]) >= 100
    err = incs - vo_metrics.increments(lab.base_pose)
    rms = np.sqrt((err ** 2).mean(axis=0))
    assert rms[0] < 0.012 and rms[1] < 0.035 and np.degrees(rms[2]) < 0.35
    est = vo_metrics.compose(incs, lab.base_pose[0])
    assert np.hypot(*(est[-1, :2] - lab.base_pose[-1, :2])) < 0.10
    assert abs(np.degrees(est[-1, 2] - lab.base_pose[-1, 2])) < 1.0


def test_a_blank_view_is_reported_as_lost_and_bad_frames_are_refused():
    cam = CameraIntrinsics(320, 240, np.radians(45.0))
    vo = ORBVO(cam)
    grey, depth = np.full((240, 320, 3), 128, np.uint8), np.full((240, 320), 3.0, np.float32)
    assert vo.step(grey, depth).reason == "first_frame"
    r = vo.step(grey, depth)
    assert not r.ok and r.reason == "too_few_features" and r.increment is None
    assert r.tracking()["ok"] == 0.0
    with pytest.raises(ConfigError, match="depth"):
        vo.step(grey, None)
    with pytest.raises(ConfigError, match="320 x 240"):
        vo.step(np.zeros((120, 160, 3), np.uint8), depth)
    with pytest.raises(ConfigError, match="ORBVOConfig.ratio"):
        ORBVOConfig(ratio=1.5)
    with pytest.raises(ConfigError, match="ORBVOConfig.scale_factor"):
        ORBVOConfig(scale_factor=1.0)


def test_on_a_dark_drive_the_orb_parameters_change_the_error():
    """The dark lab (raw renders, no torch, mean brightness ~22 of 255), 60 frames at 640 x 480:
    a lost frame counts as no motion. Measured: the defaults (1.2, 8 levels, ratio 0.9) lose 5 %
    of the frames and end with an unaligned ATE of 1.12 m; (1.39, 2 levels, ratio 0.6), a corner of
    the tuning agent's grid, lose 56 % and reach 2.23 m. Asserted: at least 25 points more frames
    lost and 1.3x the ATE."""
    from sim.perturb.lighting import Lighting

    cfg = RecordConfig(rate_hz=5.0, camera=CameraConfig(width=640, height=480, depth=True), max_frames=60,
                       pursuit=PursuitConfig(speed=0.35))
    seq = record_route("lab", "default", cfg, perturbations=(Lighting(level="dark", torch=False),))

    def lost_and_ate(config: ORBVOConfig) -> tuple[float, float]:
        incs, results = _run(seq, config)
        est = vo_metrics.compose(np.nan_to_num(incs, nan=0.0), seq.base_pose[0])
        ate = float(np.sqrt(np.mean(np.sum((est[:, :2] - seq.base_pose[:, :2]) ** 2, axis=1))))
        return float(np.mean([not r.ok for r in results[1:]])), ate

    lost_d, ate_d = lost_and_ate(ORBVOConfig(mount_xyz=MOUNT))
    lost_c, ate_c = lost_and_ate(ORBVOConfig(scale_factor=1.39, n_levels=2, ratio=0.6, mount_xyz=MOUNT))
    assert lost_c >= lost_d + 0.25 and ate_c >= 1.3 * ate_d
