"""The teleoperator's drifting cruise speed (PursuitConfig.speed_variation)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from nav.errors import ConfigError
from nav.types import Pose2D
from scenes.route import Route
from sim.teleop import PurePursuit, PursuitConfig


def _speeds_along_a_straight(config: PursuitConfig, stations: np.ndarray) -> np.ndarray:
    """Commanded v with the robot on a 200 m straight, facing along it, at each station (m)."""
    pilot = PurePursuit(Route(np.array([[0.0, 0.0], [200.0, 0.0]]), closed=False), config)
    return np.array([pilot.command(Pose2D(float(s), 0.0, 0.0)).v for s in stations])


def test_the_cruise_drifts_by_the_stated_fraction_and_opposite_phases_mirror_it() -> None:
    stations = np.arange(0.0, 120.0, 2.5)
    base = PursuitConfig(speed=1.0, lookahead=1.5, speed_variation=0.3, speed_wavelength_m=40.0)
    v0 = _speeds_along_a_straight(base, stations)
    v1 = _speeds_along_a_straight(PursuitConfig(**{**base.__dict__, "speed_phase": math.pi}), stations)
    want = 1.0 + 0.3 * np.sin(2 * math.pi * stations / 40.0)
    np.testing.assert_allclose(v0, want, atol=1e-3)  # on a straight there is no curvature cut
    assert v0.max() == pytest.approx(1.3, abs=2e-3) and v0.min() == pytest.approx(0.7, abs=2e-3)
    np.testing.assert_allclose(v0 + v1, 2.0, atol=2e-3)  # fast where the other is slow
    flat = _speeds_along_a_straight(PursuitConfig(speed=1.0, lookahead=1.5), stations)
    np.testing.assert_allclose(flat, 1.0, atol=1e-9)


@pytest.mark.parametrize("field,value", [("speed_variation", 1.0), ("speed_variation", -0.1),
                                         ("speed_wavelength_m", 0.0), ("speed", float("nan")),
                                         ("speed_phase", float("inf"))])
def test_a_bad_pursuit_field_is_refused_naming_it(field: str, value: float) -> None:
    with pytest.raises(ConfigError, match=field):
        PursuitConfig(**{field: value})
