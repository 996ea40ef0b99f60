"""`tnr train agent`: the tuning agent (models.agents) trained on the tuning MDP (sim.envs) over the
training split of sim.tuning_data, and its greedy evaluation on a sequence.

    tnr train agent                                  # Mamba-DQN, seed 0 -> models/weights/agent.pt
    tnr train agent --history gru --seed 3 --out results/tuning/agents/drqn-3.pt
"""
from __future__ import annotations

import argparse
import os
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from models.agents import WEIGHTS_DIR, AgentConfig, DQNAgent, LearnConfig, check_fits, save_agent
from models.features import file_sha256, write_manifest_key
from nav.errors import ConfigError
from nav.progress import progress_bar
from sim import tuning_data
from sim.envs import ORBTuningEnv
from sim.tuning import SequenceVO

METHODS = {"dqn": "none", "drqn": "gru", "dqn-transformer": "transformer", "mamba-dqn": "mamba"}
"""tune-table's agents by name: their history observer (AgentConfig.history)."""
STEPS = 1500
"""Environment steps of one training run (150 episodes of the training split's 10 windows)."""
LEARN = LearnConfig()
"""The learning settings of every agent trained here (LearnConfig's defaults)."""


def make_env(sequences=None, window: int = 30, config: AgentConfig = AgentConfig(), **kw) -> ORBTuningEnv:
    """The tuning environment with the observation `config`'s agent reads (frames, frame size)."""
    return ORBTuningEnv(sequences, window=window, n_frames=config.n_frames, frame_size=config.frame_size, **kw)


def train(config: AgentConfig = AgentConfig(), learn: LearnConfig = LEARN, seed: int = 0, steps: int = STEPS,
          env: ORBTuningEnv | None = None, show_progress: bool = True) -> tuple[DQNAgent, dict]:
    """Train one agent for `steps` environment steps; returns (agent, log): per-episode return and
    mean window ATE, epsilon, losses, wall time."""
    env = env or make_env(config=config)
    agent = DQNAgent(config, learn, seed)
    obs, _ = env.reset(seed=seed)
    agent.replay.start(obs)
    agent.begin(obs)
    log = {"episode_return": [], "episode_ate_m": [], "loss": [], "epsilon": []}
    ep_r, ep_ate = [], []
    t0 = time.perf_counter()
    with progress_bar(show_progress) as bar:
        task = bar.add_task(f"train {config.history}", total=steps)
        for step in range(steps):
            a = agent.act(explore=True)
            nxt, r, terminated, truncated, info = env.step(a)
            agent.replay.add(a, r, nxt, terminated)
            agent.observe(a, nxt)
            agent.steps += 1
            ep_r.append(r)
            ep_ate.append(info["ate_m"])
            if agent.steps >= learn.learning_starts and step % learn.train_every == 0:
                log["loss"].append(agent.update())
            if terminated or truncated:
                log["episode_return"].append(float(np.sum(ep_r)))
                log["episode_ate_m"].append(float(np.mean(ep_ate)))
                log["epsilon"].append(agent.epsilon())
                ep_r, ep_ate = [], []
                obs, _ = env.reset()
                agent.replay.start(obs)
                agent.begin(obs)
            bar.update(task, completed=step + 1)
    log["wall_s"] = time.perf_counter() - t0
    return agent, log


def rollout(agent: DQNAgent, env: ORBTuningEnv, sequence: int = 0, score: bool = True) -> dict:
    """The greedy policy over one whole sequence of `env`: actions, window rewards and ATEs, and
    (`score`) the sequence ATE of the trajectory its windows compose (sim.tuning.SequenceVO.run;
    NaN without `score`, for timings of the loop alone)."""
    check_fits(agent.config, "the agent", sizes=env.grid.sizes, n_frames=env.n_frames, frame_size=env.frame_size)
    obs, _ = env.reset(seed=0, options={"sequence": sequence})
    agent.begin(obs)
    actions, rewards, ates = [], [], []
    done = False
    while not done:
        a = agent.act(explore=False)
        obs, r, done, _, info = env.step(a)
        agent.observe(a, obs)
        actions.append(a)
        rewards.append(r)
        ates.append(info["ate_m"])
    vo: SequenceVO = env.vos[sequence]
    seq_ate = vo.run(actions, env.window)[0] if score else float("nan")
    return {"actions": actions, "rewards": rewards, "window_ate_m": ates, "mean_reward": float(np.mean(rewards)),
            "ate_m": seq_ate}


