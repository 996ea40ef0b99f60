"""The tuning agent (Mamba-DQN, paper 001 Sec. 3): a DQN whose Q-network reads a history of the last
k observations through a history observer, and its ablations.

Q-network, per history of observations o_1..o_k (each: a few grayscale frames + the VO's tracking
statistics and the action that produced them) and the actions a_0..a_{k-1} taken before each:
- frame encoder: MobileNetV2-style inverted residual blocks (1x1 expand, 3x3 depthwise, 1x1
  linear projection, residual where shapes allow, ReLU6), trained with the agent (Sec. 3.3: "the
  parameters of feature extraction and the decision parameters share the same training process";
  the public code freezes a random one). Departure: no BatchNorm (batch statistics and a target
  network do not mix; MobileNetV2 has it), and an 8-channel stem with 3 stages of two blocks
  (16, 24, 32 channels), not 17 blocks of 16-320, for 48 x 64 frames on a CPU;
- observation embedding e_o(o_t) (frames and statistics), shifted-action embedding e_a(a_{t-1})
  (one learned embedding per parameter, summed; a start token at t = 1), absolute position
  embedding e_p(t), concatenated (Sec. 3.2, eqs. (4)-(7)) and projected to d_model;
- history observer: "mamba" (mambapy's Mamba, the paper), "gru" (DRQN), "transformer" (a causal
  Transformer encoder, DQN+Transformer), or "none" (plain DQN: the last observation only);
- Q head on the latest position (Sec. 3.2, eq. (10)): "flat", one output per action (6300, the
  paper's), or "factorised": Q(s, a) = V(s) + A_s(s, a_scale) + A_l(s, a_levels) + A_r(s, a_ratio)
  (one head per parameter, 30 + 7 + 30 + 1 outputs), whose greedy action is the per-head argmax.

Learning (`DQNAgent`): replay of whole histories (segments of up to k consecutive steps of an
episode, each with the observations before it), a loss on the Q values of every position of the
segment (Algorithm 1: "the Q values of all historical observations"), double-DQN targets (online
argmax, target network value), a target network copied every `target_every` updates, Huber loss,
epsilon annealed linearly. The public code's defects are not copied (paper 001's README).
"""
from __future__ import annotations

import io
import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch import nn

from models.features import read_blob
from nav.atomic import atomic_write
from nav.errors import ConfigError, WeightsError

HISTORIES = ("mamba", "gru", "transformer", "none")
HEADS = ("flat", "factorised")


@dataclass(frozen=True)
class AgentConfig:
    """The Q-network's shape. Defaults (every tune-table agent's, the history observer apart): a
    Mamba history over k = 8 observations (the public code's context length; the paper does not
    state k), d_model 64, 2 layers, the factorised head, observations of two 48 x 64 frames, a
    frame encoder with an 8-channel stem and stages of 16, 24 and 32 channels."""

    history: Literal["mamba", "gru", "transformer", "none"] = "mamba"
    k: int = 8
    """Observations in the history."""
    head: Literal["flat", "factorised"] = "factorised"
    sizes: tuple[int, int, int] = (30, 7, 30)
    """The action grid (scale, levels, ratio): nav.vo.ACTIONS.sizes."""
    n_frames: int = 2
    frame_size: tuple[int, int] = (48, 64)
    n_stats: int = 11
    """Length of the observation's statistics vector (sim.envs: 8 statistics + 3 action numbers)."""
    d_model: int = 64
    n_layers: int = 2
    encoder_channels: tuple[int, ...] = (8, 16, 24, 32)

    def __post_init__(self) -> None:
        if self.history not in HISTORIES:
            raise ConfigError(f"AgentConfig.history = {self.history!r}: choose one of {', '.join(HISTORIES)}")
        if self.head not in HEADS:
            raise ConfigError(f"AgentConfig.head = {self.head!r}: choose one of {', '.join(HEADS)}")
        for name in ("k", "n_frames", "n_stats", "d_model", "n_layers"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"AgentConfig.{name} = {v!r}: must be an integer >= 1")
        object.__setattr__(self, "sizes", tuple(int(s) for s in self.sizes))
        object.__setattr__(self, "frame_size", tuple(int(s) for s in self.frame_size))
        object.__setattr__(self, "encoder_channels", tuple(int(s) for s in self.encoder_channels))

    @property
    def n_actions(self) -> int:
        return int(np.prod(self.sizes))


