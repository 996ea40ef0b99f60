"""SSM-Nav (Camara, Pivonka et al., IROS 2020): teach and repeat by CNN place recognition.

Each step (SSM-Nav Fig. 1): CNN features of the frame -> stage I (top-N keyframes by global
descriptor) -> stage II (spatial matching: a recognition score per candidate) -> particle filter
over distance along the route (eqs. 1-2) -> the keyframe at the filter's estimate -> horizontal
offset between frame and keyframe -> steering; linear speed reduced in proportion to the turning
of the previous step (Sec. III-C). No taught velocities are replayed.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Literal, get_args

import numpy as np

from nav.errors import ConfigError, TeachMapError
from nav.particle_filter import ParticleFilter, ParticleFilterConfig
from nav.teachmap import TeachMap
from nav.types import Command, Frame
from nav.vpr import VPRConfig, normalise_spatial, spatial_match, stage1, stage2

Search = Literal["scan", "creep-turn"]
"""The lost-robot searches of `SSMNavConfig.search`."""

# An extractor maps an RGB image to (global descriptor (D,), spatial map (C, h, w)).
Extractor = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class SSMNavConfig:
    """SSM-Nav parameters; defaults are the paper's where it gives them."""

    vpr: VPRConfig = field(default_factory=VPRConfig)
    """Stage I / II settings; N = 5 candidates in bright light (SSM-Nav Fig. 4, Table I)."""
    pf: ParticleFilterConfig = field(default_factory=ParticleFilterConfig)
    """The particle filter over distance along the route (SSM-Nav Sec. III-B)."""
    v_max: float = 0.35
    """Linear speed on straights, m/s (SSM-Nav Sec. III-C, indoor tests)."""
    k_omega: float = 2.5
    """Steering gain: omega (rad/s) per rad of horizontal bearing offset."""
    omega_max: float = 0.8
    """Turn-rate limit, rad/s; the speed falls to `v_min` when the previous turn was this fast."""
    v_min: float = 0.08
    """Speed floor while turning at `omega_max`, m/s."""
    v_unlocalised: float = 0.05
    """Speed while the filter has no prominent peak ("kept very low", SSM-Nav Sec. IV-A-5), m/s."""
    lead_periods: float = 1.0
    """Departure: steer towards the keyframe where the robot will be this many decision periods
    ahead (v x dt past the filter's estimate), compensating the latency of one decision at sharp
    corners; 0 is the paper's rule (the keyframe at the estimate)."""
    relocalise_after_s: float = 12.0
    """SSM-Nav Sec. IV-A-5: "if localization fails after some time, the robot is steered to the left by
    a random amount and localization attempted again": the time (s) without a peak before that turn."""
    relocalise_turn_rad: tuple[float, float] = (0.5, 1.6)
    """Range of the random left turn (rad), drawn uniformly from the navigator's generator."""
    relocalise_omega: float = 0.4
    """Turn rate of that turn on the spot, rad/s."""
    min_match_score: float = 0.02
    """Stage-II score below which the offset is not trusted and the heading is held."""
    search: Search = "scan"
    """What the robot does while the filter has no peak. "creep-turn" is the paper's scheme (Sec.
    IV-A-5): creep forward at `v_unlocalised`, and after `relocalise_after_s` turn left by a random
    angle. Departure, "scan" (the default; the paper expects "slightly more sophisticated" schemes
    to do better): stop and look for `scan_dwell_s`, turn left by `scan_step_rad`, look again,
    round a full turn; then face the heading whose views matched best, drive `scan_creep_m`
    and scan again. A robot facing a wall turns round instead of creeping into it."""
    scan_step_rad: float = 0.5
    """Scan: turn between two looks (rad); under the camera's field of view, so views overlap."""
    scan_dwell_s: float = 2.0
    """Scan: time stopped at each heading, gathering stage-II evidence (s)."""
    scan_first_look_s: float = 6.0
    """Scan: the first look of each scan is longer: a robot that starts on the path, looking
    along it, localises within ~5 s without moving (s)."""
    scan_creep_m: float = 1.0
    """Scan: distance driven towards the best-matching heading after a full turn (m)."""
    scan_creep_speed: float = 0.15
    """Scan: speed of that drive (m/s)."""
    lost_score: float = 0.05
    """Departure: a peak of the filter is trusted only while the selected keyframe's stage-II score
    has a median of at least this over the last `confirm_s` (after a kidnap the score falls to
    0.01-0.03, and garbage evidence can still form a peak; bright repeats run at ~0.9, very dark
    ones at ~0.3). Untrusted for `lost_after_s` in a row, the filter starts afresh (uniform), as at
    the start of a repeat. 0 turns both off (the paper's filter alone)."""
    confirm_s: float = 1.0
    """Window (s) of that median."""
    lost_after_s: float = 3.0
    """Time (s) a peak may stay untrusted before the filter is restarted."""

    def __post_init__(self) -> None:
        for name in ("v_max", "k_omega", "omega_max"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"SSMNavConfig.{name} must be > 0, got {getattr(self, name)}")
        lo, hi = self.relocalise_turn_rad
        if not 0 < lo <= hi:
            raise ConfigError(f"SSMNavConfig.relocalise_turn_rad must be (lo, hi) with 0 < lo <= hi, got {(lo, hi)}")
        if self.relocalise_after_s <= 0 or self.relocalise_omega <= 0:
            raise ConfigError("SSMNavConfig.relocalise_after_s and relocalise_omega must be > 0")
        if not 0 <= self.v_min <= self.v_max:
            raise ConfigError(f"SSMNavConfig.v_min must be in [0, v_max={self.v_max}], got {self.v_min}")
        if self.search not in get_args(Search):
            raise ConfigError(f"SSMNavConfig.search must be one of {get_args(Search)}, got {self.search!r}")
        for name in ("scan_step_rad", "scan_dwell_s", "scan_first_look_s", "scan_creep_m", "scan_creep_speed", "confirm_s",
                     "lost_after_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"SSMNavConfig.{name} must be > 0, got {getattr(self, name)}")
        if not 0 <= self.lost_score < 1:
            raise ConfigError(f"SSMNavConfig.lost_score must be in [0, 1) (0: off), got {self.lost_score}")


class SSMNav:
    """The SSM-Nav navigator. `extractor` must be the one the teach map was made with."""

    def __init__(self, extractor: Extractor, stride_px: float, fx_px: float,
                 config: SSMNavConfig = SSMNavConfig(), rng: np.random.Generator | None = None) -> None:
        self.extractor, self.stride, self.fx = extractor, float(stride_px), float(fx_px)
        self.config = config
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self._tel: dict[str, Any] = {}

    def start(self, teach_map: TeachMap) -> None:
        """Load the teach database and spread the particles uniformly over the route."""
        ident = getattr(self.extractor, "identity", None)
        if ident is not None and ident.get("sha256") != teach_map.extractor.get("sha256"):
            raise TeachMapError(f"teach map was made with extractor sha256={teach_map.extractor.get('sha256')!r}, "
                                f"the navigator's has sha256={ident.get('sha256')!r}: re-teach with this extractor "
                                f"or load the weights the map was made with")
        self.map = teach_map
        k, c, h, w = teach_map.spatial.shape
        self._hw = (h, w)
        self._db_global = np.ascontiguousarray(teach_map.global_desc, dtype=np.float32)
        # matched in float32; normalised once here, not every step
        self._db_spatial = np.stack([normalise_spatial(f.astype(np.float32)) for f in teach_map.spatial])
        self.pf = ParticleFilter(teach_map.s, teach_map.route_length, teach_map.closed, self.config.pf, self.rng)
        self.pf.reset()
        self._omega_prev, self._v_prev, self._t_prev = 0.0, 0.0, None
        self._lost_since: float | None = None  # time the filter last lost its peak
        self._turn_left = 0.0  # rad of the relocalisation turn still to do
        self._scan: _Scan | None = None
        self._recent: list[tuple[float, float]] = []  # (t, selected keyframe's score), last confirm_s
        self._doubt_since: float | None = None  # since when the filter's peak has been untrusted
        self.resets = 0  # filter restarts by the tracking-lost check

    def step(self, frame: Frame) -> Command:
        """One decision: features, two-stage VPR, filter, keyframe, offset -> (v, omega)."""
        c = self.config
        clock = [time.perf_counter()]

        def lap() -> float:
            clock.append(time.perf_counter())
            return (clock[-1] - clock[-2]) * 1e3

        g, fmap = self.extractor(frame.image)
        q = normalise_spatial(fmap)
        h, w = self._hw
        t_feat = lap()
        cands, _ = stage1(g, self._db_global, c.vpr.N)                             # SSM-Nav Sec. III-A, stage I
        t_s1 = lap()
        matches = stage2(q, self._db_spatial, cands, h, w, c.vpr)                  # stage II: recognition scores
        scores = np.array([m.score for m in matches], dtype=float)
        t_s2 = lap()
        self.pf.predict(frame.odom.d_distance)                                     # SSM-Nav eq. (1)
        self.pf.update(cands, scores)                                              # SSM-Nav eq. (2) + respawn
        est = self.pf.estimate
        t_pf = lap()
        lead = c.lead_periods * self._v_prev * max(0.0, frame.t - self._t_prev) if self._t_prev is not None else 0.0
        key = self.map.nearest_keyframe(est + lead)
        hit = np.flatnonzero(cands == key)
        match = matches[hit[0]] if len(hit) else spatial_match(q, self._db_spatial[key], h, w, c.vpr)
        # SSM-Nav Sec. III-C: the offset between frame and selected keyframe servoes the heading.
        # offset > 0: the scene sits right of where it was taught, i.e. the robot points left of the
        # taught heading, so turn right (negative omega).
        offset_px = match.offset_cells * self.stride
        bearing = math.atan2(offset_px, self.fx)
        localised = self._trusted(frame.t, match.score, self.pf.localised)
        if match.score >= c.min_match_score and localised:
            omega = float(np.clip(-c.k_omega * bearing, -c.omega_max, c.omega_max))
        else:
            omega = 0.0
        # SSM-Nav Sec. III-C: speed reduced in proportion to the turning applied in the previous step.
        v = c.v_max - (c.v_max - c.v_min) * min(1.0, abs(self._omega_prev) / c.omega_max)
        if not localised:
            v, omega = self._search(frame, float(scores.max()) if len(scores) else 0.0)
        else:
            self._lost_since, self._turn_left, self._scan = None, 0.0, None
        self._omega_prev, self._v_prev, self._t_prev = omega, v, frame.t
        t_s2 += lap()  # the selected keyframe's offset is stage-II work too
        self._tel = {"latency_ms": {"features": t_feat, "stage1": t_s1, "stage2": t_s2, "filter": t_pf,
                                    "total": t_feat + t_s1 + t_s2 + t_pf},
                     "estimate_m": est, "keyframe": int(key), "offset_px": float(offset_px),
                     "match_score": float(match.score), "localised": bool(localised), "resets": self.resets,
                     "search": self._scan.phase if self._scan is not None else None,
                     "candidates": cands.tolist(), "scores": scores.tolist(), "v": v, "omega": omega,
                     **{f"pf_{k}": v_ for k, v_ in self.pf.summary().items() if k != "estimate_m"}}
        return Command(v, omega)

    def _trusted(self, t: float, score: float, peak: bool) -> bool:
        """Whether the filter has a peak (`peak`) backed by the images: the selected keyframe's score
        has a median >= `lost_score` over the last `confirm_s`. A peak untrusted for
        `lost_after_s` restarts the filter (uniform particles)."""
        c = self.config
        if c.lost_score <= 0:
            return peak
        self._recent.append((t, score))
        while self._recent[0][0] < t - c.confirm_s - 1e-6:
            self._recent.pop(0)
        if not peak or float(np.median([v for _, v in self._recent])) >= c.lost_score:
            self._doubt_since = None
            return peak
        if self._doubt_since is None:
            self._doubt_since = t
        elif t - self._doubt_since >= c.lost_after_s - 1e-6:
            self.pf.reset()  # start localisation afresh (SSM-Nav Sec. III-B's initial state)
            self.resets += 1
            self._doubt_since = None
        return False

    def _search(self, frame: Frame, best_score: float) -> tuple[float, float]:
        """Not localised: the configured search (`SSMNavConfig.search`)."""
        if self.config.search == "scan":
            if self._scan is None:
                self._scan = _Scan(self.config, frame.t)
            return self._scan.step(frame, best_score)
        return self._creep_turn(frame)

    def _creep_turn(self, frame: Frame) -> tuple[float, float]:
        """SSM-Nav Sec. IV-A-5: creep forward to gather evidence; after `relocalise_after_s` without
        a peak, turn left on the spot by a random angle, then creep again."""
        c = self.config
        if self._turn_left > 0:
            self._turn_left -= abs(frame.odom.d_heading)
            if self._turn_left > 0:
                return 0.0, c.relocalise_omega
            self._lost_since = frame.t
        if self._lost_since is None:
            self._lost_since = frame.t
        if frame.t - self._lost_since >= c.relocalise_after_s:
            self._turn_left = float(self.rng.uniform(*c.relocalise_turn_rad))
            return 0.0, c.relocalise_omega
        return c.v_unlocalised, 0.0

    def telemetry(self) -> dict[str, Any]:
        return dict(self._tel)


class _Scan:
    """The "scan" search: look (the first time for longer), turn by a step, look, ... round a full
    turn; face the heading whose looks matched best (median of the best stage-II score per look);
    drive a little; repeat. Headings are integrated wheel odometry, relative to the scan's start."""

    def __init__(self, config: SSMNavConfig, t: float) -> None:
        self.c = config
        self.restart(t)

    def restart(self, t: float) -> None:
        """A new scan from where the robot stands."""
        self.phase, self.since = "look", t
        self.heading = 0.0  # odometric heading since the scan began (rad)
        self.turned = 0.0  # rad turned so far in this revolution
        self.target = 0.0  # rad still to turn (turn / face phases) or m still to drive (drive)
        self.looks: list[tuple[float, float]] = []  # (heading, median best score of the look)
        self._scores: list[float] = []

    def step(self, frame: Frame, best_score: float) -> tuple[float, float]:
        c = self.c
        self.heading += frame.odom.d_heading
        if self.phase == "look":
            self._scores.append(best_score)
            if frame.t - self.since < (c.scan_first_look_s if not self.looks else c.scan_dwell_s):
                return 0.0, 0.0
            self.looks.append((self.heading, float(np.median(self._scores))))
            self._scores = []
            if self.turned < 2 * math.pi - 1e-6:
                self.phase, self.target = "turn", min(c.scan_step_rad, 2 * math.pi - self.turned)
            else:
                best = max(self.looks, key=lambda hs: hs[1])[0]
                self.phase, self.target = "face", (best - self.heading) % (2 * math.pi)
        if self.phase in ("turn", "face"):
            self.target -= abs(frame.odom.d_heading)
            if self.phase == "turn":
                self.turned += abs(frame.odom.d_heading)
            if self.target > 0.02:
                return 0.0, c.relocalise_omega
            if self.phase == "turn":
                self.phase, self.since = "look", frame.t
                return 0.0, 0.0
            self.phase, self.target = "drive", c.scan_creep_m
        if self.phase == "drive":
            self.target -= abs(frame.odom.d_distance)
            if self.target > 0:
                return c.scan_creep_speed, 0.0
            self.restart(frame.t)
        return 0.0, 0.0
