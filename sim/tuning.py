"""The ORB VO over a recorded sequence, one window of frames at a time, each window with its own
ORB parameters (the tuning agent's action), and the trajectory errors that score it.

`SequenceVO(seq)` holds a sequence's grayscale frames, depth and ground-truth camera poses.
`window(start, end, action)` runs frames start..end-1 with the action's settings, tracking frame
`start` against frame start-1 detected again with the same settings (so a window's result depends
on its frames and its action only, as `nav.vo.ORBVO.configure` does online). Detections and
nearest-neighbour searches are cached per (frame, scale, levels): the 30 ratios of one detector
share them. A frame the VO cannot track keeps the motion of the last tracked frame (ORB-SLAM's
constant-velocity model), and counts as lost.

Errors:
- window ATE: the window's camera positions (frames start-1..end-1), composed from its frame-to-frame
  motions, aligned to the ground truth by Umeyama's SE(3) (rotation and translation, no scale: the
  depth camera gives metric scale), RMSE in metres (`ate`);
- sequence ATE: the same over a whole sequence's composed trajectory (tune-table's `ate_m`).
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from models.agents import check_fits
from nav.errors import ConfigError
from nav.orb import PointFeatures, detect, nearest_two, ratio_pairs
from nav.vo import ACTIONS, DEFAULT_ACTION, ORBVO, ActionGrid, ORBVOConfig, camera_matrix, pose_from_matches
from sim.dsl_metrics import ate_rmse
from sim.recorder import Sequence

# MuJoCo's camera axes (x right, y up, looking along -z) -> OpenCV's (x right, y down, along +z)
_MJ_TO_CV = np.diag([1.0, -1.0, -1.0])

STAT_NAMES = ("tracked", "features", "matches", "with_depth", "inliers", "inlier_ratio", "step_m", "turn_rad")
"""A window's tracking statistics (`WindowResult.stats`): fraction of frames tracked; mean
features, matches, matches with depth and PnP inliers per frame as fractions of the feature
budget; mean inliers / matches with depth; mean estimated step length (m) and rotation (rad)."""


def camera_poses(seq: Sequence) -> np.ndarray:
    """(N, 4, 4) ground-truth camera-to-world poses in OpenCV camera axes."""
    w, x, y, z = seq.cam_quat.T
    R = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)
    T = np.tile(np.eye(4), (len(seq), 1, 1))
    T[:, :3, :3] = R @ _MJ_TO_CV
    T[:, :3, 3] = seq.cam_pos
    return T


def ate(reference: np.ndarray, estimate: np.ndarray) -> float:
    """RMSE (m) of estimated positions (N, 3) after Umeyama SE(3) alignment to the reference."""
    return ate_rmse(reference, estimate, "se3")


def compose(relative: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
    """(M + 1, 4, 4) poses from M relative motions T_prev_cur, the first pose `start` (identity)."""
    out = np.empty((len(relative) + 1, 4, 4))
    out[0] = np.eye(4) if start is None else start
    for i, T in enumerate(relative):
        out[i + 1] = out[i] @ T
    return out


def window_stats(relative: np.ndarray, tracked: np.ndarray, counts: np.ndarray, n_budget: int) -> np.ndarray:
    """STAT_NAMES of a window: its frames' motions (W, 4, 4), tracked flags (W,) and (features,
    matches, with depth, inliers) counts (W, 4)."""
    steps = np.linalg.norm(relative[:, :3, 3], axis=1)
    turns = np.arccos(np.clip((np.trace(relative[:, :3, :3], axis1=1, axis2=2) - 1) / 2, -1, 1))
    mean = counts.mean(axis=0)
    return np.array([tracked.mean(), *(mean / n_budget), mean[3] / max(mean[2], 1.0), steps.mean(), turns.mean()],
                    np.float32)


def small_frame(gray: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """A grayscale frame area-resized to size (H, W): what the agent sees of it."""
    h, w = size
    return cv2.resize(gray, (w, h), interpolation=cv2.INTER_AREA)


def action_code(action: int, grid: ActionGrid = ACTIONS) -> np.ndarray:
    """An action as three numbers in [0, 1] (scale, levels, ratio index over its range)."""
    i, j, k = grid.split(action)
    sizes = grid.sizes
    return np.array([i / (sizes[0] - 1), j / (sizes[1] - 1), k / (sizes[2] - 1)], np.float32)


def observation(frames: np.ndarray, stats: np.ndarray, action: int, grid: ActionGrid = ACTIONS) -> dict:
    """The MDP's observation (sim.envs): the window's last frames (n, H, W) uint8 and its
    statistics followed by the action that produced them."""
    return {"frames": np.ascontiguousarray(frames, dtype=np.uint8),
            "stats": np.concatenate([stats, action_code(action, grid)]).astype(np.float32)}


@dataclass
class WindowResult:
    """One window: the relative motions T_prev_cur of its frames (W, 4, 4; a lost frame repeats the
    last tracked one's), which were tracked (W,), the window ATE (m), the tracking statistics
    (STAT_NAMES) and the reasons of the lost frames."""

    start: int
    end: int
    action: int
    relative: np.ndarray
    tracked: np.ndarray
    ate_m: float
    stats: np.ndarray
    reasons: list[str] = field(default_factory=list)


class SequenceVO:
    """The ORB VO over one sequence, window by window (see the module docstring). `base` holds
    the settings the agent does not act on (feature budget, FAST threshold, RANSAC...); `name`
    names the sequence in errors (default: its route)."""

    def __init__(self, seq: Sequence, base: ORBVOConfig = ORBVOConfig(), grid: ActionGrid = ACTIONS,
                 cache_frames: int = 6000, name: str | None = None) -> None:
        if seq.depth is None:
            raise ConfigError(f"sequence {name or seq.route} has no depth: the ORB VO needs metric depth; record it "
                              "with a depth camera (sim.tuning_data.CAMERA, CameraConfig(depth=True))")
        self.seq, self.base, self.grid = seq, base, grid
        self.gray = [cv2.cvtColor(im, cv2.COLOR_RGB2GRAY) for im in seq.rgb]
        self.depth = seq.depth
        self.K = camera_matrix(seq.intrinsics)
        self.truth = camera_poses(seq)
        self.n_budget = base.orb(seq.intrinsics.width, seq.intrinsics.height).n_features
        self._matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
        self._orbs: dict[tuple[float, int], cv2.ORB] = {}
        self._features: OrderedDict[tuple[int, float, int], PointFeatures] = OrderedDict()
        self._nearest: OrderedDict[tuple[int, float, int], tuple] = OrderedDict()
        self._windows: dict[tuple[int, int, int], WindowResult] = {}
        self._cache_frames = cache_frames

    def __len__(self) -> int:
        return len(self.gray)

    # --- cached detection and matching ----------------------------------------------------------
    def _cached(self, cache: OrderedDict, key: tuple, make):
        """`cache[key]`, made by `make()` when missing; the least recently used entry goes beyond
        `cache_frames` entries."""
        hit = cache.get(key)
        if hit is not None:
            cache.move_to_end(key)
            return hit
        hit = cache[key] = make()
        if len(cache) > self._cache_frames:
            cache.popitem(last=False)
        return hit

    def features(self, i: int, scale: float, levels: int) -> PointFeatures:
        """ORB features of frame i with (scale, levels) and the base settings."""
        def make() -> PointFeatures:
            orb = self._orbs.get((scale, levels))
            if orb is None:
                cfg = replace(self.base, scale_factor=scale, n_levels=levels)
                orb = self._orbs[(scale, levels)] = cfg.orb(self.seq.intrinsics.width,
                                                            self.seq.intrinsics.height).make()
            return detect(orb, self.gray[i])

        return self._cached(self._features, (i, scale, levels), make)

    def nearest(self, i: int, scale: float, levels: int) -> tuple:
        """nearest_two from frame i-1's features to frame i's, with one detector."""
        return self._cached(self._nearest, (i, scale, levels),
                            lambda: nearest_two(self.features(i - 1, scale, levels), self.features(i, scale, levels),
                                                self._matcher))

    # --- windows ---------------------------------------------------------------------------------
    def window(self, start: int, end: int, action: int) -> WindowResult:
        """Frames start..end-1 with `action`'s settings (1 <= start < end <= len). Memoised."""
        action = self.grid.check(action)
        if not (isinstance(start, (int, np.integer)) and isinstance(end, (int, np.integer))
                and 1 <= start < end <= len(self)):
            raise ConfigError(f"window [{start}, {end}) is outside the sequence's frames 1..{len(self)}")
        key = (int(start), int(end), action)
        hit = self._windows.get(key)
        if hit is not None:
            return hit
        scale, levels, ratio = self.grid.params(action)
        cfg = self.grid.config(action, self.base)
        rel = np.empty((end - start, 4, 4))
        tracked = np.zeros(end - start, bool)
        counts = np.zeros((end - start, 4))
        reasons = []
        last = np.eye(4)
        for k, i in enumerate(range(start, end)):
            key_f, cur_f = self.features(i - 1, scale, levels), self.features(i, scale, levels)
            pairs = ratio_pairs(self.nearest(i, scale, levels), ratio)
            r = pose_from_matches(key_f, self.depth[i - 1], cur_f, pairs, cfg, self.K)
            counts[k] = (r.n_features, r.n_matches, r.n_with_depth, r.n_inliers)
            if r.ok:
                tracked[k], last = True, r.T_prev_cur
            else:
                reasons.append(r.reason)
            rel[k] = last
        est = compose(rel)[:, :3, 3]
        truth = self.truth[start - 1:end, :3, 3]
        stats = window_stats(rel, tracked, counts, self.n_budget)
        out = WindowResult(int(start), int(end), action, rel, tracked, ate(truth, est), stats, reasons)
        self._windows[key] = out
        return out

    def windows(self, size: int) -> list[tuple[int, int]]:
        """The sequence cut into windows of `size` frames: [1, 1 + size), ...; the last one may be shorter."""
        if not (isinstance(size, (int, np.integer)) and size >= 2):
            raise ConfigError(f"window size must be an integer >= 2 frames, got {size!r}")
        starts = range(1, len(self), size)
        return [(s, min(s + size, len(self))) for s in starts if min(s + size, len(self)) - s >= 2]

    def run(self, actions: list[int] | int, size: int) -> tuple[float, np.ndarray, list[WindowResult]]:
        """Run the whole sequence with one action per window (or one action for all): (sequence
        ATE m, the composed camera trajectory (N, 4, 4) from frame 0's true pose, the windows)."""
        spans = self.windows(size)
        acts = [actions] * len(spans) if isinstance(actions, (int, np.integer)) else list(actions)
        if len(acts) != len(spans):
            raise ConfigError(f"{len(acts)} actions for {len(spans)} windows of {size} frames")
        results = [self.window(s, e, a) for (s, e), a in zip(spans, acts)]
        rel = np.concatenate([r.relative for r in results])
        traj = compose(rel, self.truth[0])
        return ate(self.truth[:len(traj), :3, 3], traj[:, :3, 3]), traj, results


class AgentTunedVO:
    """The ORB VO retuned online by a tuning agent (the closed loop of Mamba-DQN Fig. 3): every
    `window` frames the agent reads the window's observation (as sim.envs builds it) and picks the
    settings of the next window; at the first frame it picks the first window's from the first
    frame (with `start_action`, default the fixed defaults, as the "previous" action). A
    VisualOdometry for the DSL observer: `__call__(frame)` -> the base's planar increment, or None
    (first frame, frame not tracked). `agent`: a models.agents.DQNAgent (greedy); `base`: the
    settings it does not act on (camera mount, ...)."""

    def __init__(self, intrinsics, agent, window: int = 30, base: ORBVOConfig = ORBVOConfig(),
                 grid: ActionGrid = ACTIONS, start_action: int | None = None) -> None:
        check_fits(agent.config, "the agent", sizes=grid.sizes)
        self.agent, self.window, self.grid, self.base = agent, int(window), grid, base
        self.action = DEFAULT_ACTION if start_action is None else grid.check(start_action)
        self.vo = ORBVO(intrinsics, grid.config(self.action, base))
        self.n_budget = self.vo.config.orb(intrinsics.width, intrinsics.height).n_features
        self.actions: list[int] = [self.action]
        self._frames: list[np.ndarray] = []
        self._rel, self._tracked, self._counts = [], [], []
        self._last = np.eye(4)
        self._started = False

    def reset(self) -> None:
        """A new track: the next frame is a first frame, and the agent picks settings afresh."""
        self.vo.reset()
        self._frames, self._rel, self._tracked, self._counts = [], [], [], []
        self._last = np.eye(4)
        self._started = False

    def __call__(self, frame):
        r = self.vo.step(frame.image, frame.depth)
        gray = frame.image if frame.image.ndim == 2 else cv2.cvtColor(frame.image, cv2.COLOR_RGB2GRAY)
        self._frames.append(small_frame(gray, tuple(self.agent.config.frame_size)))
        self._frames = self._frames[-self.agent.config.n_frames:]
        if r.reason == "first_frame":
            if not self._started:  # as the environment's reset: the agent picks the first window's settings
                self.agent.begin(observation(self._stack(), np.zeros(len(STAT_NAMES), np.float32), self.action,
                                             self.grid))
                self.action = self.agent.act(explore=False)
                self.actions = [self.action]
                self.vo.configure(self.grid.config(self.action, self.base))
                self._started = True
            return None
        if r.ok:
            self._last = r.T_prev_cur
        self._rel.append(self._last)
        self._tracked.append(r.ok)
        self._counts.append((r.n_features, r.n_matches, r.n_with_depth, r.n_inliers))
        if len(self._rel) == self.window:
            stats = window_stats(np.asarray(self._rel), np.asarray(self._tracked), np.asarray(self._counts, float),
                                 self.n_budget)
            self.agent.observe(self.action, observation(self._stack(), stats, self.action, self.grid))
            self.action = self.agent.act(explore=False)
            self.actions.append(self.action)
            self.vo.configure(self.grid.config(self.action, self.base))
            self._rel, self._tracked, self._counts = [], [], []
        return r.increment if r.ok else None

    def _stack(self) -> np.ndarray:
        f = self._frames
        return np.stack([f[0]] * (self.agent.config.n_frames - len(f)) + f)
