"""The camera's sensor model: auto exposure lifts dim images towards its target, with noise that
grows with the gain, and leaves bright images at gain 1."""
import numpy as np
import pytest

import scenes
from sim import perturb
from sim.robot import CameraConfig
from sim.world import World

AE = CameraConfig(160, 120, auto_exposure=True)
RAW = CameraConfig(160, 120)


def _mean(camera, conditions=()):
    w = World(scenes.build("lab"), camera=camera, perturbations=conditions)
    img = w.render()[0]
    w.close()
    return img


def test_auto_exposure_lifts_a_dark_lab_to_its_target():
    dark = (perturb.Lighting(level="dark"),)
    raw, ae = _mean(RAW, dark), _mean(AE, dark)
    assert raw.mean() < 40  # the dark lab as rendered
    assert ae.mean() == pytest.approx(AE.ae_target, rel=0.05)


def test_bright_images_keep_gain_one_with_read_noise_only():
    raw, ae = _mean(RAW), _mean(AE)
    assert raw.mean() > AE.ae_target  # bright: no gain needed
    diff = ae.astype(float) - raw.astype(float)
    assert abs(diff.mean()) < 0.2
    assert diff.std() == pytest.approx(AE.read_noise, rel=0.25)  # read noise at gain 1 (rounding included)


def test_gain_is_capped():
    cam = CameraConfig(32, 24, auto_exposure=True, ae_max_gain=2.0, read_noise=0.0)
    black = np.full((24, 32, 3), 10, np.uint8)
    assert cam.expose(black, np.random.default_rng(0)).mean() == pytest.approx(20.0, abs=0.5)


def _campus(conditions=(), depth=False):
    w = World(scenes.build("campus"), camera=CameraConfig(160, 120, depth=depth), perturbations=conditions)
    rgb, d = w.render()
    w.close()
    return rgb, d


def test_near_clip_is_in_metres_so_the_campus_ground_ahead_is_drawn():
    # camera 0.55 m up, 22.5 deg half field of view: the bottom row meets the ground ~1.3 m ahead.
    # MuJoCo's own near plane (a fraction of the model's extent) lay 2.7 m ahead on the campus.
    _, depth = _campus(depth=True)
    bottom = depth[-1]
    assert np.all(bottom < 2.0)
    assert np.median(bottom) == pytest.approx(0.55 / np.tan(np.radians(22.5)), rel=0.15)


def test_night_sky_follows_the_lighting():
    rgb, depth = _campus(depth=True)
    sky = depth > 0.9 * CameraConfig().far_m  # background: the far plane
    assert sky.mean() > 0.05
    dark, _ = _campus((perturb.Lighting(level="dark"),))
    very_dark, _ = _campus((perturb.Lighting(level="very-dark"),))
    bright_sky = rgb[sky].mean()
    # the sky's colours scale with what is left of the daylight (the ambient: 0.03 and 0.005 of 0.35)
    assert dark[sky].mean() < 0.15 * bright_sky
    assert very_dark[sky].mean() < 0.03 * bright_sky
