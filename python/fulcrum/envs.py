"""Gymnasium environments on the workstation. Importing this module registers them::

    import gymnasium as gym
    import fulcrum.envs  # noqa: F401  (registers the ids)
    env = gym.make("fulcrum/Reach-v0")

``fulcrum/Reach-v0`` (:class:`ReachEnv`): drive the gripper tip to a target in the slave's
workspace. See ``docs/python.md`` for the reward, the termination and the observation.
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import fulcrum

__all__ = ["PalpateEnv", "ReachEnv", "ReachVectorEnv"]


class ReachEnv(gym.Env):
    """Reach: the gripper tip to a target, by a bounded Cartesian velocity of the tool.

    - Action ``(3,)`` in ``[-1, 1]``: the tool's velocity in F (the fulcrum frame, z into the
      body) as a fraction of ``max_speed`` (m/s), held for ``frame_skip`` servo cycles, each
      through the slave's IK, ``servo_jp`` and the joint servos (CRTK ``servo_cv``); the wrist's
      orientation is kept.
    - Observation ``(20,)`` float32: ``measured_js`` (7: ``l0 l1 l2`` m, ``theta0 theta1 theta2``
      rad, gripper rad), their rates over the last step (7, per s), the tip by FK of the
      measurements (3, m, in F) and the target (3, m, in F).
    - Reward per step: ``-100 d`` (``d`` the tip-to-target distance, m: minus centimetres), ``-1``
      when the slave refused the motion (IK or a joint limit: the setpoint holds), ``+10`` on
      reaching (``d < tolerance``), ``-100`` when the safety monitor clamped, paused or stopped.
    - Terminated: reached, or a safety response. Truncated: after ``max_episode_steps`` (200 by
      the registration).
    - ``reset`` powers the slave, homes it (about 0.5 s simulated) and draws the target
      uniformly in a box of ``+-target_range`` about the home tip, kept where IK reaches it.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        robot: Optional[fulcrum.Robot] = None,
        frame_skip: int = 10,
        max_speed: float = 0.05,
        target_range: float = 0.02,
        tolerance: float = 0.002,
        safety: bool = True,
        render_mode: Optional[str] = None,
    ):
        if not (isinstance(frame_skip, (int, np.integer)) and frame_skip >= 1):
            raise ValueError(f"frame_skip = {frame_skip!r}: a whole number, at least 1")
        for name, v in (("max_speed", max_speed), ("target_range", target_range), ("tolerance", tolerance)):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} = {v!r}: finite and positive")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode = {render_mode!r}: None or 'rgb_array'")
        self.ws = fulcrum.Workstation(robot, seed=0, safety=safety)
        self.frame_skip = int(frame_skip)
        self.max_speed = float(max_speed)
        self.target_range = float(target_range)
        self.tolerance = float(tolerance)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": max(1, round(1.0 / (self.ws.dt * self.frame_skip)))}
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(20,), dtype=np.float32)
        self._home_pose = self.ws.robot.home_pose()
        self._home_tip = fulcrum.slave_tip(fulcrum.slave_ik(self._home_pose, robot=self.ws.robot)[0], robot=self.ws.robot)
        self._target = self._home_tip.copy()
        self._q = np.zeros(7)
        self._rate = np.zeros(7)

    def _obs(self) -> np.ndarray:
        return np.concatenate([self._q, self._rate, self.ws.measured_tip(), self._target]).astype(np.float32)

    def _distance(self) -> float:
        return float(np.linalg.norm(self.ws.measured_tip() - self._target))

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        self.ws.reset(seed=int(self.np_random.integers(0, 2**63)))
        if not (self.ws.enable(wait=1.0) and self.ws.home(wait=5.0)):
            raise fulcrum.FulcrumError(f"reset: the slave did not home ({self.ws.operating_state()})")
        # A target that IK reaches with the home orientation: the tool frame is moved with the tip.
        for _ in range(100):
            offset = self.np_random.uniform(-self.target_range, self.target_range, size=3)
            g = self._home_pose.copy()
            g[:3, 3] += offset
            _, _, ok = fulcrum.slave_ik(g[None], robot=self.ws.robot)
            if ok[0]:
                break
        self._target = self._home_tip + offset
        self._q = self.ws.measured_js()
        self._rate = np.zeros(7)
        return self._obs(), {"distance": self._distance()}

    def step(self, action: Any):
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(3), -1.0, 1.0)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action = {action!r}: not finite")
        _done, refusal = self.ws.servo_cv(a * self.max_speed, self.frame_skip)
        # A refused cycle holds; the step's remaining cycles hold too.
        rest = self.frame_skip - _done - (1 if refusal else 0)
        if rest > 0:
            self.ws.step(n=rest)
        q = self.ws.measured_js()
        self._rate = (q - self._q) / (self.ws.dt * self.frame_skip)
        self._q = q
        d = self._distance()
        reward = -100.0 * d
        if refusal is not None:
            reward -= 1.0
        reached = d < self.tolerance
        if reached:
            reward += 10.0
        safety = self.ws.safety_response()
        if safety is not None:
            reward -= 100.0
        info = {"distance": d, "refusal": refusal, "safety": safety}
        return self._obs(), float(reward), bool(reached or safety is not None), False, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return _picture(self.ws, self._target)