# --- frame encoder --------------------------------------------------------------------------
class InvertedResidual(nn.Module):
    """MobileNetV2's block: 1x1 expansion, 3x3 depthwise (stride s), 1x1 linear projection."""

    def __init__(self, c_in: int, c_out: int, stride: int, expand: int = 4) -> None:
        super().__init__()
        hidden = c_in * expand
        self.body = nn.Sequential(
            nn.Conv2d(c_in, hidden, 1), nn.ReLU6(),
            nn.Conv2d(hidden, hidden, 3, stride, 1, groups=hidden), nn.ReLU6(),
            nn.Conv2d(hidden, c_out, 1))
        self.residual = stride == 1 and c_in == c_out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.body(x)
        return x + y if self.residual else y


class FrameEncoder(nn.Module):
    """(B, n_frames, H, W) uint8 -> (B, out) features: a 3x3 stride-2 stem, inverted residual blocks
    of stride 2, a 1x1 convolution and global average pooling."""

    def __init__(self, n_frames: int, channels: tuple[int, ...], out: int) -> None:
        super().__init__()
        layers: list[nn.Module] = [nn.Conv2d(n_frames, channels[0], 3, 2, 1), nn.ReLU6()]
        c = channels[0]
        for c_next in channels[1:]:
            layers += [InvertedResidual(c, c_next, 2), InvertedResidual(c_next, c_next, 1)]
            c = c_next
        layers += [nn.Conv2d(c, out, 1), nn.ReLU6(), nn.AdaptiveAvgPool2d(1), nn.Flatten()]
        self.net = nn.Sequential(*layers)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return self.net(frames.float() / 255.0)


# --- history observers ------------------------------------------------------------------------
class History(nn.Module):
    """(B, L, D) -> (B, L, D), causal: position t sees inputs 1..t. `step(x, state)` is the same
    map one position at a time ((B, D) and a state; None at the start)."""

    def __init__(self, kind: str, d: int, n_layers: int, k: int) -> None:
        super().__init__()
        self.kind = kind
        if kind == "mamba":
            from mambapy.mamba import Mamba, MambaConfig

            self.core = Mamba(MambaConfig(d_model=d, n_layers=n_layers, d_state=16, expand_factor=2, d_conv=4,
                                          pscan=True))
            self.norm = nn.LayerNorm(d)  # mambapy's blocks are pre-norm residual with no final norm
        elif kind == "gru":
            self.core = nn.GRU(d, d, num_layers=n_layers, batch_first=True)
        elif kind == "transformer":
            layer = nn.TransformerEncoderLayer(d, nhead=4, dim_feedforward=2 * d, dropout=0.0, batch_first=True)
            self.core = nn.TransformerEncoder(layer, n_layers, enable_nested_tensor=False)
            self.register_buffer("mask", torch.triu(torch.full((k + 1, k + 1), float("-inf")), diagonal=1),
                                 persistent=False)
        else:
            self.core = nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.kind == "mamba":
            return self.norm(self.core(x))
        if self.kind == "gru":
            return self.core(x)[0]
        if self.kind == "transformer":
            n = x.shape[1]
            return self.core(x, mask=self.mask[:n, :n], is_causal=True)
        return x

    def step(self, x: torch.Tensor, state):
        if self.kind == "mamba":
            if state is None:
                cfg = self.core.config
                state = [(None, torch.zeros(x.shape[0], cfg.d_inner, cfg.d_conv - 1)) for _ in self.core.layers]
            y, state = self.core.step(x, state)
            return self.norm(y), state
        if self.kind == "gru":
            y, h = self.core(x[:, None], state)
            return y[:, 0], h
        if self.kind == "transformer":  # a cache of the inputs so far: causal, so the last output is the step's
            seen = x[:, None] if state is None else torch.cat([state, x[:, None]], 1)
            return self.forward(seen)[:, -1], seen
        return x, None


