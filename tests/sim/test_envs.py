"""The tuning MDP (sim/envs.py) and the windowed VO under it (sim/tuning.py): both environment
checkers, an SB3 DQN trains on it, the reward is the stated formula, bad input is refused."""
from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

import sim.envs  # noqa: F401  (registers tnr/ORBTuning-v0)
from nav.errors import ConfigError
from nav.types import CameraIntrinsics
from nav.vo import ACTIONS, DEFAULT_ACTION
from sim import tuning_data
from sim.envs import ENV_ID, ORBTuningEnv, reward
from sim.recorder import RecordConfig, Sequence, record_route
from sim.teleop import PursuitConfig
from sim.tuning import SequenceVO, ate, camera_poses, compose


@pytest.fixture(scope="module")
def lab_seq() -> Sequence:
    """41 frames (4 s) of the lab loop with the tuning camera (320 x 240, depth), 0.5 m/s."""
    cfg = RecordConfig(rate_hz=10.0, camera=tuning_data.CAMERA, max_frames=41, pursuit=PursuitConfig(speed=0.5))
    return record_route("lab", "default", cfg)


def test_true_relative_motions_compose_back_to_the_true_trajectory(lab_seq):
    T = camera_poses(lab_seq)
    rel = np.linalg.inv(T[:-1]) @ T[1:]
    again = compose(rel, T[0])
    assert np.abs(again - T).max() < 1e-9
    # the camera looks along its +z (OpenCV): forward is the robot's heading
    fwd = T[:, :3, 2]
    yaw = lab_seq.base_pose[:, 2]
    assert np.abs(fwd[:, 0] - np.cos(yaw)).max() < 0.02 and np.abs(fwd[:, 1] - np.sin(yaw)).max() < 0.02
    assert ate(T[:, :3, 3], T[:, :3, 3] + [1.0, -2.0, 0.5]) < 1e-9  # a shifted copy aligns exactly


def test_windows_are_memoised_and_cover_the_sequence(lab_seq):
    vo = SequenceVO(lab_seq)
    spans = vo.windows(15)
    assert spans == [(1, 16), (16, 31), (31, 41)]
    a = vo.window(1, 16, DEFAULT_ACTION)
    assert vo.window(1, 16, DEFAULT_ACTION) is a
    assert a.relative.shape == (15, 4, 4) and a.tracked.all()
    # measured: 0.008-0.02 m window ATE on these frames with the defaults
    assert a.ate_m < 0.05
    total, traj, results = vo.run(DEFAULT_ACTION, 15)
    assert traj.shape == (41, 4, 4) and len(results) == 3 and total < 0.15
    with pytest.raises(ConfigError, match="outside the sequence"):
        vo.window(0, 10, DEFAULT_ACTION)


def test_both_environment_checkers_pass(lab_seq):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = gym.make(ENV_ID, sequences=[lab_seq], window=10, disable_env_checker=True)
    gym_check(env.unwrapped)
    sb3_check(ORBTuningEnv([lab_seq], window=10), warn=True)


def test_the_reward_is_the_stated_formula_of_the_window_ate(lab_seq):
    env = ORBTuningEnv([lab_seq], window=10)
    env.reset(seed=0)
    obs, r, terminated, truncated, info = env.step(DEFAULT_ACTION)
    assert r == pytest.approx(float(np.clip(1 - info["ate_m"] / 0.10, -1, 1)))
    assert obs["frames"].dtype == np.uint8 and obs["frames"].shape == (2, 48, 64)  # the agents' default
    assert obs["stats"][0] == pytest.approx(info["tracked"])
    assert reward(0.0) == 1.0 and reward(0.3) == -1.0 and reward(0.05) == pytest.approx(0.5)
    steps = 1
    while not terminated:
        obs, r, terminated, truncated, info = env.step(0)
        steps += 1
    assert steps == 4 and not truncated  # windows [1,11) [11,21) [21,31) [31,41)
    with pytest.raises(ConfigError, match="call reset"):
        env.step(0)


