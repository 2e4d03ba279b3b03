"""fulcrum in Python: the laparoscopic telesurgical workstation of Cavusoglu, Tendick, Cohn and
Sastry (IEEE T-RA, 1999) as a digital twin, at the speed of its Rust core.

- Kinematics, batched over the first axis: :func:`master_fk` (eq. (42)), :func:`master_jacobian`,
  :func:`slave_ik` (Lemmas 1-2), :func:`slave_fk` (eqs. (27)-(39)), :func:`slave_jacobian`.
- :class:`Workstation`: one servo cycle at a time, with the CRTK reads and commands of the dVRK's
  Python client (``measured_js``, ``measured_cp``, ``setpoint_cp``, ``servo_jp``, ``servo_cp``,
  ``operating_state``, ``enable``, ``home``), and :meth:`Workstation.run`, the session of
  ``fulcrum sim``.
- :func:`run`: a scenario's summary, the document of ``fulcrum sim --json``.
- :func:`read_log`: the MCAP log of a run, each topic as numpy arrays.
- ``fulcrum.envs``: Gymnasium environments (``fulcrum/Reach-v0``).

Units are SI (m, rad, s); joints are in the order of :data:`SLAVE_JOINTS`
(``l0 l1 l2 theta0 theta1 theta2``; ``theta1`` is the wrist's roll, ``theta2`` its yaw) and, for the
servo-level reads, :data:`SERVO_JOINTS` (the same and the ``gripper``).
"""

from __future__ import annotations

import json
import os
from typing import Any, Optional, Sequence, Union

import numpy as np

from . import _fulcrum
from ._fulcrum import (
    DEFAULT_SCENARIO,
    MASTER_JOINTS,
    SERVO_JOINTS,
    SLAVE_JOINTS,
    FulcrumError,
    Robot,
    __version__,
)

__all__ = [
    "DEFAULT_SCENARIO",
    "MASTER_JOINTS",
    "SERVO_JOINTS",
    "SLAVE_JOINTS",
    "FulcrumError",
    "Robot",
    "Workstation",
    "__version__",
    "master_fk",
    "master_jacobian",
    "read_log",
    "run",
    "run_setup",
    "scenarios",
    "sweep",
    "sweep_file",
    "slave_fk",
    "slave_ik",
    "slave_jacobian",
]

PathLike = Union[str, "os.PathLike[str]"]

_DEFAULT_ROBOT: Optional[Robot] = None


def _robot(robot: Optional[Robot]) -> Robot:
    global _DEFAULT_ROBOT
    if robot is not None:
        if not isinstance(robot, Robot):
            raise TypeError(f"robot: a fulcrum.Robot, not {type(robot).__name__}")
        return robot
    if _DEFAULT_ROBOT is None:
        _DEFAULT_ROBOT = Robot()
    return _DEFAULT_ROBOT


