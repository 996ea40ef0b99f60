"""The scripted teleoperator of the teach phase: pure pursuit on ground truth, like a person with a
joystick who slows down for corners."""
from __future__ import annotations

import math
from dataclasses import dataclass

from nav.errors import ConfigError
from nav.types import Command, Pose2D
from scenes.route import Route, RouteProgress


@dataclass(frozen=True)
class PursuitConfig:
    """Pure pursuit: look-ahead distance (m), cruise speed (m/s), turn-rate limit (rad/s); speed is
    cut in proportion to the path curvature ahead. Defaults: 0.5 m, 0.35 m/s, 0.8 rad/s, at least
    0.08 m/s, a constant cruise (speed_variation 0)."""

    lookahead: float = 0.5
    speed: float = 0.35  # SSM-Nav Sec. III-C: 0.35 m/s indoors on straights
    omega_max: float = 0.8
    min_speed: float = 0.08
    speed_variation: float = 0.0
    """The cruise speed drifts along the route by this fraction of `speed`, like a driver who is not
    holding the joystick steady: speed * (1 + speed_variation * sin(2 pi s / speed_wavelength_m +
    speed_phase)), s the arc length driven (m). 0: constant cruise. In [0, 1)."""
    speed_wavelength_m: float = 40.0
    """Arc length (m) of one period of the speed drift."""
    speed_phase: float = 0.0
    """Phase (rad) of the speed drift at the start."""

    def __post_init__(self) -> None:
        for name in ("lookahead", "speed", "omega_max", "speed_wavelength_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"pursuit field '{name}' = {v!r}: must be a finite number > 0")
        if not (isinstance(self.min_speed, (int, float)) and 0 <= self.min_speed):
            raise ConfigError(f"pursuit field 'min_speed' = {self.min_speed!r}: must be a number >= 0 (m/s)")
        if not (isinstance(self.speed_variation, (int, float)) and 0 <= self.speed_variation < 1):
            raise ConfigError(f"pursuit field 'speed_variation' = {self.speed_variation!r}: must be in [0, 1) "
                              "(a fraction of the cruise speed; 0 for a constant cruise)")
        if not (isinstance(self.speed_phase, (int, float)) and math.isfinite(self.speed_phase)):
            raise ConfigError(f"pursuit field 'speed_phase' = {self.speed_phase!r}: must be a finite angle (rad)")

    def cruise(self, s: float) -> float:
        """Cruise speed (m/s) at arc length `s` (m) along the route, before the curvature cut."""
        if not self.speed_variation:
            return self.speed
        return self.speed * (1.0 + self.speed_variation * math.sin(2.0 * math.pi * s / self.speed_wavelength_m
                                                                     + self.speed_phase))


class PurePursuit:
    """Follows a route from ground-truth poses; tracks progress (m) along it, laps included."""

    def __init__(self, route: Route, config: PursuitConfig = PursuitConfig(), start_s: float = 0.0) -> None:
        """`start_s`: the arc length (m) to take up the route from (a safety driver taking over
        mid-route); default its start."""
        self.route, self.config = route, config
        self._progress = RouteProgress(route, route.point_at(start_s), value=start_s)

    @property
    def progress(self) -> float:
        """Unwrapped arc length (m) driven along the route."""
        return self._progress.value

    def command(self, pose: Pose2D) -> Command:
        self._progress.update((pose.x, pose.y))
        c = self.config
        tx, ty = self.route.point_at(self.progress + c.lookahead)
        alpha = math.atan2(ty - pose.y, tx - pose.x) - pose.yaw
        alpha = (alpha + math.pi) % (2 * math.pi) - math.pi
        curvature = 2.0 * math.sin(alpha) / c.lookahead
        v = max(c.min_speed, c.cruise(self.progress) * (1.0 - min(1.0, abs(alpha) / (math.pi / 2))))
        omega = max(-c.omega_max, min(c.omega_max, v * curvature))
        if abs(alpha) > math.pi / 2:  # facing away: turn on the spot first
            v, omega = 0.0, math.copysign(c.omega_max, alpha)
        return Command(v, omega)
