"""The tuning MDP (Mamba-DQN Sec. 3.1) as a gymnasium environment: each step the agent picks the ORB
VO's (scale factor, pyramid levels, nearest-neighbour ratio) for the next window of frames of a
recorded sequence, the VO runs the window, and the reward scores the window's trajectory error.

    import gymnasium as gym, sim.envs
    env = gym.make("tnr/ORBTuning-v0")                # the training split (sim.tuning_data)
    env = gym.make("tnr/ORBTuning-v0", sequences=["lab"], window=15)
    gym.make("sim.envs:tnr/ORBTuning-v0")            # imports sim.envs itself

- Episode: one sequence (drawn with the env's seeded generator at reset, or
  `options={"sequence": i}`), cut into windows of `window` frames (the last may be shorter); it
  terminates after the last window.
- Action: Discrete(6300), an index into `nav.vo.ACTIONS` (scale 1.10-1.39 x levels 2-8 x ratio
  0.60-0.89, the public code's grid). An index outside it raises ConfigError.
- Observation (Dict): "frames": the window's last `n_frames` frames, grayscale, area-resized to
  `frame_size` (H, W; default 48 x 64, what the agents read), uint8 (n_frames, H, W); "stats": float32, the window's tracking statistics
  (`sim.tuning.STAT_NAMES`) followed by the action just taken as three numbers in [0, 1]. The
  observation at reset is the first frame (repeated) with zero statistics and the default action.
- Reward, per window: r = clip(1 - G_w / tau, -1, 1), where G_w is the window's ATE (m): the RMSE of
  its camera positions (frames start-1..end-1, composed from the VO's frame-to-frame motions) after
  Umeyama SE(3) alignment to the ground truth; tau = 0.10 m by default. A frame the VO cannot track
  keeps the last tracked motion (constant velocity), so lost tracking costs through G_w; a window
  whose error reaches 2 tau scores -1. Departures from the paper (its eq. (15) scores all poses so
  far, r = 1 - G over the whole trajectory): a per-window error, so that each action is scored by the
  frames it ran (BENCHMARKS.md asks for a per-window reward), clipped so one lost window cannot
  swamp an episode's return.
- info: "ate_m", "window" (start, end), "sequence", "tracked" (fraction of frames), "action_params".
"""
from __future__ import annotations

from collections.abc import Sequence as Seq
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from nav.errors import ConfigError
from nav.types import CameraIntrinsics
from nav.vo import ACTIONS, DEFAULT_ACTION, ActionGrid, ORBVOConfig
from sim import tuning_data
from sim.recorder import Sequence
from sim.tuning import STAT_NAMES, SequenceVO, observation, small_frame

ENV_ID = "tnr/ORBTuning-v0"
TAU_M = 0.10
"""The reward's error scale tau (m): r = 1 at G_w = 0, 0 at tau, -1 from 2 tau on."""


def reward(ate_m: float, tau: float = TAU_M) -> float:
    """The window's reward (module docstring): clip(1 - G_w / tau, -1, 1)."""
    return float(np.clip(1.0 - ate_m / tau, -1.0, 1.0))


def _same_camera(a: CameraIntrinsics, b: CameraIntrinsics) -> bool:
    return a.width == b.width and a.height == b.height and abs(a.fovy - b.fovy) < 1e-6