def _array(x: Any, name: str, shape: Sequence[int]) -> tuple[np.ndarray, bool]:
    """``x`` as a C-contiguous float64 array of ``shape`` or ``(N, *shape)``; whether it was
    batched. A bad shape or a non-finite value raises ValueError naming ``name`` and the index."""
    try:
        a = np.ascontiguousarray(x, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: not an array of numbers ({e})") from None
    shape = tuple(shape)
    if a.shape == shape:
        batched = False
        a = a.reshape((1,) + shape)
    elif a.ndim == len(shape) + 1 and a.shape[1:] == shape:
        batched = True
    else:
        want = " x ".join(map(str, shape))
        raise ValueError(f"{name}: shape {a.shape}, expected ({want}) or (N, {want})")
    if not np.isfinite(a).all():
        bad = np.argwhere(~np.isfinite(a))
        idx = tuple(int(i) for i in bad[0][1:]) if not batched else tuple(int(i) for i in bad[0])
        raise ValueError(f"{name}{list(idx)} = {a[tuple(bad[0])]} is not finite")
    return a, batched


def _vector(x: Any, name: str, n: int) -> np.ndarray:
    a, batched = _array(x, name, (n,))
    if batched:
        raise ValueError(f"{name}: shape {np.shape(x)}, expected ({n},)")
    return a[0]


def _single(refusals: list, what: str) -> None:
    if refusals[0] is not None:
        raise FulcrumError(f"{what}: {refusals[0]}")


def _mask(refusals: list) -> np.ndarray:
    return np.array([r is None for r in refusals], dtype=bool)


def master_fk(q: Any, robot: Optional[Robot] = None):
    """Master forward kinematics, eq. (42): the handle pose in the master's base frame.

    ``q`` ``(6,)`` gives ``(4, 4)``; joints outside the master's limits raise FulcrumError.
    ``q`` ``(N, 6)`` gives ``(g (N, 4, 4), ok (N,))``: a refused row is NaN and False in ``ok``.
    """
    a, batched = _array(q, "q", (6,))
    g, refusals = _robot(robot).master_fk(a)
    if not batched:
        _single(refusals, "master_fk")
        return g[0]
    return g, _mask(refusals)


def master_jacobian(q: Any, frame: str = "space", robot: Optional[Robot] = None):
    """The master's Jacobian, ``(6, 6)`` or ``(N, 6, 6)`` (with ``ok``), twists ``(v, omega)``:
    ``frame="space"`` gives ``V^s = J_s dq/dt`` in the base frame, ``"body"`` the body twist."""
    a, batched = _array(q, "q", (6,))
    j, refusals = _robot(robot).master_jacobian(a, frame)
    if not batched:
        _single(refusals, "master_jacobian")
        return j[0]
    return j, _mask(refusals)


def slave_ik(
    g_ft: Any,
    previous: Any = None,
    trajectory: bool = False,
    robot: Optional[Robot] = None,
):
    """Slave inverse kinematics (Lemmas 1-2): the joints ``l0 l1 l2 theta0 theta1 theta2`` that put
    the tool frame at ``g_ft`` (F, the fulcrum frame).

    ``g_ft`` ``(4, 4)`` gives ``(joints (6,), branch)``, ``branch`` of eq. (6) "positive",
    "negative" or "singular"; an unreachable pose raises FulcrumError saying why. ``(N, 4, 4)``
    gives ``(joints (N, 6), branch list, ok (N,))``. ``previous`` ``(6,)`` chooses the solution
    next to it (branch, wrist singularity, angle unwrapping); with ``trajectory`` each row's
    solution is chosen next to the previous row's, as ``fulcrum kin slave-ik`` does by default.
    """
    a, batched = _array(g_ft, "g_ft", (4, 4))
    prev = None if previous is None else _vector(previous, "previous", 6)
    j, branch, refusals = _robot(robot).slave_ik(a, prev, bool(trajectory))
    if not batched:
        _single(refusals, "slave_ik")
        return j[0], branch[0]
    return j, branch, _mask(refusals)


def slave_fk(joints: Any, robot: Optional[Robot] = None):
    """Slave forward kinematics (eqs. (27)-(39)): the tool frame ``g_ft`` in F.

    ``joints`` ``(6,)`` gives ``g_ft (4, 4)``; joints past their limits, or whose pose puts a
    passive joint (insertion, universal or ball joint) past its limit, raise FulcrumError naming
    the joint. ``(N, 6)`` gives ``(g_ft (N, 4, 4), ok (N,))``. The gripper tip is
    ``slave_tip(joints)``.
    """
    a, batched = _array(joints, "joints", (6,))
    g, _tip, refusals = _robot(robot).slave_fk(a)
    if not batched:
        _single(refusals, "slave_fk")
        return g[0]
    return g, _mask(refusals)


def slave_tip(joints: Any, robot: Optional[Robot] = None):
    """The gripper tip's position in F, ``g_ft (0, 0, wrist_to_gripper)``: ``(3,)``, or
    ``(tip (N, 3), ok (N,))``; refusals as :func:`slave_fk`'s."""
    a, batched = _array(joints, "joints", (6,))
    _g, tip, refusals = _robot(robot).slave_fk(a)
    if not batched:
        _single(refusals, "slave_tip")
        return tip[0]
    return tip, _mask(refusals)


def slave_jacobian(joints: Any, frame: str = "space", robot: Optional[Robot] = None):
    """The slave's Jacobian, ``(6, 6)`` or ``(N, 6, 6)`` (with ``ok``): the tool frame's twist
    ``(v, omega)`` in F (``"space"``) or in the tool frame (``"body"``) per joint rate, the
    gross stage's sensitivity composed with the serial Jacobian of eq. (3)."""
    a, batched = _array(joints, "joints", (6,))
    j, refusals = _robot(robot).slave_jacobian(a, frame)
    if not batched:
        _single(refusals, "slave_jacobian")
        return j[0]
    return j, _mask(refusals)


def scenarios() -> list[str]:
    """The built-in scenarios' names (a script ``.toml`` or a JIGSAWS ``.txt`` path works too)."""
    return list(_fulcrum.scenarios())


class Workstation:
    """The workstation (Fig. 11): the master side, the link, the slave side, its plant and (by
    default) its safety system, one servo cycle (1 kHz) at a time.

    ``Workstation(robot=None, seed=1, safety=True, tissue_depth=None)`` starts powered off
    (``DISABLED``); ``tissue_depth`` (m) places the robot file's tissue with its surface that deep
    below the fulcrum (its contact runs in the safety system's plant stage: ``safety=True``). The
    console's buttons (:meth:`enable`, :meth:`home`, ...) cross the link as on the real console and
    take effect in the following cycles; ``wait`` steps until they have (simulated seconds).
    """

    def __init__(
        self,
        robot: Optional[Robot] = None,
        seed: int = 1,
        safety: bool = True,
        tissue_depth: Optional[float] = None,
    ):
        if robot is not None and not isinstance(robot, (Robot, str, os.PathLike)):
            raise TypeError(f"robot: a fulcrum.Robot or a robot file's path, not {type(robot).__name__}")
        if isinstance(robot, (str, os.PathLike)):
            robot = Robot(os.fspath(robot))
        self.robot = robot if robot is not None else _robot(None)
        if tissue_depth is not None:
            tissue_depth = float(tissue_depth)
        self._ws = _fulcrum.Workstation(self.robot, _seed(seed), bool(safety), tissue_depth)

    # State.
    def reset(self, seed: Optional[int] = None) -> None:
        """Back to the initial state (DISABLED), with a new noise seed if given."""
        self._ws.reset(None if seed is None else _seed(seed))

    @property
    def seed(self) -> int:
        return self._ws.seed

    @property
    def dt(self) -> float:
        """Servo period (s)."""
        return self._ws.dt

    @property
    def time(self) -> float:
        """Simulated time (s)."""
        return self._ws.time

    @property
    def cycle(self) -> int:
        return self._ws.cycle

    # The operator.
    def step(
        self,
        hand_pose: Any = None,
        master_q: Any = None,
        grip: float = 0.0,
        engage: bool = False,
        n: int = 1,
        mark_goal: bool = False,
    ) -> None:
        """``n`` servo cycles with the operator's hand on the handle held at ``hand_pose``
        (``(4, 4)`` in the master's base frame) or at the pose of master joints ``master_q``
        (``(6,)``, eq. (42)); neither: the handle's rest pose. ``grip`` 0 open to 1 closed;
        ``engage`` is the clutch (teleoperation engages when it rises while ENABLED and homed).
        ``mark_goal`` presses the supervisory mode's mark button at the first of the cycles (and
        releases it after): the handle's pose becomes the next goal (the robot file's
        ``control.force_feedback.supervisory_goals``)."""
        if hand_pose is not None and master_q is not None:
            raise ValueError("step: give hand_pose or master_q, not both")
        if master_q is not None:
            hand_pose = master_fk(master_q, self.robot)
        elif hand_pose is not None:
            hand_pose = _array(hand_pose, "hand_pose", (4, 4))[0][0]
        grip = float(grip)
        if not (0.0 <= grip <= 1.0):
            raise ValueError(f"grip = {grip}: must be within [0, 1]")
        n = _count(n, "n")
        self._ws.step(hand_pose, grip, bool(engage), n, bool(mark_goal))

    def enable(self, wait: float = 0.0) -> bool:
        """The console's enable; with ``wait`` > 0, steps (hand at rest) until ENABLED or ``wait``
        simulated seconds have passed. Returns whether the slave is ENABLED."""
        self._ws.request("enable")
        return self._wait(wait, lambda: self.operating_state() == "ENABLED")

    def disable(self, wait: float = 0.0) -> bool:
        """The console's disable (also the way out of FAULT)."""
        self._ws.request("disable")
        return self._wait(wait, lambda: self.operating_state() == "DISABLED")

    def pause(self, wait: float = 0.0) -> bool:
        self._ws.request("pause")
        return self._wait(wait, lambda: self.operating_state() == "PAUSED")

    def resume(self, wait: float = 0.0) -> bool:
        self._ws.request("resume")
        return self._wait(wait, lambda: self.operating_state() == "ENABLED")

    def home(self, wait: float = 0.0) -> bool:
        """The console's home (the slave must be ENABLED when it arrives); with ``wait``, steps
        until homed. Returns CRTK ``is_homed``."""
        self._ws.request("home")
        return self._wait(wait, self.is_homed)

    def _wait(self, wait: float, done) -> bool:
        wait = float(wait)
        if not (wait >= 0.0 and np.isfinite(wait)):
            raise ValueError(f"wait = {wait}: simulated seconds, finite and not negative")
        end = self.time + wait
        while not done() and self.time < end:
            self._ws.step(None, 0.0, False, 10)
        return bool(done())

    # CRTK reads.
    def measured_js(self) -> np.ndarray:
        """``(7,)``: the compensated sensor readings, in the order of :data:`SERVO_JOINTS`."""
        return self._ws.measured_js()

    def setpoint_js(self) -> np.ndarray:
        """``(7,)``: the servos' setpoints."""
        return self._ws.setpoint_js()

    def actual_js(self) -> np.ndarray:
        """``(7,)``: the plant's true joints (the simulation's ground truth)."""
        return self._ws.actual_js()

    def measured_cp(self) -> np.ndarray:
        """``(4, 4)``: the tool frame by FK of the measurements."""
        return self._ws.measured_cp()

    def setpoint_cp(self) -> np.ndarray:
        """``(4, 4)``: the slave's pose setpoint."""
        return self._ws.setpoint_cp()

    def measured_tip(self) -> np.ndarray:
        """``(3,)``: the gripper tip in F by FK of the measurements."""
        return self._ws.measured_tip()

    def contact_force(self) -> float:
        """The tissue's force on the tool's tip at the last plant step (N; 0 without a tissue)."""
        return self._ws.contact_force()

    @property
    def tissue_bound(self) -> float:
        """The force limiter's bound on the tissue force (N)."""
        return self._ws.tissue_bound

    def master_measured_js(self) -> np.ndarray:
        return self._ws.master_measured_js()

    def master_measured_cp(self) -> np.ndarray:
        return self._ws.master_measured_cp()

    def handle_home(self) -> np.ndarray:
        """``(4, 4)``: the handle's rest pose (the master's zero configuration)."""
        return self._ws.handle_home()

    def operating_state(self) -> str:
        """CRTK: "DISABLED", "ENABLED", "PAUSED" or "FAULT"."""
        return self._ws.operating_state()

    def is_homed(self) -> bool:
        return self._ws.is_homed()

    def is_busy(self) -> bool:
        return self._ws.is_busy()

    def teleop_engaged(self) -> bool:
        return self._ws.teleop_engaged()

    # CRTK commands.
    def servo_jp(self, q: Any) -> None:
        """A joint setpoint, ``(7,)`` in the order of :data:`SERVO_JOINTS` or ``(6,)`` (the
        gripper kept); refused (FulcrumError, naming the joint) unless ENABLED, homed and not
        teleoperated, and within the joint and passive limits."""
        a, batched = _array(q, "q", (np.size(q),))
        if batched or a.shape[1] not in (6, 7):
            raise ValueError(f"q: shape {np.shape(q)}, expected (6,) or (7,)")
        q = a[0]
        if q.shape[0] == 6:
            q = np.append(q, self.setpoint_js()[6])
        self._ws.servo_jp(q)

    def servo_cp(self, g_ft: Any) -> None:
        """A pose setpoint ``(4, 4)`` by the slave's IK next to the current setpoint."""
        self._ws.servo_cp(_array(g_ft, "g_ft", (4, 4))[0][0])

    def servo_cv(self, velocity: Any, n: int = 1, hold: bool = False) -> tuple[int, Optional[str]]:
        """Moves the pose setpoint at ``velocity`` ``(3,)`` (m/s in F, orientation kept) for ``n``
        cycles through IK and ``servo_jp``; stops moving at the first refusal (with ``hold`` the
        rest of the ``n`` cycles still run, holding). Returns ``(cycles moved, refusal or
        None)``."""
        return self._ws.servo_cv(_vector(velocity, "velocity", 3), _count(n, "n"), bool(hold))

    # Events and runs.
    def events(self) -> list[dict]:
        """The workstation's events since reset: ``{"time_s", "cycle", "event", ...}``."""
        return json.loads(self._ws.events_json())

    def safety_events(self) -> list[dict]:
        """The safety system's events since reset: ``{"time_s", "check", "what", "value", "limit",
        "response"}``."""
        return json.loads(self._ws.safety_events_json())

    def safety_response(self) -> Optional[str]:
        """The strongest safety response since reset: "stop", "pause", "clamp" or None."""
        return self._ws.safety_response()

    def run(
        self,
        scenario: str = DEFAULT_SCENARIO,
        duration: Optional[float] = None,
        log: Optional[PathLike] = None,
        architecture: Optional[str] = None,
    ) -> dict:
        """Runs a scenario from the initial state as ``fulcrum sim`` does, with this workstation's
        robot, seed and safety system, and returns the summary (the document of ``fulcrum sim
        --json``); ``log`` writes the run's MCAP log; ``architecture`` ("none", "position-error",
        "pp", "pf", "tdpa", "wave", "four-channel", "supervisory") is the force feedback's in place of the robot file's, as ``fulcrum sim
        --architecture`` (docs/teleoperation.md). The GIL is released while it runs."""
        if duration is not None:
            duration = float(duration)
        scenario = os.fspath(scenario)
        log = None if log is None else os.fspath(log)
        return json.loads(self._ws.run_json(scenario, duration, log, architecture))


def run(
    scenario: str = DEFAULT_SCENARIO,
    duration: Optional[float] = None,
    seed: int = 1,
    robot: Optional[Robot] = None,
    safety: bool = True,
    log: Optional[PathLike] = None,
    architecture: Optional[str] = None,
) -> dict:
    """A scenario's summary, as ``fulcrum [--robot R] sim --scenario S --duration D --seed N
    [--architecture A] --json`` gives it (equal but for the wall-clock ``realtime_factor``)."""
    return Workstation(robot, seed=seed, safety=safety).run(scenario, duration, log, architecture)


def run_setup(
    setup: PathLike = "bimanual",
    scenario: PathLike = "bimanual-suturing",
    duration: Optional[float] = None,
    seed: int = 1,
    log: Optional[PathLike] = None,
    architecture: Optional[str] = None,
) -> dict:
    """A setup of several arms (a built-in setup's name or a setup file, docs/bimanual.md) run on a
    two-handed scenario, a one-handed one on both hands, or a JIGSAWS recording's two hands: the
    summary as ``fulcrum sim --setup SETUP --scenario SCENARIO --duration D --seed N --json`` gives
    it (equal but for the wall-clock ``realtime_factor``): ``arms`` (each arm's one-arm summary by
    name), ``min_instrument_distance_mm``, ``min_stage_distance_mm``, ``collision_events``. ``log``
    writes the run's MCAP log, each arm's topics under its name. A bad setup, scenario or duration
    raises ``ValueError`` naming it. The GIL is released while it runs."""
    if duration is not None:
        duration = float(duration)
    log = None if log is None else os.fspath(log)
    return json.loads(
        _fulcrum.run_setup_json(os.fspath(setup), os.fspath(scenario), duration, int(seed), log, architecture)
    )


_RUN_KEYS = ("scenario", "duration", "seed", "safety", "robot")


def _run_one(kw: dict) -> dict:
    """One run of a sweep: the keywords of :func:`run`, the robot as a file's path (or None)."""
    robot = kw.get("robot")
    return run(
        scenario=kw.get("scenario", DEFAULT_SCENARIO),
        duration=kw.get("duration"),
        seed=kw.get("seed", 1),
        robot=None if robot is None else Robot(os.fspath(robot)),
        safety=kw.get("safety", True),
    )


def sweep(
    runs: Optional[Sequence[dict]] = None,
    grid: Optional[dict] = None,
    address: Optional[str] = None,
    max_workers: Optional[int] = None,
) -> list[dict]:
    """Many runs, as one table: ``runs``, a list of keyword sets of :func:`run` (``scenario``,
    ``duration``, ``seed``, ``safety``, ``robot`` as a robot file's path), or ``grid``, a dict of
    such keys to lists of values whose product (in the dict's order, the last key fastest) is the
    runs.

    Without ``address`` the runs go to a thread pool on this machine (the core releases the GIL:
    every core is used); with ``address`` to a Ray cluster, one task per run (``"auto"`` or
    ``"ray://host:10001"`` joins one, ``"local"`` starts one on this machine; Ray from PyPI). The
    result is one row per run, in the runs' order: the run's keywords and ``"summary"``, the
    summary of :func:`run`. Equal wherever it ran, but for each summary's wall-clock
    ``realtime_factor``."""
    if (runs is None) == (grid is None):
        raise ValueError("sweep: give runs or grid, one of them")
    if grid is not None:
        if not isinstance(grid, dict) or not grid:
            raise ValueError("grid: a dict of run keywords to lists of values")
        import itertools

        for k, v in grid.items():
            if isinstance(v, (str, bytes)) or not hasattr(v, "__iter__"):
                raise ValueError(f"grid[{k!r}] = {v!r}: a list of values")
        keys = list(grid)
        runs = [dict(zip(keys, values)) for values in itertools.product(*(list(grid[k]) for k in keys))]
    runs = [dict(r) for r in runs]
    for i, r in enumerate(runs):
        for k in r:
            if k not in _RUN_KEYS:
                raise ValueError(f"run {i}: unknown key {k!r} (the keys are {', '.join(_RUN_KEYS)})")
        if r.get("robot") is not None:
            r["robot"] = os.fspath(r["robot"])
    if address is None:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=max_workers or os.cpu_count() or 1) as pool:
            summaries = list(pool.map(_run_one, runs))
    else:
        try:
            import ray
        except ImportError:
            raise ImportError("sweep(address=...) needs Ray: pip install ray") from None
        started = False
        if not ray.is_initialized():
            ray.init(address=None if address == "local" else address, include_dashboard=False, log_to_driver=False)
            started = True
        try:
            task = ray.remote(_run_one)
            summaries = ray.get([task.remote(r) for r in runs])
        finally:
            if started:
                ray.shutdown()
    return [{**r, "summary": s} for r, s in zip(runs, summaries)]


