"""A short training run of the tuning agent (sim/agent_training.py) on a small sequence raises its
greedy mean reward above the untrained agent's."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from models.agents import AgentConfig, DQNAgent, LearnConfig
from nav.errors import WeightsError
from sim import tuning_data
from sim.agent_training import make_env, rollout, train

SMALL = AgentConfig(history="mamba", k=4, d_model=32, frame_size=(36, 48), encoder_channels=(8, 16), n_frames=1)
LEARN = LearnConfig(batch=8, learning_starts=40, eps_steps=200, target_every=25, lr=1e-3, train_every=1)


@pytest.fixture(scope="module")
def env():
    """41 frames (4 s) of the lab at 0.8 m/s into a corner taken at up to 2.5 rad/s: windows of 5."""
    spec = tuning_data.TuningSequence("corner", "test", "a fast corner", "lab", speed=0.8, omega_max=2.5,
                                      lookahead=0.4, start_m=3.5, frames=41)
    return make_env([tuning_data.record_sequence(spec)], window=5, config=SMALL)


def test_a_short_training_run_raises_the_mean_reward(env):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        untrained = rollout(DQNAgent(SMALL, LEARN, seed=0), env)
        agent, log = train(SMALL, LEARN, seed=0, steps=320, env=env, show_progress=False)
        trained = rollout(agent, env)
    finally:
        torch.set_num_threads(threads)
    assert len(log["episode_return"]) == 40 and len(trained["actions"]) == 8
    # measured (seed 0, 320 steps): greedy mean reward 0.734 untrained -> 0.832 trained (random actions on
    # the first window: 0.82; seed 1 gains less, 0.697 -> 0.725). Tolerance: half the measured gain
    gain = trained["mean_reward"] - untrained["mean_reward"]
    assert gain > 0.05, (untrained["mean_reward"], trained["mean_reward"])
    assert np.isfinite(trained["ate_m"])


def test_an_agent_for_another_grid_or_camera_is_refused(env):
    with pytest.raises(WeightsError, match="action grid"):
        rollout(DQNAgent(AgentConfig(history="none", sizes=(10, 7, 30), k=4, d_model=32, frame_size=(36, 48),
                                     encoder_channels=(8, 16), n_frames=1)), env)
    with pytest.raises(WeightsError, match="frames"):
        rollout(DQNAgent(AgentConfig(history="none", k=4, d_model=32, encoder_channels=(8, 16))), env)