# --- the Q-network -------------------------------------------------------------------------------
class QNetwork(nn.Module):
    """Q values of the latest (and every) position of a history (module docstring)."""

    def __init__(self, config: AgentConfig) -> None:
        super().__init__()
        self.config = c = config
        d = c.d_model
        self.frames = FrameEncoder(c.n_frames, c.encoder_channels, d)
        self.stats = nn.Sequential(nn.Linear(c.n_stats, d), nn.ReLU())
        self.obs = nn.Sequential(nn.Linear(2 * d, d), nn.ReLU())
        # shifted actions: one embedding per parameter; index size = the start token
        self.act = nn.ModuleList([nn.Embedding(n + 1, d) for n in c.sizes])
        self.pos = nn.Embedding(c.k + 1, d)
        self.proj = nn.Linear(3 * d, d)
        self.history = History(c.history, d, c.n_layers, c.k)
        if c.head == "flat":
            self.q = nn.Sequential(nn.Linear(d, d), nn.ReLU(), nn.Linear(d, c.n_actions))
        else:
            self.value = nn.Sequential(nn.Linear(d, d), nn.ReLU(), nn.Linear(d, 1))
            self.adv = nn.ModuleList([nn.Sequential(nn.Linear(d, d), nn.ReLU(), nn.Linear(d, n)) for n in c.sizes])

    def split(self, actions: torch.Tensor) -> list[torch.Tensor]:
        s, lv, r = self.config.sizes
        return [actions // (lv * r), (actions // r) % lv, actions % r]

    def embed(self, frames: torch.Tensor, stats: torch.Tensor, prev_actions: torch.Tensor,
              positions: torch.Tensor) -> torch.Tensor:
        """(B, L, ...) observations, (B, L) previous actions (-1: none yet), (B, L) positions ->
        (B, L, d_model) inputs of the history observer."""
        B, L = frames.shape[:2]
        f = self.frames(frames.reshape(B * L, *frames.shape[2:])).reshape(B, L, -1)
        e_obs = self.obs(torch.cat([f, self.stats(stats)], -1))
        start = prev_actions < 0
        parts = self.split(prev_actions.clamp(min=0))
        e_act = sum(emb(torch.where(start, torch.full_like(p, n), p))
                    for emb, p, n in zip(self.act, parts, self.config.sizes))
        return self.proj(torch.cat([e_obs, e_act, self.pos(positions)], -1))

    def head(self, h: torch.Tensor) -> torch.Tensor | list[torch.Tensor]:
        """Flat: (..., n_actions). Factorised: [V (..., 1), A_scale, A_levels, A_ratio]."""
        if self.config.head == "flat":
            return self.q(h)
        return [self.value(h)] + [a(h) for a in self.adv]

    def forward(self, frames, stats, prev_actions, positions):
        """Per-position head outputs of a history (B, L, ...): see `head`."""
        x = self.embed(frames, stats, prev_actions, positions)
        return self.head(self.history(x))

    def q_of(self, out, actions: torch.Tensor) -> torch.Tensor:
        """Q(s, a) from head outputs and action indices (same leading shape)."""
        if self.config.head == "flat":
            return out.gather(-1, actions[..., None])[..., 0]
        v, *adv = out
        parts = self.split(actions)
        return v[..., 0] + sum(a.gather(-1, p[..., None])[..., 0] for a, p in zip(adv, parts))

    def greedy(self, out) -> tuple[torch.Tensor, torch.Tensor]:
        """(argmax action, max Q) of head outputs."""
        if self.config.head == "flat":
            q, a = out.max(-1)
            return a, q
        v, *adv = out
        best = [a.max(-1) for a in adv]
        s, lv, r = self.config.sizes
        action = (best[0].indices * lv + best[1].indices) * r + best[2].indices
        return action, v[..., 0] + sum(b.values for b in best)


def _positions(out, index):
    """Head outputs (a tensor, or the factorised head's list) at history positions `index`."""
    return out[:, index] if isinstance(out, torch.Tensor) else [o[:, index] for o in out]


# --- replay of whole histories ---------------------------------------------------------------------
@dataclass
class Episode:
    frames: list[np.ndarray] = field(default_factory=list)  # o_0..o_T
    stats: list[np.ndarray] = field(default_factory=list)
    actions: list[int] = field(default_factory=list)  # a_0..a_{T-1}
    rewards: list[float] = field(default_factory=list)
    done: bool = False


class HistoryReplay:
    """Episodes of (observation, action, reward); samples segments of up to k consecutive steps
    with their observations, the actions before them and the next observations, seeded."""

    def __init__(self, capacity_steps: int, k: int, rng: np.random.Generator) -> None:
        self.capacity, self.k, self.rng = capacity_steps, k, rng
        self.episodes: list[Episode] = []

    @property
    def steps(self) -> int:
        return sum(len(e.actions) for e in self.episodes)

    def start(self, obs: dict) -> None:
        self.episodes.append(Episode([obs["frames"]], [obs["stats"]]))
        while self.steps > self.capacity and len(self.episodes) > 1:
            self.episodes.pop(0)

    def add(self, action: int, reward: float, next_obs: dict, done: bool) -> None:
        e = self.episodes[-1]
        e.actions.append(int(action))
        e.rewards.append(float(reward))
        e.frames.append(next_obs["frames"])
        e.stats.append(next_obs["stats"])
        e.done = bool(done)

    def sample(self, batch: int) -> dict[str, torch.Tensor]:
        """Segments: obs o_{s..s+L} (L + 1, the last is the next state of the last step), actions
        taken a_{s..s+L-1}, previous actions a_{s-1..s+L-2} (-1 before the first), rewards, done
        flags, a mask of valid steps (L <= k; shorter segments padded)."""
        eps = [e for e in self.episodes if e.actions]
        weights = np.array([len(e.actions) for e in eps], float)
        picks = self.rng.choice(len(eps), size=batch, p=weights / weights.sum())
        k = self.k
        out = {n: [] for n in ("frames", "stats", "act", "prev", "rew", "done", "mask", "pos")}
        for i in picks:
            e = eps[i]
            T = len(e.actions)
            end = int(self.rng.integers(1, T + 1))  # segment = steps [s, end)
            s = max(0, end - k)
            L = end - s
            idx = list(range(s, end + 1)) + [end] * (k - L)
            out["frames"].append(np.stack([e.frames[j] for j in idx]))
            out["stats"].append(np.stack([e.stats[j] for j in idx]))
            acts = e.actions[s:end] + [0] * (k - L)
            out["act"].append(acts)
            out["prev"].append([e.actions[j - 1] if j > 0 else -1 for j in range(s, end + 1)] + [0] * (k - L))
            out["rew"].append(e.rewards[s:end] + [0.0] * (k - L))
            out["done"].append([False] * (L - 1) + [e.done and end == T] + [True] * (k - L))
            out["mask"].append([1.0] * L + [0.0] * (k - L))
            out["pos"].append(list(range(k + 1)))
        t = {n: torch.as_tensor(np.asarray(v)) for n, v in out.items()}
        t["rew"], t["mask"] = t["rew"].float(), t["mask"].float()
        return t


@dataclass(frozen=True)
class LearnConfig:
    """DQN hyper-parameters (the paper gives none; these are stated here and in the manifest), the
    defaults those of every tune-table agent: an update of 16 histories every other environment
    step from step 100 on, epsilon 1 -> 0.05 over 1000 steps."""

    gamma: float = 0.5
    """Discount: the action changes the VO's next statistics, never the next images; future
    rewards matter little."""
    lr: float = 3e-4
    batch: int = 16
    replay_steps: int = 4000
    learning_starts: int = 100
    train_every: int = 2
    target_every: int = 100
    """Updates between copies of the online network into the target network."""
    eps_start: float = 1.0
    eps_end: float = 0.05
    eps_steps: int = 1000
    """Environment steps over which epsilon falls linearly from eps_start to eps_end."""
    grad_clip: float = 10.0


class DQNAgent:
    """Acting and learning (module docstring). Seeded by `seed` (torch and numpy generators)."""

    def __init__(self, config: AgentConfig = AgentConfig(), learn: LearnConfig = LearnConfig(), seed: int = 0) -> None:
        self.config, self.learn_cfg = config, learn
        torch.manual_seed(seed)
        self.rng = np.random.default_rng([seed, 31])
        self.online = QNetwork(config)
        self.target = QNetwork(config)
        self.target.load_state_dict(self.online.state_dict())
        self.target.requires_grad_(False)
        self.opt = torch.optim.Adam(self.online.parameters(), lr=learn.lr)
        self.replay = HistoryReplay(learn.replay_steps, config.k, np.random.default_rng([seed, 32]))
        self.steps = self.updates = 0
        self._hist: list[tuple[np.ndarray, np.ndarray, int]] = []

    # --- acting -------------------------------------------------------------------------------
    def epsilon(self) -> float:
        c = self.learn_cfg
        f = min(1.0, self.steps / max(c.eps_steps, 1))
        return c.eps_start + f * (c.eps_end - c.eps_start)

    def begin(self, obs: dict) -> None:
        """A new episode starts with observation `obs`."""
        self._hist = [(obs["frames"], obs["stats"], -1)]

    def observe(self, action: int, obs: dict) -> None:
        """`action` was taken and `obs` came back."""
        self._hist.append((obs["frames"], obs["stats"], int(action)))

    @torch.no_grad()
    def greedy_action(self) -> int:
        """The greedy action for the history so far (its last k observations, positions 0..L-1)."""
        h = self._hist[-self.config.k:]
        frames = torch.as_tensor(np.stack([x[0] for x in h]))[None]
        stats = torch.as_tensor(np.stack([x[1] for x in h]))[None]
        prev = torch.as_tensor([x[2] for x in h])[None]
        pos = torch.arange(len(h))[None]
        out = self.online(frames, stats, prev, pos)
        return int(self.online.greedy(_positions(out, -1))[0][0])

    def act(self, explore: bool = True) -> int:
        if explore and self.rng.random() < self.epsilon():
            return int(self.rng.integers(self.config.n_actions))
        return self.greedy_action()

    # --- learning ----------------------------------------------------------------------------
    def update(self) -> float:
        """One gradient step on a batch of histories; returns the loss."""
        c = self.learn_cfg
        b = self.replay.sample(c.batch)
        k = self.config.k
        # positions 0..k-1 are the steps' states, 1..k their next states (causal: one pass each)
        out = self.online(b["frames"], b["stats"], b["prev"], b["pos"])
        q = self.online.q_of(_positions(out, slice(0, k)), b["act"])
        with torch.no_grad():
            a_next, _ = self.online.greedy(_positions(out, slice(1, None)))
            t_out = self.target(b["frames"], b["stats"], b["prev"], b["pos"])
            q_next = self.target.q_of(_positions(t_out, slice(1, None)), a_next)
            y = b["rew"] + c.gamma * (~b["done"]).float() * q_next
        loss = (nn.functional.smooth_l1_loss(q, y, reduction="none") * b["mask"]).sum() / b["mask"].sum()
        self.opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(self.online.parameters(), c.grad_clip)
        self.opt.step()
        self.updates += 1
        if self.updates % c.target_every == 0:
            self.target.load_state_dict(self.online.state_dict())
        return float(loss.detach())


FILE_FORMAT = "tnr-tuning-agent-1"
_FIX = "Fix: train one with `tnr train agent` (or pass the path of a tuning-agent weight file)"


def config_from(data: dict, source: str) -> AgentConfig:
    try:
        return AgentConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})
    except (TypeError, ConfigError) as exc:
        raise WeightsError(f"{source}: its agent config {data!r} is not a valid AgentConfig ({exc}). {_FIX}") from exc


