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

__all__ = ["ReachEnv"]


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


def _picture(ws: fulcrum.Workstation, target: np.ndarray, height: int = 240, width: int = 320) -> np.ndarray:
    """A side view (x across, z down into the body) of the trocar, the tool shaft to the tip, the
    target and the body wall: ``(height, width, 3)`` uint8."""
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
    # The shaft: from outside the body, through the fulcrum, to the wrist; then to the tip.
    wrist = g[:3, 3]
    outside = -0.3 * wrist / max(np.linalg.norm(wrist), 1e-9) * depth
    line(outside, wrist, (60, 60, 60), 2)
    line(wrist, tip, (30, 30, 200), 1)
    dot(np.zeros(3), (200, 120, 100), 4)
    dot(target, (0, 160, 0), 4)
    dot(tip, (200, 0, 0), 3)
    return img


gym.register(id="fulcrum/Reach-v0", entry_point="fulcrum.envs:ReachEnv", max_episode_steps=200)
