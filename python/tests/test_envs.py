"""The Gymnasium environments: the checker, seeding, a policy that reaches, the picture."""

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env

import fulcrum.envs  # noqa: F401  (registers the ids)


def test_reach_passes_the_gymnasium_checker():
    env = gym.make("fulcrum/Reach-v0")
    check_env(env.unwrapped, skip_render_check=True)


def test_seeding_makes_episodes_repeatable():
    def episode(seed):
        env = gym.make("fulcrum/Reach-v0")
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in np.linspace(-1, 1, 15).reshape(5, 3):
            out.append(env.step(a)[0])
        return np.array(out)

    np.testing.assert_array_equal(episode(3), episode(3))
    assert not np.array_equal(episode(3)[0], episode(4)[0])


def test_a_proportional_policy_reaches_the_target():
    env = gym.make("fulcrum/Reach-v0")
    obs, info = env.reset(seed=1)
    assert info["distance"] > 0.002
    for _ in range(200):
        tip, target = obs[14:17], obs[17:20]
        obs, reward, terminated, truncated, info = env.step(np.clip((target - tip) / 0.005, -1, 1))
        if terminated or truncated:
            break
    assert terminated and info["distance"] < 0.002 and info["safety"] is None


def test_render_gives_a_picture():
    env = gym.make("fulcrum/Reach-v0", render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    assert (img != 255).any(axis=2).sum() > 100