def save_agent(agent: DQNAgent, path: str | Path, meta: dict | None = None) -> Path:
    """The online network's weights (float32), its AgentConfig and LearnConfig and `meta`, atomically."""
    blob = {"format": FILE_FORMAT, "config": json.loads(json.dumps(asdict(agent.config))),
            "learn": asdict(agent.learn_cfg), "meta": json.loads(json.dumps(meta or {})),
            "state_dict": {k: v.detach().clone() for k, v in agent.online.state_dict().items()}}
    buf = io.BytesIO()
    torch.save(blob, buf)
    path = atomic_write(path, lambda f: f.write(buf.getvalue()))
    os.chmod(path, 0o644)
    return path


def load_agent(path: str | Path, expect: AgentConfig | None = None, **fields) -> tuple[QNetwork, dict]:
    """(Q-network in eval mode, meta) from `save_agent`'s file. A missing, corrupt or foreign file,
    or weights for another action grid, history length, history observer, head or frame encoder
    than `expect` (or than the given AgentConfig `fields`, e.g. k=8, sizes=(30, 7, 30)) raise
    WeightsError naming the file, the field and the fix."""
    path = Path(path)
    blob = read_blob(path, "tuning-agent weight file", FILE_FORMAT, _FIX)
    config = config_from(dict(blob["config"]), f"tuning-agent weight file {path}")
    check_fits(config, f"tuning-agent weight file {path}", **{**(asdict(expect) if expect else {}), **fields})
    net = QNetwork(config)
    try:
        net.load_state_dict(dict(blob["state_dict"]), strict=True)
    except (RuntimeError, KeyError, TypeError) as exc:
        raise WeightsError(f"tuning-agent weight file {path} does not fit its own config "
                           f"({str(exc).splitlines()[0][:200]}). {_FIX}") from exc
    return net.eval(), dict(blob.get("meta") or {})


