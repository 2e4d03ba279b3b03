"""Step a random policy on fulcrum/Reach-v0 and print its rate, in environment steps and in servo
cycles per second, and the Python step's own cost (the time outside the core's cycles); then the
rate of the vector environment, --num-envs workstations stepped in Rust on every core.

    python random_policy.py [--steps N] [--frame-skip K] [--num-envs N]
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
    p.add_argument("--num-envs", type=int, default=64, help="sub-environments of the vector env")
    a = p.parse_args()

    env = gym.make("fulcrum/Reach-v0", frame_skip=a.frame_skip)
    # Time spent in the Rust core's cycles (servo_cv and step), to tell the Python step's own cost.
    core = env.unwrapped.ws._ws
    in_core = [0.0]

    class Timed:
        def __getattr__(self, name):
            f = getattr(core, name)
            if name not in ("servo_cv", "step"):
                return f

            def timed(*args):
                t = time.perf_counter()
                try:
                    return f(*args)
                finally:
                    in_core[0] += time.perf_counter() - t

            return timed

    env.unwrapped.ws._ws = Timed()
    env.reset(seed=0)
    in_core[0] = 0.0
    # The policy's draws are made beforehand: the rate is the environment's, not the sampler's.
    actions = np.random.default_rng(0).uniform(-1, 1, size=(a.steps, 3)).astype(np.float32)
    episodes, start = 0, time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            episodes += 1
            env.reset()
    env_s = time.perf_counter() - start
    env_rate = a.steps * a.frame_skip / env_s
    overhead_us = (env_s - in_core[0]) / a.steps * 1e6

    # The core alone: the same number of servo cycles in one call, the GIL released.
    ws = fulcrum.Workstation(seed=0)
    ws.enable(wait=1.0)
    ws.home(wait=5.0)
    cycles = a.steps * a.frame_skip
    start = time.perf_counter()
    ws.servo_cv(np.zeros(3), cycles)
    core_s = time.perf_counter() - start
    core_rate = cycles / core_s

    # The vector env: num_envs workstations stepped in Rust over every core, then the same steps on
    # one thread, for what the threads gain.
    vec_steps = max(1, a.steps // a.num_envs)
    vec_actions = np.random.default_rng(1).uniform(-1, 1, size=(vec_steps, a.num_envs, 3)).astype(np.float32)

    def vector_rate(**threads):
        envs = gym.make_vec("fulcrum/Reach-v0", num_envs=a.num_envs, vectorization_mode="vector_entry_point",
                            frame_skip=a.frame_skip, **threads)
        envs.reset(seed=0)
        start = time.perf_counter()
        for action in vec_actions:
            envs.step(action)
        vec_s = time.perf_counter() - start
        return envs, vec_s, vec_steps * a.num_envs * a.frame_skip / vec_s

    envs, vec_s, vec_rate = vector_rate()
    _, _, one_thread_rate = vector_rate(threads=1)

    print(f"fulcrum/Reach-v0, frame_skip={a.frame_skip}: {a.steps} steps ({episodes} episodes ended) in {env_s:.2f} s")
    print(f"  {a.steps / env_s:,.0f} env steps/s, {env_rate:,.0f} servo cycles/s")
    print(f"  {in_core[0] / env_s:.0%} of it in the core's cycles (the resets' homing included); "
          f"the Python step's own cost: {overhead_us:.1f} us")
    print(f"  the core alone, holding still: {core_rate:,.0f} servo cycles/s")
    print(f"  vector of {a.num_envs} ({envs.unwrapped.ws.threads} threads): {vec_steps} steps in {vec_s:.2f} s, "
          f"{vec_rate:,.0f} servo cycles/s")
    print(f"  the same on one thread: {one_thread_rate:,.0f} servo cycles/s "
          f"({vec_rate / one_thread_rate:.2f} times faster on {envs.unwrapped.ws.threads})")


if __name__ == "__main__":
    main()
