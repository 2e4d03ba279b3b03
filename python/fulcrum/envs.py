"""Gymnasium environments on the workstation. Importing this module registers them::

    import gymnasium as gym
    import fulcrum.envs  # noqa: F401  (registers the ids)
    env = gym.make("fulcrum/Reach-v0")
    envs = gym.make_vec("fulcrum/Reach-v0", num_envs=64, vectorization_mode="vector_entry_point")

- ``fulcrum/Reach-v0`` (:class:`ReachEnv`, :class:`ReachVectorEnv`): drive the gripper tip to a
  target in the slave's workspace.
- ``fulcrum/Palpate-v0`` (:class:`PalpateEnv`, :class:`PalpateVectorEnv`): press the tip on the
  tissue to a target force without exceeding a bound.

A task is written once, over a batch of sub-environments (:class:`_Task`): the single environment
is a batch of one on :class:`fulcrum.Workstation`, the vector environment a batch of many on
``fulcrum._fulcrum.Workstations``, stepped in Rust over every core. ``docs/python.md`` gives the
rewards, terminations and observations.
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import fulcrum

__all__ = ["PalpateEnv", "PalpateVectorEnv", "ReachEnv", "ReachVectorEnv"]


def _whole(v: Any, name: str, least: int = 1) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < least:
        raise ValueError(f"{name} = {v!r}: a whole number, at least {least}")
    return int(v)


def _positive(v: Any, name: str) -> float:
    if not (isinstance(v, (int, float, np.floating, np.integer)) and np.isfinite(v) and v > 0):
        raise ValueError(f"{name} = {v!r}: finite and positive")
    return float(v)


class _One:
    """A :class:`fulcrum.Workstation` seen as a batch of one, with the calls of ``Workstations``."""

    def __init__(self, ws: fulcrum.Workstation):
        self.ws = ws
        self.dt = ws.dt

    def reset_and_home(self, indices, seeds, max_cycles):
        self.ws.reset(seed=seeds[0])
        wait = max_cycles * self.dt
        return [self.ws.enable(wait=wait) and self.ws.home(wait=wait)]

    def servo_cv(self, v, n):
        # The task has checked the velocity (finite, bounded) and the count: straight to the core.
        done, refusal = self.ws._ws.servo_cv(np.ascontiguousarray(v[0], dtype=np.float64), n, True)
        return np.array([done]), [refusal]

    def measured_js(self):
        return self.ws._ws.measured_js()[None]

    def measured_tip(self):
        return self.ws._ws.measured_tip()[None]

    def contact_force(self):
        return np.array([self.ws._ws.contact_force()])

    def safety_response(self):
        return [self.ws._ws.safety_response()]


class _Task:
    """A task over ``n`` sub-environments on a batch of workstations ``ws`` (``_One`` or
    ``Workstations``): the motion of a step (``servo_cv`` at the action's velocity for
    ``frame_skip`` cycles, a refused one holding), the joints' rates, and the task's draw,
    observation and score."""

    obs_dim = 0

    def __init__(self, ws, n: int, robot: fulcrum.Robot, frame_skip: int, max_speed: float):
        self.ws, self.n, self.robot = ws, n, robot
        self.frame_skip = _whole(frame_skip, "frame_skip")
        self.max_speed = _positive(max_speed, "max_speed")
        self.home_pose = robot.home_pose()
        self.home_tip = fulcrum.slave_tip(fulcrum.slave_ik(self.home_pose, robot=robot)[0], robot=robot)
        self.q = np.zeros((n, 7))
        self.rate = np.zeros((n, 7))
        self._step_s = self.ws.dt * self.frame_skip
        # The gripper tips by FK of the measurements, read once a step for the score and the
        # observation.
        self.tip = np.zeros((n, 3))

    def reset(self, rng: np.random.Generator, idx: np.ndarray) -> None:
        seeds = [int(s) for s in rng.integers(0, 2**63, size=len(idx))]
        homed = self.ws.reset_and_home([int(i) for i in idx], seeds, int(5.0 / self.ws.dt))
        if not all(homed):
            raise fulcrum.FulcrumError("reset: the slave did not home")
        self.draw(rng, idx)
        self.q[idx] = self.ws.measured_js()[idx]
        self.rate[idx] = 0.0
        self.tip[idx] = self.ws.measured_tip()[idx]

    def move(self, actions: np.ndarray, still: np.ndarray) -> np.ndarray:
        """One step's motion; ``still`` sub-environments hold. Whether each was refused."""
        # The ufuncs themselves rather than np.clip and np.all, whose Python wrappers cost more
        # than the arithmetic on a few numbers; a NaN passes the bounds and fails the check.
        a = np.minimum(np.maximum(np.asarray(actions, dtype=np.float64).reshape(self.n, 3), -1.0), 1.0)
        if not np.isfinite(a).all():
            raise ValueError("action: not finite")
        v = a * self.max_speed
        if still.any():
            v[still] = 0.0
        _, refusals = self.ws.servo_cv(v, self.frame_skip)
        q = self.ws.measured_js()
        self.rate = (q - self.q) / self._step_s
        self.q = q
        self.tip = self.ws.measured_tip()
        return np.array([r is not None for r in refusals])

    def draw(self, rng: np.random.Generator, idx: np.ndarray) -> None:
        raise NotImplementedError

    def observe(self) -> np.ndarray:
        raise NotImplementedError

    def score(self, refused: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict]:
        raise NotImplementedError