class ORBTuningEnv(gym.Env):
    """See the module docstring. `sequences`: names of `sim.tuning_data.SEQUENCES` (default: the
    training split), paths of sequence files, or Sequence objects; all from `camera` (default the
    tuning camera, 320 x 240, 45 deg), else a ConfigError naming the sequence."""

    metadata = {"render_modes": []}

    def __init__(self, sequences: Seq[str | Path | Sequence] | None = None, window: int = 30, n_frames: int = 2,
                 frame_size: tuple[int, int] = (48, 64), tau: float = TAU_M,
                 cache: Path | None = tuning_data.DEFAULT_CACHE, base: ORBVOConfig = ORBVOConfig(),
                 grid: ActionGrid = ACTIONS, camera: CameraIntrinsics | None = None) -> None:
        super().__init__()
        if not (isinstance(window, (int, np.integer)) and window >= 2):
            raise ConfigError(f"ORBTuningEnv window = {window!r}: must be an integer >= 2 frames")
        if not (isinstance(n_frames, int) and 1 <= n_frames <= window):
            raise ConfigError(f"ORBTuningEnv n_frames = {n_frames!r}: must be an integer in [1, window]")
        if not (np.isfinite(tau) and tau > 0):
            raise ConfigError(f"ORBTuningEnv tau = {tau!r}: must be a positive error scale (m)")
        h, w = frame_size
        if h < 36 or w < 36:
            raise ConfigError(f"ORBTuningEnv frame_size = {frame_size}: at least 36 x 36 px (stable-baselines3's CNN)")
        self.window, self.n_frames, self.frame_size, self.tau, self.grid = int(window), n_frames, (h, w), tau, grid
        cam = camera or CameraIntrinsics(tuning_data.CAMERA.width, tuning_data.CAMERA.height,
                                         np.radians(tuning_data.CAMERA.fovy_deg))
        items = list(sequences) if sequences is not None else [s.name for s in tuning_data.split("train")]
        if not items:
            raise ConfigError("ORBTuningEnv needs at least one sequence")
        self.names, self.vos, self._small = [], [], []
        for item in items:
            if isinstance(item, Sequence):
                seq, name = item, item.route
            elif isinstance(item, Path) or (isinstance(item, str) and item.endswith(".npz")):
                seq, name = Sequence.load(item), str(item)
            else:
                seq, name = tuning_data.load(str(item), cache, show_progress=True), str(item)
            if not _same_camera(seq.intrinsics, cam):
                c = seq.intrinsics
                raise ConfigError(f"sequence {name} is from a {c.width} x {c.height} camera with a "
                                  f"{np.degrees(c.fovy):.1f} deg field of view, the environment's camera is "
                                  f"{cam.width} x {cam.height}, {np.degrees(cam.fovy):.1f} deg: record it with "
                                  "sim.tuning_data.CAMERA, or pass camera=")
            if len(seq) < window + 1:
                raise ConfigError(f"sequence {name} has {len(seq)} frames: a window of {window} needs at least "
                                  f"{window + 1}")
            vo = SequenceVO(seq, base, grid, name=name)
            self.names.append(name)
            self.vos.append(vo)
            self._small.append(np.stack([small_frame(g, (h, w)) for g in vo.gray]))
        self.action_space = spaces.Discrete(grid.n)
        n_stats = len(STAT_NAMES) + 3
        self.observation_space = spaces.Dict({
            "frames": spaces.Box(0, 255, (n_frames, h, w), np.uint8),
            "stats": spaces.Box(0.0, 4.0, (n_stats,), np.float32)})  # fractions, m (<= max_step_m), rad
        self._seq, self._spans, self._k = 0, [], 0

    def _obs(self, last_frame: int, stats: np.ndarray, action: int) -> dict:
        idx = np.clip(np.arange(last_frame - self.n_frames + 1, last_frame + 1), 0, None)
        return observation(self._small[self._seq][idx], stats, action, self.grid)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options and "sequence" in options:
            i = options["sequence"]
            if not (isinstance(i, (int, np.integer)) and 0 <= i < len(self.vos)):
                raise ConfigError(f"reset option sequence = {i!r}: an index in [0, {len(self.vos)})")
            self._seq = int(i)
        else:
            self._seq = int(self.np_random.integers(len(self.vos)))
        self._spans = self.vos[self._seq].windows(self.window)
        self._k = 0
        obs = self._obs(0, np.zeros(len(STAT_NAMES), np.float32), DEFAULT_ACTION)
        return obs, {"sequence": self.names[self._seq], "windows": len(self._spans)}

    def step(self, action):
        if not self._spans:
            raise ConfigError("ORBTuningEnv.step before reset: call reset() first")
        if self._k >= len(self._spans):
            raise ConfigError("ORBTuningEnv.step after the episode ended: call reset()")
        a = self.grid.check(int(action) if isinstance(action, np.ndarray) and action.ndim == 0 else action)
        start, end = self._spans[self._k]
        res = self.vos[self._seq].window(start, end, a)
        self._k += 1
        terminated = self._k >= len(self._spans)
        info = {"ate_m": res.ate_m, "window": (start, end), "sequence": self.names[self._seq],
                "tracked": float(res.tracked.mean()), "action_params": self.grid.params(a)}
        return self._obs(end - 1, res.stats, a), reward(res.ate_m, self.tau), bool(terminated), False, info


if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="sim.envs:ORBTuningEnv")
