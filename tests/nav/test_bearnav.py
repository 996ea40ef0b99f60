"""Specification of the Bear-Nav baseline (stroll_bearnav) on synthetic images: ORB offset from the
displacement histogram, the ratio test, the steering and speed law, odometry-only position, config."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from nav.bearnav import BearNav, BearNavConfig, feature_offset
from nav.orb import PointFeatures, detect, ratio_matches
from nav.errors import ConfigError, TeachMapError
from nav.teachmap import TeachMap
from nav.types import CameraIntrinsics, Frame, Odometry

CAM = CameraIntrinsics(160, 120, math.radians(45.0))  # the trials' default camera
SPACING = 0.2


def _texture(seed: int, h: int = 120, w: int = 320) -> np.ndarray:
    """Grey rectangles on grey: plenty of ORB corners, none of them repeated."""
    rng = np.random.default_rng(seed)
    img = np.full((h, w), 128, np.uint8)
    for _ in range(160):
        x, y, sw, sh = rng.integers(0, w), rng.integers(0, h), rng.integers(4, 24), rng.integers(4, 24)
        cv2.rectangle(img, (int(x), int(y)), (int(x + sw), int(y + sh)), int(rng.integers(0, 256)), -1)
    return img


def _view(big: np.ndarray, shift: int, x0: int = 80) -> np.ndarray:
    """The 160 px window of `big` in which its content appears `shift` px further right than at shift 0."""
    return np.ascontiguousarray(big[:, x0 - shift: x0 - shift + CAM.width])


def _features(xy: list[tuple[float, float]]) -> PointFeatures:
    return PointFeatures(np.asarray(xy, dtype=np.float32).reshape(-1, 2), np.zeros((len(xy), 32), np.uint8))


@pytest.mark.parametrize("shift", [-23, -12, -5, -1, 0, 2, 7, 13, 24, 40])
def test_offset_of_a_shifted_view_equals_the_shift(shift: int) -> None:
    config = BearNavConfig()
    bin_px, max_dy_px, _ = config.scaled(CAM)
    orb, big = config.make_orb(), _texture(1)
    key, query = detect(orb, _view(big, 0)), detect(orb, _view(big, shift))
    found = feature_offset(key, query, ratio_matches(key, query, config.ratio), config.n_bins, bin_px, max_dy_px)
    assert found.offset_px == pytest.approx(shift, abs=1.0)
    assert found.n_votes >= 15


def test_offset_follows_the_majority_and_ignores_outliers_and_vertical_mismatches() -> None:
    # 20 matches moved +12 px (with +-1 px noise), 8 consistent outliers at -30 px, 30 matches at
    # +60 px that also moved 20 px vertically (beyond the 12.5 px gate at 160 px width).
    rng = np.random.default_rng(3)
    n_in, n_out, n_dy = 20, 8, 30
    key_xy = rng.uniform([20, 20], [140, 100], size=(n_in + n_out + n_dy, 2))
    moved = key_xy.copy()
    moved[:n_in, 0] += 12 + rng.uniform(-1, 1, n_in)
    moved[n_in:n_in + n_out, 0] -= 30
    moved[n_in + n_out:] += [60, 20]
    pairs = np.stack([np.arange(len(key_xy))] * 2, axis=1)
    config = BearNavConfig()
    bin_px, max_dy_px, _ = config.scaled(CAM)
    key, query = _features(key_xy), _features(moved)
    found = feature_offset(key, query, pairs, config.n_bins, bin_px, max_dy_px)
    assert found.offset_px == pytest.approx(np.mean(query.xy[:n_in, 0] - key.xy[:n_in, 0]), abs=1e-4)
    assert found.n_votes == n_in and found.n_matches == len(pairs)


def test_no_matches_give_zero_offset_and_zero_votes() -> None:
    found = feature_offset(_features([]), _features([]), np.zeros((0, 2), int), 41, 5.0, 12.5)
    assert (found.offset_px, found.n_matches, found.n_votes) == (0.0, 0, 0)


def test_ratio_test_drops_ambiguous_matches() -> None:
    rng = np.random.default_rng(7)
    a, b = rng.integers(0, 256, (2, 32), dtype=np.uint8)

    def flip(d: np.ndarray, bits: list[int]) -> np.ndarray:
        bitarr = np.unpackbits(d.copy())
        bitarr[bits] ^= 1
        return np.packbits(bitarr)

    # query: a with 2 bits flipped (a clear match), b with 10 and with 11 other bits flipped (two
    # near-equal candidates: 10 < 0.7 * 11 fails), and random descriptors ~128 bits away.
    query = np.stack([flip(a, [0, 1]), flip(b, list(range(10))), flip(b, list(range(100, 111))),
                      *rng.integers(0, 256, (5, 32), dtype=np.uint8)])
    key, q = PointFeatures(np.zeros((2, 2), np.float32), np.stack([a, b])), PointFeatures(np.zeros((8, 2), np.float32), query)
    assert ratio_matches(key, q, 0.7).tolist() == [[0, 0]]
    assert ratio_matches(key, q, 1.0).tolist() == [[0, 0], [1, 1]]  # without the test, b's best match is kept


def test_pixel_constants_scale_to_our_camera() -> None:
    config = BearNavConfig()
    bin_px, max_dy_px, gain = config.scaled(CAM)
    assert bin_px == pytest.approx(20.0 * 160 / 640) and max_dy_px == pytest.approx(50.0 * 160 / 640)
    # the same turn rate per radian of bearing as 0.001 rad/s per px at the 640 px, 60 deg reference
    assert gain * CAM.fx == pytest.approx(0.001 * 320 / math.tan(math.radians(30)))


def _teach_map(k: int = 6, closed: bool = True, velocity: tuple[float, float] = (0.3, 0.1)) -> tuple[TeachMap, list]:
    bigs = [_texture(100 + i) for i in range(k)]
    tm = TeachMap(s=np.arange(k) * SPACING, global_desc=np.zeros((k, 1), np.float32),
                  spatial=np.zeros((k, 1, 1, 1), np.float16), velocities=np.tile(np.float32(velocity), (k, 1)),
                  intrinsics=CAM, extractor={}, route_length=k * SPACING, closed=closed,
                  images=np.stack([_view(b, 0) for b in bigs]))
    return tm, bigs


def _frame(gray: np.ndarray, distance: float) -> Frame:
    return Frame(0.0, cv2.cvtColor(gray, cv2.COLOR_GRAY2RGB), None, Odometry(distance, 0.0, 0.0, 0.0))


@pytest.mark.parametrize("shift", [-9, 6])
def test_step_replays_taught_velocities_and_turns_against_the_offset(shift: int) -> None:
    tm, bigs = _teach_map()
    nav = BearNav()
    nav.start(tm)
    _, _, gain = nav.config.scaled(CAM)
    nav.step(_frame(_view(bigs[0], 0), 5.0))  # odometry need not start at 0: distance counts from here
    cmd = nav.step(_frame(_view(bigs[3], shift), 5.0 + 3 * SPACING))
    tel = nav.telemetry()
    assert tel["keyframe"] == 3 and tel["estimate_m"] == pytest.approx(3 * SPACING)
    assert tel["offset_px"] == pytest.approx(shift, abs=1.0)
    # scene right of where it was taught (offset > 0) -> turn right (omega below the taught 0.1)
    assert cmd.omega == pytest.approx(0.1 - gain * shift, abs=gain * 1.0)
    assert cmd.v == pytest.approx(0.3)
    assert tel["localised"] is True
    assert {"estimate_m", "keyframe", "offset_px", "n_matches", "localised", "latency_ms"} <= set(tel)


def test_position_comes_from_odometry_and_wraps_on_laps() -> None:
    tm, bigs = _teach_map()
    nav = BearNav()
    nav.start(tm)
    nav.step(_frame(_view(bigs[0], 0), 0.0))
    # second lap, 0.41 m in: the keyframe at 0.4 m, whatever the image says (here keyframe 1's view)
    nav.step(_frame(_view(bigs[1], 0), tm.route_length + 0.41))
    tel = nav.telemetry()
    assert tel["estimate_m"] == pytest.approx(0.41) and tel["keyframe"] == 2
    assert tel["n_votes"] < 5  # the view does not match the keyframe, yet Bear-Nav does not relocalise


def test_open_route_stops_at_the_taught_length() -> None:
    tm, bigs = _teach_map(closed=False)
    nav = BearNav()
    nav.start(tm)
    nav.step(_frame(_view(bigs[0], 0), 0.0))
    cmd = nav.step(_frame(_view(bigs[-1], 0), tm.route_length + 0.01))
    assert (cmd.v, cmd.omega) == (0.0, 0.0)


@pytest.mark.parametrize("taught_omega, forced_to_one", [(0.0, False), (0.1, True)])
def test_speed_gain_is_votes_over_20_clamped_and_off_in_turns(taught_omega: float, forced_to_one: bool) -> None:
    tm, bigs = _teach_map(velocity=(0.3, taught_omega))
    nav = BearNav(BearNavConfig(speed_gain_min=0.0, speed_gain_max=1.0, speed_gain_matches=1000.0))
    nav.start(tm)
    cmd = nav.step(_frame(_view(bigs[0], 0), 0.0))
    votes = nav.telemetry()["n_votes"]
    assert votes > 10
    assert cmd.v == pytest.approx(0.3 if forced_to_one else 0.3 * votes / 1000.0)


def test_default_speed_gain_replays_the_taught_speed() -> None:
    tm, bigs = _teach_map(velocity=(0.3, 0.0))
    nav = BearNav()
    nav.start(tm)
    assert nav.step(_frame(_view(bigs[0], 0), 0.0)).v == pytest.approx(0.3)  # clamps [1, 1] (navigator.cfg)


def test_map_without_keyframe_images_is_refused() -> None:
    tm, _ = _teach_map()
    tm.images = None
    with pytest.raises(TeachMapError, match="images"):
        BearNav().start(tm)


def test_frame_from_another_camera_is_refused() -> None:
    tm, _ = _teach_map()
    nav = BearNav()
    nav.start(tm)
    with pytest.raises(TeachMapError, match="320x240"):
        nav.step(_frame(np.zeros((240, 320), np.uint8), 0.0))


@pytest.mark.parametrize("field, value", [
    ("ratio", 0.0), ("ratio", 1.5), ("n_bins", 40), ("n_bins", 0), ("bin_width_px_ref", 0.0),
    ("max_dy_px_ref", -1.0), ("pixel_turn_gain_ref", -0.001), ("speed_gain_matches", 0.0),
    ("speed_gain_min", -0.5), ("speed_gain_max", 0.5), ("n_features", 0), ("n_features", 2.5),
    ("scale_factor", 1.0), ("reference_width_px", 0), ("reference_hfov_deg", 180.0), ("min_good_features", -1),
])
def test_config_rejects_bad_values_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=rf"BearNavConfig\.{field}\b"):
        BearNavConfig(**{field: value})