class _Reach(_Task):
    obs_dim = 20

    def __init__(self, ws, n, robot, frame_skip=10, max_speed=0.05, target_range=0.02, tolerance=0.002):
        super().__init__(ws, n, robot, frame_skip, max_speed)
        self.target_range = _positive(target_range, "target_range")
        self.tolerance = _positive(tolerance, "tolerance")
        self.targets = np.repeat(self.home_tip[None], n, axis=0)

    def draw(self, rng, idx):
        # A target that IK reaches with the home orientation: the tool frame moved with the tip.
        for i in idx:
            for _ in range(100):
                offset = rng.uniform(-self.target_range, self.target_range, size=3)
                g = self.home_pose.copy()
                g[:3, 3] += offset
                if fulcrum.slave_ik(g[None], robot=self.robot)[2][0]:
                    break
            self.targets[i] = self.home_tip + offset

    def distance(self) -> np.ndarray:
        # np.linalg.norm's own sum and root, without its checks.
        d = self.tip - self.targets
        return np.sqrt((d * d).sum(axis=1))

    def observe(self):
        return np.concatenate([self.q, self.rate, self.tip, self.targets], axis=1, dtype=np.float32)

    def info(self):
        return {"distance": self.distance()}

    def score(self, refused):
        d = self.distance()
        safety = self.ws.safety_response()
        unsafe = np.array([r is not None for r in safety])
        reached = d < self.tolerance
        reward = -100.0 * d - 1.0 * refused + 10.0 * reached - 100.0 * unsafe
        return reward, reached | unsafe, {"distance": d, "refused": refused, "safety": np.array(safety, dtype=object)}


class _Palpate(_Task):
    obs_dim = 19

    def __init__(self, ws, n, robot, bound, frame_skip=10, max_speed=0.01, hold_steps=10):
        super().__init__(ws, n, robot, frame_skip, max_speed)
        self.bound = _positive(bound, "bound")
        self.hold_steps = _whole(hold_steps, "hold_steps")
        self.targets = np.full(n, 0.5 * self.bound)
        self.held = np.zeros(n, dtype=np.int64)

    def draw(self, rng, idx):
        self.targets[idx] = rng.uniform(0.2, 0.6, size=len(idx)) * self.bound
        self.held[idx] = 0

    def observe(self):
        f = self.ws.contact_force()
        return np.concatenate(
            [self.q, self.rate, self.tip, f[:, None], self.targets[:, None]], axis=1, dtype=np.float32
        )

    def info(self):
        return {"force": self.ws.contact_force(), "target_force": self.targets.copy()}

    def score(self, refused):
        f = self.ws.contact_force()
        near = np.abs(f - self.targets) <= 0.1 * self.targets
        self.held = np.where(near, self.held + 1, 0)
        held = self.held >= self.hold_steps
        over = f > self.bound
        safety = self.ws.safety_response()
        unsafe = np.array([r is not None for r in safety])
        reward = -np.abs(f - self.targets) / self.targets + 10.0 * held - 100.0 * (over | unsafe)
        info = {
            "force": f,
            "target_force": self.targets.copy(),
            "refused": refused,
            "safety": np.array(safety, dtype=object),
            "over_bound": over,
        }
        return reward, held | over | unsafe, info


