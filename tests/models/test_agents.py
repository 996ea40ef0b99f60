"""The tuning agent's networks (models/agents.py): every history observer's step-by-step form
matches its parallel form, the heads pick their argmax, replayed histories are well formed,
weights for another agent are refused."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from models.agents import (AgentConfig, DQNAgent, HistoryReplay, LearnConfig, QNetwork, agent_from_file,
                           load_agent, save_agent)
from nav.errors import ConfigError, WeightsError

SMALL = dict(k=4, d_model=32, frame_size=(36, 48), encoder_channels=(8, 16), n_frames=2)


def _history(B: int, L: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    frames = torch.randint(0, 256, (B, L, 2, 36, 48), generator=g, dtype=torch.uint8)
    stats = torch.rand(B, L, 11, generator=g)
    prev = torch.randint(0, 6300, (B, L), generator=g)
    prev[:, 0] = -1
    return frames, stats, prev, torch.arange(L).repeat(B, 1)


@pytest.mark.parametrize("history", ["mamba", "gru", "transformer", "none"])
def test_each_history_observer_step_by_step_matches_its_parallel_form(history):
    torch.manual_seed(0)
    net = QNetwork(AgentConfig(history=history, **SMALL)).eval()
    frames, stats, prev, pos = _history(3, 5)
    with torch.no_grad():
        x = net.embed(frames, stats, prev, pos)
        parallel = net.history(x)
        state, steps = None, []
        for t in range(x.shape[1]):
            y, state = net.history.step(x[:, t], state)
            steps.append(y)
    # measured: <= 1e-6 (float32 round-off of mambapy's parallel scan against its recurrence)
    assert torch.allclose(torch.stack(steps, 1), parallel, atol=1e-5)
    # and causal: changing the last observation leaves the earlier outputs alone
    frames2, stats2 = frames.clone(), stats.clone()
    frames2[:, -1], stats2[:, -1] = 0, stats2[:, -1] + 1.0  # a black frame, other statistics
    with torch.no_grad():
        other = net.history(net.embed(frames2, stats2, prev, pos))
    assert torch.allclose(other[:, :-1], parallel[:, :-1], atol=1e-5)
    assert not torch.allclose(other[:, -1], parallel[:, -1], atol=1e-4)


@pytest.mark.parametrize("head", ["flat", "factorised"])
def test_the_greedy_action_is_the_argmax_of_q(head):
    torch.manual_seed(1)
    net = QNetwork(AgentConfig(history="none", head=head, **SMALL)).eval()
    frames, stats, prev, pos = _history(2, 3)
    with torch.no_grad():
        out = net(frames, stats, prev, pos)
        action, q_max = net.greedy(out)
        if head == "flat":
            every = out
        else:  # Q(s, a) = V + A_scale + A_levels + A_ratio for every a of the grid
            v, *adv = out
            i, j, k = net.split(torch.arange(6300))
            every = v + adv[0][..., i] + adv[1][..., j] + adv[2][..., k]
            a = torch.randint(0, 6300, (2, 3))
            assert torch.allclose(net.q_of(out, a), every.gather(-1, a[..., None])[..., 0], atol=1e-6)
    assert torch.equal(action, every.argmax(-1))
    assert torch.allclose(q_max, every.max(-1).values, atol=1e-5)


def test_replayed_histories_hold_consecutive_steps_of_one_episode():
    replay = HistoryReplay(100, k=4, rng=np.random.default_rng(0))
    for e in range(3):
        replay.start({"frames": np.full((2, 36, 48), 10 * e, np.uint8), "stats": np.full(11, 10 * e, np.float32)})
        for t in range(6):
            v = 10 * e + t + 1
            o = {"frames": np.full((2, 36, 48), v, np.uint8), "stats": np.full(11, v, np.float32)}
            replay.add(100 * e + t, float(t), o, t == 5)
    b = replay.sample(64)
    assert b["frames"].shape == (64, 5, 2, 36, 48) and b["act"].shape == (64, 4)
    for i in range(64):
        L = int(b["mask"][i].sum())
        obs = b["stats"][i, :, 0].numpy()
        e, t0 = int(obs[0]) // 10, int(obs[0]) % 10
        assert np.array_equal(obs[:L + 1], 10 * e + t0 + np.arange(L + 1))  # o_s .. o_{s+L}
        assert b["act"][i, :L].tolist() == [100 * e + t0 + j for j in range(L)]
        assert b["prev"][i, 0] == (-1 if t0 == 0 else 100 * e + t0 - 1)
        assert bool(b["done"][i, L - 1]) == (t0 + L == 6)


def test_an_update_runs_and_the_target_network_follows_on_schedule():
    agent = DQNAgent(AgentConfig(history="gru", **SMALL), LearnConfig(batch=4, target_every=2), seed=0)
    rng = np.random.default_rng(0)
    for _ in range(3):
        agent.replay.start({"frames": rng.integers(0, 255, (2, 36, 48), dtype=np.uint8),
                            "stats": rng.random(11, dtype=np.float32)})
        for t in range(5):
            agent.replay.add(int(rng.integers(6300)), float(rng.random()),
                             {"frames": rng.integers(0, 255, (2, 36, 48), dtype=np.uint8),
                              "stats": rng.random(11, dtype=np.float32)}, t == 4)
    before = [p.clone() for p in agent.target.parameters()]
    assert np.isfinite(agent.update())
    assert all(torch.equal(a, b) for a, b in zip(before, agent.target.parameters()))
    agent.update()
    online, target = agent.online.state_dict(), agent.target.state_dict()
    assert all(torch.equal(online[n], target[n]) for n in online)
    assert agent.epsilon() == pytest.approx(1.0)


def test_weights_for_another_agent_are_refused(tmp_path):
    agent = DQNAgent(AgentConfig(history="mamba", **SMALL))
    path = save_agent(agent, tmp_path / "a.pt", {"seed": 0})
    net, meta = load_agent(path, AgentConfig(history="mamba", **SMALL))
    assert meta == {"seed": 0}
    loaded, _ = agent_from_file(path)
    mine, theirs = loaded.online.state_dict(), agent.online.state_dict()
    assert all(torch.equal(mine[n], theirs[n]) for n in mine)
    with pytest.raises(WeightsError, match="history length"):
        load_agent(path, k=8)
    with pytest.raises(WeightsError, match="action grid"):
        load_agent(path, sizes=(10, 7, 30))
    with pytest.raises(WeightsError, match="frame encoder"):
        load_agent(path, encoder_channels=(16, 24, 32, 48))
    with pytest.raises(WeightsError, match="history observer"):
        load_agent(path, history="gru")
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(WeightsError, match="corrupt"):
        load_agent(tmp_path / "junk.pt")
    with pytest.raises(WeightsError, match="does not exist"):
        load_agent(tmp_path / "none.pt")
    with pytest.raises(ConfigError, match="history"):
        AgentConfig(history="lstm")


def test_the_shipped_agent_loads_against_its_manifest(tmp_path):
    import json
    import shutil

    from models.agents import WEIGHTS_DIR, load_default

    agent, section = load_default()
    assert agent.config.history == "mamba" and agent.config.sizes == (30, 7, 30) and section["steps"] >= 1000
    # a damaged copy is refused by its sha256
    shutil.copy(WEIGHTS_DIR / "manifest.json", tmp_path / "manifest.json")
    (tmp_path / "agent.pt").write_bytes((WEIGHTS_DIR / "agent.pt").read_bytes()[:-10] + b"0123456789")
    with pytest.raises(WeightsError, match="sha256"):
        load_default(tmp_path)
    data = json.loads((tmp_path / "manifest.json").read_text())
    del data["agent"]
    (tmp_path / "manifest.json").write_text(json.dumps(data))
    with pytest.raises(WeightsError, match="no 'agent' section"):
        load_default(tmp_path)