def check_fits(config: AgentConfig, source: str, **fields) -> None:
    """WeightsError naming `source` unless `config` has each given field's value (e.g.
    sizes=ACTIONS.sizes, k=8, frame_size=(48, 64)): an agent for another action grid, history
    length, history observer, head, frame encoder or observation."""
    for name, value in fields.items():
        have = getattr(config, name, None)
        value = tuple(value) if isinstance(value, list) else value
        if have != value:
            raise WeightsError(f"{source} has {name} = {have!r}, not {value!r}: it was trained for another "
                               f"{_WHAT.get(name, name)}. Fix: use weights trained with {name} = {value!r} "
                               f"(`tnr train agent`), or configure the agent as it was ({name} = {have!r})")


_WHAT = {"sizes": "action grid", "k": "history length", "history": "history observer", "head": "Q head",
         "frame_size": "frame size", "n_frames": "number of frames per observation",
         "encoder_channels": "frame encoder", "n_stats": "observation"}


def agent_from_file(path: str | Path, expect: AgentConfig | None = None, **fields) -> tuple[DQNAgent, dict]:
    """A DQNAgent acting with the weights of `path` (`load_agent`), for evaluation."""
    net, meta = load_agent(path, expect, **fields)
    agent = DQNAgent(net.config)
    agent.online.load_state_dict(net.state_dict())
    agent.online.eval()
    return agent, meta


WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
MANIFEST_KEY = "agent"


def load_default(weights_dir: Path = WEIGHTS_DIR, expect: AgentConfig | None = None) -> tuple[DQNAgent, dict]:
    """The shipped tuning agent (weights/agent.pt, the manifest's "agent" section: Mamba-DQN trained
    by `tnr train agent`), checked against the manifest's sha256; (agent, manifest section)."""
    from models.features import read_manifest_file, shipped_file

    section = read_manifest_file(weights_dir, _FIX).get(MANIFEST_KEY)
    if not isinstance(section, dict) or "file" not in section or "sha256" not in section:
        raise WeightsError(f"weights manifest {weights_dir / 'manifest.json'} has no {MANIFEST_KEY!r} section with "
                           f"'file' and 'sha256'. {_FIX}")
    path, _ = shipped_file(weights_dir, section, "tuning-agent weight file", _FIX)
    agent, _ = agent_from_file(path, expect)
    return agent, section