def _single_info(info: dict) -> dict:
    out = {}
    for k, v in info.items():
        x = v[0]
        out[k] = x.item() if isinstance(x, np.generic) else x
    return out


class _SingleEnv(gym.Env):
    """A task on one :class:`fulcrum.Workstation`."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def _setup(self, task: _Task, ws: fulcrum.Workstation, render_mode: Optional[str]):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode = {render_mode!r}: None or 'rgb_array'")
        self.task, self.ws, self.render_mode = task, ws, render_mode
        self.frame_skip = task.frame_skip
        self.metadata = {**self.metadata, "render_fps": max(1, round(1.0 / (ws.dt * task.frame_skip)))}
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(task.obs_dim,), dtype=np.float32)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        self.task.reset(self.np_random, np.array([0]))
        return self.task.observe()[0], _single_info(self.task.info())

    # No sub-environment held still: the single env always moves by its action.
    _none_still = np.zeros(1, dtype=bool)

    def step(self, action: Any):
        refused = self.task.move(np.asarray(action)[None], self._none_still)
        reward, terminated, info = self.task.score(refused)
        info = _single_info(info)
        return self.task.observe()[0], float(reward[0]), bool(terminated[0]), False, info


class ReachEnv(_SingleEnv):
    """Reach: the gripper tip to a target, by a bounded Cartesian velocity of the tool.

    - Action ``(3,)`` in ``[-1, 1]``: the tool's velocity in F (the fulcrum frame, z into the
      body) as a fraction of ``max_speed`` (m/s), held for ``frame_skip`` servo cycles, each
      through the slave's IK, ``servo_jp`` and the joint servos (CRTK ``servo_cv``); the wrist's
      orientation is kept. A refused motion (IK or a joint limit) holds for the step.
    - Observation ``(20,)`` float32: ``measured_js`` (7: ``l0 l1 l2`` m, ``theta0 theta1 theta2``
      rad, gripper rad), their rates over the last step (7, per s), the tip by FK of the
      measurements (3, m, in F) and the target (3, m, in F).
    - Reward per step: ``-100 d`` (``d`` the tip-to-target distance, m: minus centimetres), ``-1``
      when the slave refused the motion, ``+10`` on reaching (``d < tolerance``), ``-100`` when the
      safety monitor clamped, paused or stopped.
    - Terminated: reached, or a safety response. Truncated: after ``max_episode_steps`` (200 by
      the registration).
    - ``reset`` powers the slave, homes it (about 0.5 s simulated) and draws the target
      uniformly in a box of ``+-target_range`` about the home tip, kept where IK reaches it.
    """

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
        ws = fulcrum.Workstation(robot, seed=0, safety=safety)
        self._setup(_Reach(_One(ws), 1, ws.robot, frame_skip, max_speed, target_range, tolerance), ws, render_mode)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return _picture(self.ws, self.task.targets[0])


class PalpateEnv(_SingleEnv):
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
        robot = robot if robot is not None else fulcrum.Robot()
        self.tissue_depth = _tissue_depth(robot, tissue_gap)
        ws = fulcrum.Workstation(robot, seed=0, safety=True, tissue_depth=self.tissue_depth)
        self.bound = float(ws.tissue_bound if bound is None else _positive(bound, "bound"))
        self._setup(_Palpate(_One(ws), 1, robot, self.bound, frame_skip, max_speed, hold_steps), ws, render_mode)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        tip = self.ws.measured_tip()
        return _picture(self.ws, np.array([tip[0], tip[1], self.tissue_depth]), surface=self.tissue_depth)


def _tissue_depth(robot: fulcrum.Robot, gap: float) -> float:
    home_tip = fulcrum.slave_tip(fulcrum.slave_ik(robot.home_pose(), robot=robot)[0], robot=robot)
    return float(home_tip[2] + _positive(gap, "tissue_gap"))


class _VectorEnv(gym.vector.VectorEnv):
    """A task on ``num_envs`` workstations stepped in Rust in one call over every core
    (``fulcrum._fulcrum.Workstations``); each sub-environment truncated after
    ``max_episode_steps``. An ended sub-environment is reset at the next step (Gymnasium's
    next-step autoreset: that step's action is ignored for it and its reward is 0)."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP, "render_modes": []}

    def _setup(self, task: _Task, num_envs: int, max_episode_steps: int):
        self.task = task
        self.num_envs = num_envs
        self.max_episode_steps = _whole(max_episode_steps, "max_episode_steps")
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, shape=(task.obs_dim,), dtype=np.float32)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self._steps = np.zeros(num_envs, dtype=np.int64)
        self._ended = np.zeros(num_envs, dtype=bool)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        self.task.reset(self.np_random, np.arange(self.num_envs))
        self._steps[:] = 0
        self._ended[:] = False
        return self.task.observe(), self.task.info()

    def step(self, actions: Any):
        restart = np.flatnonzero(self._ended)
        refused = self.task.move(actions, self._ended)
        if len(restart):
            self.task.reset(self.np_random, restart)
            self._steps[restart] = 0
        reward, terminated, info = self.task.score(refused)
        self._steps += 1
        truncated = (self._steps >= self.max_episode_steps) & ~terminated
        reward[restart] = 0.0
        terminated[restart] = False
        truncated[restart] = False
        self._ended = terminated | truncated
        return self.task.observe(), reward, terminated, truncated, info