def test_an_sb3_dqn_trains_on_it():
    """2000 steps of SB3's DQN on a small camera (160 x 120: ORB at a third of the cost a frame)."""
    from stable_baselines3 import DQN

    cam = replace(tuning_data.CAMERA, width=160, height=120)
    seq = record_route("lab", "default", RecordConfig(rate_hz=10.0, camera=cam, max_frames=21))
    env = ORBTuningEnv([seq], window=4, frame_size=(36, 48), n_frames=1, camera=seq.intrinsics)
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # single-sample CNN calls: 10x faster than two contending threads (measured)
    try:
        model = DQN("MultiInputPolicy", env, learning_starts=200, buffer_size=2000, batch_size=16, train_freq=8,
                    target_update_interval=250, seed=0, policy_kwargs={"net_arch": [32]}, verbose=0)
        model.learn(total_timesteps=2000)
    finally:
        torch.set_num_threads(threads)
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert 0 <= int(action) < ACTIONS.n
    assert model.num_timesteps == 2000


def test_bad_input_is_refused_or_recorded(lab_seq):
    env = ORBTuningEnv([lab_seq], window=10)
    env.reset(seed=0)
    for bad in (-1, ACTIONS.n, 2.5, True):
        with pytest.raises(ConfigError, match="outside the action space"):
            env.step(bad)
    # a window with too few features: the VO reports the lost frames, the reward pays for them
    blank = Sequence(lab_seq.t, np.full_like(lab_seq.rgb, 128), lab_seq.depth, lab_seq.base_pose, lab_seq.cam_pos,
                     lab_seq.cam_quat, lab_seq.odom, lab_seq.intrinsics, "lab", "default", "lab/blank", 10.0, 0)
    env2 = ORBTuningEnv([blank], window=10)
    env2.reset(seed=0)
    obs, r, *_ , info = env2.step(DEFAULT_ACTION)
    assert info["tracked"] == 0.0 and obs["stats"][0] == 0.0
    assert r == pytest.approx(reward(info["ate_m"]))
    # a sequence without depth, and one from another camera
    flat = Sequence(lab_seq.t, lab_seq.rgb, None, lab_seq.base_pose, lab_seq.cam_pos, lab_seq.cam_quat, lab_seq.odom,
                    lab_seq.intrinsics, "lab", "default", "lab/no-depth", 10.0, 0)
    with pytest.raises(ConfigError, match="lab/no-depth has no depth"):
        ORBTuningEnv([flat])
    with pytest.raises(ConfigError, match="320 x 240"):
        ORBTuningEnv([lab_seq], camera=CameraIntrinsics(640, 480, np.radians(45.0)))
    with pytest.raises(ConfigError, match="window"):
        ORBTuningEnv([lab_seq], window=1)
    with pytest.raises(ConfigError, match="needs at least"):
        ORBTuningEnv([lab_seq], window=60)


def test_the_online_tuned_vo_makes_the_choices_the_environment_makes(lab_seq):
    """sim.tuning.AgentTunedVO (the agent retuning the VO frame by frame, as in the full loop) sees the
    observations the environment gives: the same greedy actions, the same increments."""
    from models.agents import AgentConfig, DQNAgent
    from sim.agent_training import make_env, rollout
    from sim.tuning import AgentTunedVO

    cfg = AgentConfig(history="gru", k=4, d_model=32, frame_size=(36, 48), encoder_channels=(8, 16))
    env = make_env([lab_seq], window=10, config=cfg)
    agent = DQNAgent(cfg, seed=3)
    offline = rollout(agent, env)
    online = AgentTunedVO(lab_seq.intrinsics, agent, window=10)
    incs = [online(lab_seq.frame(i)) for i in range(len(lab_seq))]
    assert online.actions[:4] == offline["actions"]
    rel = np.concatenate([env.vos[0].window(s, e, a).relative
                          for (s, e), a in zip(env.vos[0].windows(10), offline["actions"])])
    assert incs[0] is None and all(i is not None for i in incs[1:])
    assert np.allclose([np.linalg.norm(i[:2]) for i in incs[1:]], np.linalg.norm(rel[:, [2, 0], 3], axis=1), atol=1e-6)


def test_the_online_tuned_vo_refuses_an_agent_for_another_grid(lab_seq):
    from models.agents import AgentConfig, DQNAgent
    from nav.errors import WeightsError
    from sim.tuning import AgentTunedVO

    with pytest.raises(WeightsError, match="action grid"):
        AgentTunedVO(lab_seq.intrinsics, DQNAgent(AgentConfig(history="none", sizes=(10, 7, 30))))