def sweep_file(path: PathLike, robot: Optional[PathLike] = None, jobs: Optional[int] = None) -> dict:
    """A sweep file (TOML: a grid of robot-file values by dotted key, scenarios, seeds, metrics;
    ``docs/sweep.md``) run by the core on ``jobs`` threads (every core by default), as ``fulcrum
    [--robot R] sweep FILE --json`` runs it: the same document, ``{"grid", "metrics", "runs":
    [{"index", "scenario", "seed", "values", "metrics", "summary"}], ...}``. ``robot`` is the
    robot file when the sweep names none. A bad key or value in the file raises ``ValueError``
    naming it, before any run."""
    return json.loads(
        _fulcrum.sweep_file_json(os.fspath(path), None if robot is None else os.fspath(robot), jobs)
    )


def read_log(path: PathLike, frame: bool = False) -> dict:
    """The MCAP log of a run (``fulcrum sim``, ``fulcrum slave``, :meth:`Workstation.run`), each
    topic as ``{"log_time": (N,), field: array}``: fields by dotted name (``position``,
    ``header.stamp.seconds``, ``pose.orientation.w``, as the log's protobuf schemas name them; enums
    by name), numbers as float arrays ``(N,)`` or ``(N, k)`` (a NaN reading is NaN), booleans as
    bool arrays, text as lists, anything else (lists of messages) parsed from its JSON. With ``frame=True`` each topic is a pandas DataFrame instead (pandas required), a
    ``(N, k)`` field split into columns ``field[0]`` ... ``field[k-1]``."""
    topics = _fulcrum.read_log(os.fspath(path))
    for fields in topics.values():
        for key, value in list(fields.items()):
            if isinstance(value, tuple) and len(value) == 2 and value[0] == "json":
                fields[key] = [None if v is None else json.loads(v) for v in value[1]]
    if not frame:
        return topics
    try:
        import pandas as pd
    except ImportError:
        raise ImportError("read_log(frame=True) needs pandas: pip install pandas") from None
    frames = {}
    for name, fields in topics.items():
        columns = {}
        for key, value in fields.items():
            if isinstance(value, np.ndarray) and value.ndim == 2:
                for i in range(value.shape[1]):
                    columns[f"{key}[{i}]"] = value[:, i]
            else:
                columns[key] = value
        frames[name] = pd.DataFrame(columns)
    return frames


def _seed(seed: Any) -> int:
    if isinstance(seed, (bool, float)) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed = {seed!r}: a whole number")
    if not (0 <= int(seed) < 2**64):
        raise ValueError(f"seed = {seed}: must be within [0, 2^64)")
    return int(seed)


def _count(n: Any, name: str) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"{name} = {n!r}: a whole number, not negative")
    return int(n)