def ship(path: str | Path, command: str, weights: Path = WEIGHTS_DIR) -> Path:
    """Copy a trained agent's weight file to weights/agent.pt and record it in the manifest's
    "agent" section (sha256, config, training settings, its training log's figures, `command`)."""
    import shutil

    from models.agents import load_agent

    net, meta = load_agent(path)
    out = weights / "agent.pt"
    shutil.copyfile(path, out)
    out.chmod(0o644)
    returns = meta.get("episode_return", [])
    write_manifest_key(weights, "agent", {
        "file": out.name, "sha256": file_sha256(out), "config": asdict(net.config), "learn": asdict(LEARN),
        "steps": meta.get("steps"), "seed": meta.get("seed"), "window": meta.get("window"),
        "sequences": [s.name for s in tuning_data.split("train")], "train_seconds": meta.get("train_seconds"),
        "episode_return_first10": float(np.mean(returns[:10])) if returns else None,
        "episode_return_last10": float(np.mean(returns[-10:])) if returns else None, "command": command})
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="tnr train agent", description=__doc__.splitlines()[0])
    p.add_argument("--history", choices=sorted(set(METHODS.values())), default="mamba")
    p.add_argument("--head", choices=("factorised", "flat"), default="factorised")
    p.add_argument("--k", type=int, default=8, help="observations in the history")
    p.add_argument("--window", type=int, default=30, help="frames per agent step")
    p.add_argument("--steps", type=int, default=STEPS)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--cache", type=Path, default=tuning_data.DEFAULT_CACHE)
    p.add_argument("--out", type=Path, default=None,
                   help="weight file (default models/weights/agent.pt, recorded in the manifest)")
    args = p.parse_args(argv)
    if args.steps < 1:
        raise ConfigError(f"--steps {args.steps}: must be >= 1")
    if args.threads < 1:
        raise ConfigError(f"--threads {args.threads}: must be >= 1")
    shipped = args.out is None
    out = WEIGHTS_DIR / "agent.pt" if shipped else args.out
    if out.is_dir():
        raise ConfigError(f"--out {out} is a directory: name the weight file to write, e.g. {out / 'agent.pt'}")
    out.parent.mkdir(parents=True, exist_ok=True)  # before training: a bad destination costs no run
    if not os.access(out.parent, os.W_OK):
        raise ConfigError(f"--out {out}: cannot write into {out.parent}; choose another --out")
    torch.set_num_threads(args.threads)
    config = AgentConfig(history=args.history, head=args.head, k=args.k)
    env = make_env(None, args.window, config, cache=args.cache)
    agent, log = train(config, LEARN, args.seed, args.steps, env)
    meta = {"method": next(m for m, h in METHODS.items() if h == args.history), "seed": args.seed,
            "steps": args.steps, "window": args.window, "head": args.head, "train_seconds": log["wall_s"],
            "episode_return": log["episode_return"]}
    if shipped:
        tmp = save_agent(agent, WEIGHTS_DIR / "agent.tmp.pt", meta)
        ship(tmp, "tnr train agent " + " ".join(argv or []))
        tmp.unlink()
    else:
        save_agent(agent, out, meta)
    first, last = np.mean(log["episode_return"][:10]), np.mean(log["episode_return"][-10:])
    print(f"trained {args.history} ({args.head} head, k = {args.k}) for {args.steps} steps in {log['wall_s']:.0f} s: "
          f"episode return {first:.2f} (first 10) -> {last:.2f} (last 10); wrote {out}")
    return 0