class ReachVectorEnv(_VectorEnv):
    """:class:`ReachEnv` as ``num_envs`` sub-environments stepped together in Rust."""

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
        n = _whole(num_envs, "num_envs")
        robot = robot if robot is not None else fulcrum.Robot()
        self.ws = fulcrum._fulcrum.Workstations(n, robot, 0, bool(safety), threads)
        self._setup(_Reach(self.ws, n, robot, frame_skip, max_speed, target_range, tolerance), n, max_episode_steps)


class PalpateVectorEnv(_VectorEnv):
    """:class:`PalpateEnv` as ``num_envs`` sub-environments stepped together in Rust."""

    def __init__(
        self,
        num_envs: int = 8,
        robot: Optional[fulcrum.Robot] = None,
        frame_skip: int = 10,
        max_speed: float = 0.01,
        tissue_gap: float = 0.005,
        hold_steps: int = 10,
        bound: Optional[float] = None,
        max_episode_steps: int = 300,
        threads: Optional[int] = None,
    ):
        n = _whole(num_envs, "num_envs")
        robot = robot if robot is not None else fulcrum.Robot()
        self.tissue_depth = _tissue_depth(robot, tissue_gap)
        self.ws = fulcrum._fulcrum.Workstations(n, robot, 0, True, threads, self.tissue_depth)
        self.bound = float(self.ws.tissue_bound if bound is None else _positive(bound, "bound"))
        task = _Palpate(self.ws, n, robot, self.bound, frame_skip, max_speed, hold_steps)
        self._setup(task, n, max_episode_steps)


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


gym.register(
    id="fulcrum/Reach-v0",
    entry_point="fulcrum.envs:ReachEnv",
    vector_entry_point="fulcrum.envs:ReachVectorEnv",
    max_episode_steps=200,
)
gym.register(
    id="fulcrum/Palpate-v0",
    entry_point="fulcrum.envs:PalpateEnv",
    vector_entry_point="fulcrum.envs:PalpateVectorEnv",
    max_episode_steps=300,
)
