"""Step a random policy on fulcrum/Reach-v0 and print the rate, in environment steps and in servo
cycles per second, beside the rate of the Rust core stepping alone (the overhead of a Python
step).

    python random_policy.py [--steps N] [--frame-skip K]
"""

import argparse
import time

import gymnasium as gym
import numpy as np

import fulcrum
import fulcrum.envs  # noqa: F401  (registers the ids)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=5000)
    p.add_argument("--frame-skip", type=int, default=10)
    a = p.parse_args()

    env = gym.make("fulcrum/Reach-v0", frame_skip=a.frame_skip)
    env.reset(seed=0)
    env.action_space.seed(0)
    episodes, start = 0, time.perf_counter()
    for _ in range(a.steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            episodes += 1
            env.reset()
    env_s = time.perf_counter() - start
    env_rate = a.steps * a.frame_skip / env_s

    # The core alone: the same number of servo cycles in one call, the GIL released.
    ws = fulcrum.Workstation(seed=0)
    ws.enable(wait=1.0)
    ws.home(wait=5.0)
    cycles = a.steps * a.frame_skip
    start = time.perf_counter()
    ws.servo_cv(np.zeros(3), cycles)
    core_s = time.perf_counter() - start
    core_rate = cycles / core_s

    print(f"fulcrum/Reach-v0, frame_skip={a.frame_skip}: {a.steps} steps ({episodes} episodes ended) in {env_s:.2f} s")
    print(f"  {a.steps / env_s:,.0f} env steps/s, {env_rate:,.0f} servo cycles/s")
    print(f"  the core alone: {core_rate:,.0f} servo cycles/s; a Python step costs "
          f"{(env_s / a.steps - core_s / a.steps) * 1e6:.1f} us over its {a.frame_skip} cycles")


if __name__ == "__main__":
    main()