def _picture(
    ws: fulcrum.Workstation,
    target: np.ndarray,
    surface: Optional[float] = None,
    height: int = 240,
    width: int = 320,
) -> np.ndarray:
    """A side view (x across, z down into the body) of the trocar, the tool shaft to the tip, the
    target, the body wall and, if given, the tissue's surface at depth ``surface``: ``(height,
    width, 3)`` uint8."""
    img = np.full((height, width, 3), 255, dtype=np.uint8)
    tip = ws.measured_tip()
    g = ws.measured_cp()
    # Scale: the home tip's depth fills two thirds of the height.
    depth = max(float(np.linalg.norm(tip)), 0.05)
    scale = 0.66 * height / depth
    top = int(0.15 * height)

    def px(p):
        return int(width / 2 + p[0] * scale), int(top + p[2] * scale)

    def line(p0, p1, colour, thick=1):
        (x0, y0), (x1, y1) = px(p0), px(p1)
        n = max(abs(x1 - x0), abs(y1 - y0), 1)
        for t in np.linspace(0.0, 1.0, n + 1):
            x, y = int(round(x0 + (x1 - x0) * t)), int(round(y0 + (y1 - y0) * t))
            img[max(0, y - thick): y + thick + 1, max(0, x - thick): x + thick + 1] = colour

    def dot(p, colour, r=3):
        x, y = px(p)
        img[max(0, y - r): y + r + 1, max(0, x - r): x + r + 1] = colour

    # The body wall through the fulcrum (z = 0), the tissue below.
    img[top: top + 2, :] = (200, 120, 100)
    img[top + 2:, :] = np.minimum(img[top + 2:, :], np.array([255, 240, 235], dtype=np.uint8))
    if surface is not None:
        y = px([0.0, 0.0, surface])[1]
        img[max(0, y):, :] = np.minimum(img[max(0, y):, :], np.array([230, 170, 170], dtype=np.uint8))
    # The shaft: from outside the body, through the fulcrum, to the wrist; then to the tip.
    wrist = g[:3, 3]
    outside = -0.3 * wrist / max(np.linalg.norm(wrist), 1e-9) * depth
    line(outside, wrist, (60, 60, 60), 2)
    line(wrist, tip, (30, 30, 200), 1)
    dot(np.zeros(3), (200, 120, 100), 4)
    dot(target, (0, 160, 0), 4)
    dot(tip, (200, 0, 0), 3)
    return img


class PalpateEnv(gym.Env):
    """Palpate: press the gripper tip on the tissue to a target force without exceeding a bound.

    The robot file's tissue (``plant.environment.tissue``: its contact law and hidden inclusion) is
    placed with its surface ``tissue_gap`` below the home tip, facing the fulcrum.

    - Action ``(3,)`` in ``[-1, 1]``: the tool's velocity in F as a fraction of ``max_speed`` (m/s),
      held ``frame_skip`` cycles, as in :class:`ReachEnv`.
    - Observation ``(19,)`` float32: ``measured_js`` (7), their rates (7), the tip (3, m in F), the
      contact force (N) and the target force (N).
    - The contact force is the tissue's force on the tip in the twin's plant (the truth; the
      paper's robot had no force sensor at the tip).
    - Reward per step: ``-|F - F_target| / F_target``, ``+10`` once the force has stayed within
      10 % of the target for ``hold_steps`` steps, ``-100`` when the force exceeds ``bound`` (N,
      default the force limiter's ``control.force_limit.tissue_bound``) or the safety monitor
      clamped, paused or stopped.
    - Terminated: held, over the bound, or a safety response. Truncated after 300 steps.
    - ``reset`` homes the slave and draws the target force uniformly in ``[0.2, 0.6] bound``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        robot: Optional[fulcrum.Robot] = None,
        frame_skip: int = 10,
        max_speed: float = 0.01,
        tissue_gap: float = 0.005,
        hold_steps: int = 10,
        bound: Optional[float] = None,
        render_mode: Optional[str] = None,
    ):
        if not (isinstance(frame_skip, (int, np.integer)) and frame_skip >= 1):
            raise ValueError(f"frame_skip = {frame_skip!r}: a whole number, at least 1")
        if not (isinstance(hold_steps, (int, np.integer)) and hold_steps >= 1):
            raise ValueError(f"hold_steps = {hold_steps!r}: a whole number, at least 1")
        for name, v in (("max_speed", max_speed), ("tissue_gap", tissue_gap)):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} = {v!r}: finite and positive")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode = {render_mode!r}: None or 'rgb_array'")
        robot = robot if robot is not None else fulcrum.Robot()
        home_tip = fulcrum.slave_tip(fulcrum.slave_ik(robot.home_pose(), robot=robot)[0], robot=robot)
        self.tissue_depth = float(home_tip[2] + tissue_gap)
        self.ws = fulcrum.Workstation(robot, seed=0, safety=True, tissue_depth=self.tissue_depth)
        self.bound = float(self.ws.tissue_bound if bound is None else bound)
        if not (np.isfinite(self.bound) and self.bound > 0):
            raise ValueError(f"bound = {bound!r}: finite and positive (N)")
        self.frame_skip = int(frame_skip)
        self.max_speed = float(max_speed)
        self.hold_steps = int(hold_steps)
        self.render_mode = render_mode
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(19,), dtype=np.float32)
        self._target = 0.5 * self.bound
        self._held = 0
        self._q = np.zeros(7)
        self._rate = np.zeros(7)

    def _obs(self) -> np.ndarray:
        f = self.ws.contact_force()
        return np.concatenate([self._q, self._rate, self.ws.measured_tip(), [f, self._target]]).astype(np.float32)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        self.ws.reset(seed=int(self.np_random.integers(0, 2**63)))
        if not (self.ws.enable(wait=1.0) and self.ws.home(wait=5.0)):
            raise fulcrum.FulcrumError(f"reset: the slave did not home ({self.ws.operating_state()})")
        self._target = float(self.np_random.uniform(0.2, 0.6) * self.bound)
        self._held = 0
        self._q = self.ws.measured_js()
        self._rate = np.zeros(7)
        return self._obs(), {"force": self.ws.contact_force(), "target_force": self._target}

    def step(self, action: Any):
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(3), -1.0, 1.0)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action = {action!r}: not finite")
        done, refusal = self.ws.servo_cv(a * self.max_speed, self.frame_skip)
        rest = self.frame_skip - done - (1 if refusal else 0)
        if rest > 0:
            self.ws.step(n=rest)
        q = self.ws.measured_js()
        self._rate = (q - self._q) / (self.ws.dt * self.frame_skip)
        self._q = q
        f = self.ws.contact_force()
        reward = -abs(f - self._target) / self._target
        self._held = self._held + 1 if abs(f - self._target) <= 0.1 * self._target else 0
        held = self._held >= self.hold_steps
        over = f > self.bound
        safety = self.ws.safety_response()
        if held:
            reward += 10.0
        if over or safety is not None:
            reward -= 100.0
        info = {"force": f, "target_force": self._target, "refusal": refusal, "safety": safety, "over_bound": over}
        return self._obs(), float(reward), bool(held or over or safety is not None), False, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        tip = self.ws.measured_tip()
        return _picture(self.ws, np.array([tip[0], tip[1], self.tissue_depth]), surface=self.tissue_depth)


class ReachVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` Reach environments stepped in Rust in one call over every core
    (:class:`fulcrum._fulcrum.Workstations`): the same task, reward and termination as
    :class:`ReachEnv`, each sub-environment truncated after ``max_episode_steps``. An ended
    sub-environment is reset at the next step (Gymnasium's next-step autoreset: that step's action
    is ignored for it and its reward is 0)."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 8,
        robot: Optional[fulcrum.Robot] = None,
        frame_skip: int = 10,
        max_speed: float = 0.05,
        target_range: float = 0.02,
        tolerance: float = 0.002,
        safety: bool = True,
        max_episode_steps: int = 200,
        threads: Optional[int] = None,
    ):
        if not (isinstance(num_envs, (int, np.integer)) and num_envs >= 1):
            raise ValueError(f"num_envs = {num_envs!r}: a whole number, at least 1")
        self.single = ReachEnv(robot, frame_skip, max_speed, target_range, tolerance, safety)
        self.num_envs = int(num_envs)
        self.ws = fulcrum._fulcrum.Workstations(self.num_envs, self.single.ws.robot, 0, safety, threads)
        self.frame_skip = self.single.frame_skip
        self.max_episode_steps = int(max_episode_steps)
        self.single_action_space = self.single.action_space
        self.single_observation_space = self.single.observation_space
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self._targets = np.zeros((self.num_envs, 3))
        self._q = np.zeros((self.num_envs, 7))
        self._rate = np.zeros((self.num_envs, 7))
        self._steps = np.zeros(self.num_envs, dtype=np.int64)
        self._ended = np.zeros(self.num_envs, dtype=bool)

    def _reset_some(self, idx: np.ndarray) -> None:
        seeds = [int(s) for s in self.np_random.integers(0, 2**63, size=len(idx))]
        homed = self.ws.reset_and_home([int(i) for i in idx], seeds, int(5.0 / self.ws.dt))
        if not all(homed):
            raise fulcrum.FulcrumError("reset: a workstation did not home")
        for i in idx:
            for _ in range(100):
                offset = self.np_random.uniform(-self.single.target_range, self.single.target_range, size=3)
                g = self.single._home_pose.copy()
                g[:3, 3] += offset
                if fulcrum.slave_ik(g[None], robot=self.single.ws.robot)[2][0]:
                    break
            self._targets[i] = self.single._home_tip + offset
        q = self.ws.measured_js()
        self._q[idx] = q[idx]
        self._rate[idx] = 0.0
        self._steps[idx] = 0
        self._ended[idx] = False

    def _obs(self) -> np.ndarray:
        return np.concatenate([self._q, self._rate, self.ws.measured_tip(), self._targets], axis=1).astype(np.float32)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        self._reset_some(np.arange(self.num_envs))
        d = np.linalg.norm(self.ws.measured_tip() - self._targets, axis=1)
        return self._obs(), {"distance": d}

    def step(self, actions: Any):
        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.num_envs, 3), -1.0, 1.0)
        if not np.all(np.isfinite(a)):
            raise ValueError("actions: not finite")
        restart = np.flatnonzero(self._ended)
        v = a * self.single.max_speed
        v[restart] = 0.0
        done, refusals = self.ws.servo_cv(v, self.frame_skip)
        refused = np.array([r is not None for r in refusals])
        if len(restart):
            self._reset_some(restart)
        q = self.ws.measured_js()
        self._rate = (q - self._q) / (self.ws.dt * self.frame_skip)
        self._q = q
        d = np.linalg.norm(self.ws.measured_tip() - self._targets, axis=1)
        safety = self.ws.safety_response()
        unsafe = np.array([s is not None for s in safety])
        reached = d < self.single.tolerance
        reward = -100.0 * d - 1.0 * refused + 10.0 * reached - 100.0 * unsafe
        self._steps += 1
        terminated = reached | unsafe
        truncated = (self._steps >= self.max_episode_steps) & ~terminated
        reward[restart] = 0.0
        terminated[restart] = False
        truncated[restart] = False
        self._ended = terminated | truncated
        return self._obs(), reward, terminated, truncated, {"distance": d}


gym.register(id="fulcrum/Palpate-v0", entry_point="fulcrum.envs:PalpateEnv", max_episode_steps=300)
gym.register(
    id="fulcrum/Reach-v0",
    entry_point="fulcrum.envs:ReachEnv",
    vector_entry_point="fulcrum.envs:ReachVectorEnv",
    max_episode_steps=200,
)
