//! `fulcrum._fulcrum`: the Rust core of the Python package `fulcrum`.
//!
//! The functions here take and give numpy arrays of already checked shapes (the package's Python
//! layer, `python/fulcrum/__init__.py`, checks shapes and finiteness and names the bad argument);
//! kinematics is batched over the first axis and reports each row's refusal instead of raising, so
//! that one unreachable pose does not lose a batch. Long calls release the GIL.
//!
//! The equations are the paper's (Cavusoglu, Tendick, Cohn and Sastry, IEEE T-RA 1999); each
//! function names the ones it evaluates, as the Rust crates' documentation does.

// PyO3's macros expand to the FFI's unsafe calls; this crate writes none itself.
#![allow(unsafe_code)]
#![allow(missing_docs)]

use std::path::PathBuf;

use fulcrum_kinematics::description::RIGID_TOL;
use fulcrum_kinematics::slave::{Branch, NewtonOptions, SLAVE_JOINT_NAMES};
use fulcrum_kinematics::{Robot, Se3, SlaveJoints};
use fulcrum_sim::experiments::resting_hand;
use fulcrum_sim::record::{Column, McapRecorder, NoRecord};
use fulcrum_sim::run::{RunOptions, SessionOptions};
use fulcrum_sim::safety::{SafeState, SafeWorkstation};
use fulcrum_sim::workstation::{OperatorInput, TimedEvent};
use fulcrum_sim::{Scenario, Workstation, WorkstationState};
use nalgebra::{Matrix6, Vector3};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

create_exception!(
    _fulcrum,
    FulcrumError,
    PyException,
    "A refusal by fulcrum: an unreachable pose, a joint past its limit, a command the slave's state does not accept, a robot file or log that cannot be read. The message says which value and why."
);

fn err(e: impl std::fmt::Display) -> PyErr {
    FulcrumError::new_err(e.to_string())
}

fn se3(rows: numpy::ndarray::ArrayView2<'_, f64>, what: &str) -> Result<Se3, String> {
    let m: [[f64; 4]; 4] = std::array::from_fn(|i| std::array::from_fn(|j| rows[[i, j]]));
    Se3::from_rows(&m, RIGID_TOL).map_err(|e| format!("{what} is not a rigid transform: {e}"))
}

fn put_se3(out: &mut Array3<f64>, i: usize, g: &Se3) {
    for (r, row) in g.to_rows().iter().enumerate() {
        for (c, v) in row.iter().enumerate() {
            out[[i, r, c]] = *v;
        }
    }
}

fn rows_of(g: &Se3) -> Array2<f64> {
    let r = g.to_rows();
    Array2::from_shape_fn((4, 4), |(i, j)| r[i][j])
}

fn put_m6(out: &mut Array3<f64>, i: usize, m: &Matrix6<f64>) {
    for r in 0..6 {
        for c in 0..6 {
            out[[i, r, c]] = m[(r, c)];
        }
    }
}

fn branch_name(b: Branch) -> &'static str {
    match b {
        Branch::Positive => "positive",
        Branch::Negative => "negative",
        Branch::Singular => "singular",
    }
}

type Refusals = Vec<Option<String>>;

/// A robot description, loaded and checked as every command of `fulcrum` checks it.
#[pyclass(frozen, name = "Robot", module = "fulcrum")]
pub struct PyRobot {
    robot: Robot,
}

#[pymethods]
impl PyRobot {
    /// `Robot(path=None)`: the robot file at `path` (TOML), or the built-in 1999 robot.
    #[new]
    #[pyo3(signature = (path=None))]
    fn new(path: Option<PathBuf>) -> PyResult<Self> {
        Ok(Self { robot: fulcrum_sim::load_robot(path.as_deref()).map_err(err)? })
    }

    /// The robot's name.
    #[getter]
    fn name(&self) -> String {
        self.robot.description.robot.name.clone()
    }

    /// The description (SI units) as JSON text, the document of `fulcrum kin describe --json`.
    fn describe_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.robot.description).map_err(err)
    }

    /// The slave's joint limits, `(6, 2)`, in the order of `SLAVE_JOINTS`.
    fn slave_limits<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let l = &self.robot.slave.limits;
        Array2::from_shape_fn((6, 2), |(i, j)| l[i][j]).into_pyarray(py)
    }

    /// The master's joint limits, `(6, 2)`.
    fn master_limits<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let l = &self.robot.master.limits;
        Array2::from_shape_fn((6, 2), |(i, j)| l[i][j]).into_pyarray(py)
    }

    /// The slave's home pose `g_ft`, `(4, 4)`.
    fn home_pose<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        rows_of(&self.robot.slave.home_pose()).into_pyarray(py)
    }

    /// Master forward kinematics, eq. (42), of `(N, 6)` joints: `(g (N, 4, 4), refusals)`; a row
    /// outside the master's joint limits is NaN and its refusal says why.
    fn master_fk<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> (Bound<'py, PyArray3<f64>>, Refusals) {
        let q = q.as_array().to_owned();
        let m = &self.robot.master;
        let (out, refusals) = py.detach(|| {
            let n = q.nrows();
            let mut out = Array3::from_elem((n, 4, 4), f64::NAN);
            let mut refusals = vec![None; n];
            for i in 0..n {
                let qi: [f64; 6] = std::array::from_fn(|k| q[[i, k]]);
                match m.check_limits(&qi) {
                    Ok(()) => put_se3(&mut out, i, &m.fk(&qi)),
                    Err(e) => refusals[i] = Some(e.to_string()),
                }
            }
            (out, refusals)
        });
        (out.into_pyarray(py), refusals)
    }

    /// The master's Jacobian of `(N, 6)` joints, `(N, 6, 6)`: `frame` "space" (`V^s = J_s dq/dt`)
    /// or "body", twists `(v, omega)`.
    fn master_jacobian<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
        frame: &str,
    ) -> PyResult<(Bound<'py, PyArray3<f64>>, Refusals)> {
        let body = frame_is_body(frame)?;
        let q = q.as_array().to_owned();
        let m = &self.robot.master;
        let n = q.nrows();
        let mut out = Array3::from_elem((n, 6, 6), f64::NAN);
        let mut refusals = vec![None; n];
        for i in 0..n {
            let qi: [f64; 6] = std::array::from_fn(|k| q[[i, k]]);
            match m.check_limits(&qi) {
                Ok(()) => put_m6(&mut out, i, &if body { m.jacobian_body(&qi) } else { m.jacobian_space(&qi) }),
                Err(e) => refusals[i] = Some(e.to_string()),
            }
        }
        Ok((out.into_pyarray(py), refusals))
    }

    /// Slave inverse kinematics (Lemmas 1-2) of `(N, 4, 4)` poses `g_ft`: `(joints (N, 6), branch,
    /// refusals)`. With `trajectory`, each row's solution is chosen next to the previous row's
    /// (as `fulcrum kin slave-ik` does by default); `previous` `(6,)` seeds the first row.
    fn slave_ik<'py>(
        &self,
        py: Python<'py>,
        g: PyReadonlyArray3<'py, f64>,
        previous: Option<PyReadonlyArray1<'py, f64>>,
        trajectory: bool,
    ) -> (Bound<'py, PyArray2<f64>>, Vec<Option<&'static str>>, Refusals) {
        let g = g.as_array().to_owned();
        let mut prev = previous.map(|p| {
            let p = p.as_array();
            SlaveJoints::from_array(std::array::from_fn(|k| p[k]))
        });
        let s = &self.robot.slave;
        let (out, branches, refusals) = py.detach(|| {
            let n = g.shape()[0];
            let mut out = Array2::from_elem((n, 6), f64::NAN);
            let (mut branches, mut refusals) = (vec![None; n], vec![None; n]);
            for i in 0..n {
                let solved = se3(g.index_axis(numpy::ndarray::Axis(0), i), "g_ft")
                    .and_then(|pose| s.ik(&pose, prev.as_ref()).map_err(|e| e.to_string()));
                match solved {
                    Ok(sol) => {
                        for (k, v) in sol.joints.to_array().iter().enumerate() {
                            out[[i, k]] = *v;
                        }
                        branches[i] = Some(branch_name(sol.branch));
                        if trajectory {
                            prev = Some(sol.joints);
                        }
                    }
                    Err(e) => refusals[i] = Some(e),
                }
            }
            (out, branches, refusals)
        });
        (out.into_pyarray(py), branches, refusals)
    }

    /// Slave forward kinematics (eqs. (27)-(39)) of `(N, 6)` joints: `(g_ft (N, 4, 4), tip (N, 3),
    /// refusals)`. Joints past their limits, or whose pose puts a passive joint (insertion,
    /// universal or ball joint) past its limit, are refused naming the joint, as IK refuses the
    /// pose. Each row's Newton starts cold (`fulcrum kin slave-fk --cold`).
    fn slave_fk<'py>(
        &self,
        py: Python<'py>,
        joints: PyReadonlyArray2<'py, f64>,
    ) -> (Bound<'py, PyArray3<f64>>, Bound<'py, PyArray2<f64>>, Refusals) {
        let j = joints.as_array().to_owned();
        let s = &self.robot.slave;
        let (g, tip, refusals) = py.detach(|| {
            let n = j.nrows();
            let mut g = Array3::from_elem((n, 4, 4), f64::NAN);
            let mut tip = Array2::from_elem((n, 3), f64::NAN);
            let mut refusals = vec![None; n];
            for i in 0..n {
                let ji = SlaveJoints::from_array(std::array::from_fn(|k| j[[i, k]]));
                let solved = s
                    .check_limits(&ji)
                    .and_then(|()| s.fk_retrying(&ji, None, &NewtonOptions::default()))
                    .and_then(|fk| s.check_passive(&fk.theta_f).map(|()| fk));
                match solved {
                    Ok(fk) => {
                        put_se3(&mut g, i, &fk.g_ft);
                        let t = s.tip(&fk.g_ft);
                        for k in 0..3 {
                            tip[[i, k]] = t[k];
                        }
                    }
                    Err(e) => refusals[i] = Some(e.to_string()),
                }
            }
            (g, tip, refusals)
        });
        (g.into_pyarray(py), tip.into_pyarray(py), refusals)
    }

    /// The slave's Jacobian of `(N, 6)` joints, `(N, 6, 6)`: `frame` "space" (the tool frame's
    /// twist in F) or "body".
    fn slave_jacobian<'py>(
        &self,
        py: Python<'py>,
        joints: PyReadonlyArray2<'py, f64>,
        frame: &str,
    ) -> PyResult<(Bound<'py, PyArray3<f64>>, Refusals)> {
        let body = frame_is_body(frame)?;
        let j = joints.as_array().to_owned();
        let s = &self.robot.slave;
        let n = j.nrows();
        let mut out = Array3::from_elem((n, 6, 6), f64::NAN);
        let mut refusals = vec![None; n];
        for i in 0..n {
            let ji = SlaveJoints::from_array(std::array::from_fn(|k| j[[i, k]]));
            let solved =
                s.check_limits(&ji).and_then(|()| s.fk_retrying(&ji, None, &NewtonOptions::default())).and_then(|fk| {
                    if body { s.jacobian_body(&fk.theta_f, &ji) } else { s.jacobian_space(&fk.theta_f, &ji) }
                });
            match solved {
                Ok((_, m)) => put_m6(&mut out, i, &m),
                Err(e) => refusals[i] = Some(e.to_string()),
            }
        }
        Ok((out.into_pyarray(py), refusals))
    }
}

fn frame_is_body(frame: &str) -> PyResult<bool> {
    match frame {
        "space" => Ok(false),
        "body" => Ok(true),
        other => Err(PyValueError::new_err(format!("frame={other:?}: \"space\" or \"body\""))),
    }
}

/// `n` cycles of CRTK `servo_cv` (linear part) on a station, the hand at rest: each moves the pose
/// setpoint by `v dt` through the slave's IK and `servo_jp`. Stops moving at the first refusal
/// (the cycle of the refusal still runs, holding; with `hold`, so do the rest of the `n`):
/// `(cycles moved, refusal)`.
fn servo_cv_cycles(
    robot: &Robot,
    station: &mut Station,
    events: &mut Vec<TimedEvent>,
    v: &Vector3<f64>,
    n: u64,
    hold: bool,
) -> (u64, Option<String>) {
    let input = resting_hand(station.ws());
    // The setpoint this call last gave the servos: while they still hold it (no safety stage has
    // moved it since), its pose is the `setpoint_cp` given with it (the target it was solved for),
    // and the next cycle need not solve the forward kinematics.
    let mut given: Option<[f64; 7]> = None;
    for i in 0..n {
        let (ws, s) = station.parts();
        let sp = s.slave.setpoint;
        let j = SlaveJoints::from_array(std::array::from_fn(|k| sp[k]));
        let pose = match given {
            Some(g) if g[..6] == sp[..6] => Ok(s.slave.setpoint_cp),
            _ => robot.slave.fk_retrying(&j, Some(&s.slave.theta_f), &ws.newton).map(|fk| fk.g_ft),
        };
        given = None;
        let refusal = match pose {
            Ok(pose) => {
                let target = Se3::new(pose.r, pose.p + v * ws.dt);
                match robot.slave.ik(&target, Some(&j)) {
                    // The inverse kinematics' solution is the setpoint and its pose is the target.
                    Ok(sol) => match ws.servo_jp_solved(s, &sol, sp[6], &target) {
                        Ok(()) => {
                            given = Some(s.slave.setpoint);
                            None
                        }
                        Err(e) => Some(e.to_string()),
                    },
                    Err(e) => Some(e.to_string()),
                }
            }
            Err(e) => Some(e.to_string()),
        };
        station.cycle(&input, events);
        if refusal.is_some() {
            if hold {
                for _ in i + 1..n {
                    station.cycle(&input, events);
                }
            }
            return (i, refusal);
        }
    }
    (n, None)
}

/// The console's enable and home pressed on a station at rest, and cycles run until the slave is
/// homed or `max_cycles` have passed: whether it homed.
fn enable_and_home(station: &mut Station, events: &mut Vec<TimedEvent>, max_cycles: u64) -> bool {
    use fulcrum_link::StateCommand as C;
    let input = resting_hand(station.ws());
    let (ws, s) = station.parts();
    ws.request(s, C::Enable);
    ws.request(s, C::Home);
    for _ in 0..max_cycles {
        if station.state().slave.machine.is_homed {
            return true;
        }
        station.cycle(&input, events);
    }
    station.state().slave.machine.is_homed
}

/// The strongest response of a station's safety system since its reset: 0 none, 1 clamp, 2 pause,
/// 3 stop.
fn worst_response(station: &Station) -> usize {
    use fulcrum_safety::Response;
    let Station::Safe(_, s) = station else { return 0 };
    s.events
        .iter()
        .map(|e| match e.response {
            Response::None => 0,
            Response::Clamp => 1,
            Response::Pause => 2,
            Response::Stop => 3,
        })
        .max()
        .unwrap_or(0)
}

const RESPONSES: [Option<&str>; 4] = [None, Some("clamp"), Some("pause"), Some("stop")];

/// The robot file's tissue with its surface at `depth` below the fulcrum, refused unless positive.
fn tissue_at(ws: &Workstation, depth: f64) -> PyResult<fulcrum_plant::tissue::TissueDescription> {
    if !(depth.is_finite() && depth > 0.0) {
        return Err(PyValueError::new_err(format!("tissue_depth = {depth}: a depth below the fulcrum (m), positive")));
    }
    Ok(fulcrum_sim::campaign::tissue_at_depth(ws, depth))
}

fn station_with(robot: &Robot, seed: u64, safety: bool, tissue_depth: Option<f64>) -> PyResult<Station> {
    Ok(if safety {
        let mut sw = SafeWorkstation::new(robot.clone(), None).map_err(err)?;
        sw.tissue = tissue_depth.map(|d| tissue_at(&sw.ws, d)).transpose()?;
        let s = sw.initial_state(seed, None);
        Station::Safe(Box::new(sw), Box::new(s))
    } else {
        if tissue_depth.is_some() {
            return Err(PyValueError::new_err(
                "tissue_depth: the tissue's contact runs in the safety system's plant stage; it needs safety=True",
            ));
        }
        let ws = Workstation::new(robot.clone()).map_err(err)?;
        let s = ws.initial_state(seed);
        Station::Plain(Box::new(ws), Box::new(s))
    })
}

/// The workstation with (by default) its safety system, or as the paper built it.
enum Station {
    Safe(Box<SafeWorkstation>, Box<SafeState>),
    Plain(Box<Workstation>, Box<WorkstationState>),
}

impl Station {
    fn ws(&self) -> &Workstation {
        match self {
            Self::Safe(sw, _) => &sw.ws,
            Self::Plain(ws, _) => ws,
        }
    }

    fn state(&self) -> &WorkstationState {
        match self {
            Self::Safe(_, s) => &s.ws,
            Self::Plain(_, s) => s,
        }
    }

    fn parts(&mut self) -> (&Workstation, &mut WorkstationState) {
        match self {
            Self::Safe(sw, s) => (&sw.ws, &mut s.ws),
            Self::Plain(ws, s) => (ws, s),
        }
    }

    fn cycle(&mut self, input: &OperatorInput, events: &mut Vec<TimedEvent>) {
        match self {
            Self::Safe(sw, s) => sw.cycle(s, input, events),
            Self::Plain(ws, s) => ws.cycle(s, input, events),
        }
    }

    /// The tissue's force on the tip at the last plant step (N): 0 without the safety system,
    /// whose plant stage computes the contact.
    fn contact_force(&self) -> f64 {
        match self {
            Self::Safe(_, s) => s.contact_force,
            Self::Plain(..) => 0.0,
        }
    }

    fn reset(&mut self, seed: u64) {
        match self {
            Self::Safe(sw, s) => **s = sw.initial_state(seed, None),
            Self::Plain(ws, s) => **s = ws.initial_state(seed),
        }
    }
}

/// The workstation, one servo cycle at a time: the console's operator input in, the CRTK reads and
/// commands of the slave out (the names of the dVRK's Python client).
#[pyclass(name = "Workstation", module = "fulcrum")]
pub struct PyWorkstation {
    robot: Robot,
    station: Station,
    seed: u64,
    safety: bool,
    events: Vec<TimedEvent>,
}

fn array7(v: &[f64; 7]) -> Array1<f64> {
    Array1::from_iter(v.iter().copied())
}

#[pymethods]
impl PyWorkstation {
    /// `Workstation(robot=None, seed=1, safety=True, tissue_depth=None)`: powered off (DISABLED)
    /// at its initial state; `tissue_depth` (m) places the robot file's tissue with its surface at
    /// that depth below the fulcrum (F z).
    #[new]
    #[pyo3(signature = (robot=None, seed=1, safety=true, tissue_depth=None))]
    fn new(robot: Option<&PyRobot>, seed: u64, safety: bool, tissue_depth: Option<f64>) -> PyResult<Self> {
        let robot = robot.map_or_else(Robot::berkeley_ucsf_1999, |r| r.robot.clone());
        let station = station_with(&robot, seed, safety, tissue_depth)?;
        Ok(Self { robot, station, seed, safety, events: Vec::new() })
    }

    /// Back to the initial state (DISABLED), with a new seed of the sensor noise if given.
    #[pyo3(signature = (seed=None))]
    fn reset(&mut self, seed: Option<u64>) {
        if let Some(s) = seed {
            self.seed = s;
        }
        self.station.reset(self.seed);
        self.events.clear();
    }

    /// The seed of the sensor noise.
    #[getter]
    fn seed(&self) -> u64 {
        self.seed
    }

    /// Whether the safety system runs.
    #[getter]
    fn safety(&self) -> bool {
        self.safety
    }

    /// Servo period (s).
    #[getter]
    fn dt(&self) -> f64 {
        self.station.ws().dt
    }

    /// Simulated time (s).
    #[getter]
    fn time(&self) -> f64 {
        self.station.ws().time(self.station.state())
    }

    /// Servo cycles done.
    #[getter]
    fn cycle(&self) -> u64 {
        self.station.state().cycle
    }

    /// `n` servo cycles with the operator's hand held at `hand_pose` (`(4, 4)` handle pose in the
    /// master's base frame; `None`: the handle's rest pose), the grip (0 open to 1 closed) and the
    /// clutch (`engage`); with `mark_goal`, the supervisory mode's mark button pressed at the
    /// first of them and released after it. The GIL is released while they run.
    #[pyo3(signature = (hand_pose=None, grip=0.0, engage=false, n=1, mark_goal=false))]
    fn step(
        &mut self,
        py: Python<'_>,
        hand_pose: Option<PyReadonlyArray2<'_, f64>>,
        grip: f64,
        engage: bool,
        n: u64,
        mark_goal: bool,
    ) -> PyResult<()> {
        let mut input = resting_hand(self.station.ws());
        if let Some(h) = hand_pose {
            input.hand.pose = se3(h.as_array(), "hand_pose").map_err(PyValueError::new_err)?;
        }
        input.grip = grip;
        input.engage = engage;
        let (station, events) = (&mut self.station, &mut self.events);
        py.detach(|| {
            for k in 0..n {
                input.mark_goal = mark_goal && k == 0;
                station.cycle(&input, events);
            }
        });
        Ok(())
    }

    /// CRTK `servo_cv` (linear part): moves the slave's pose setpoint at `velocity` (m/s, in F) for
    /// `n` cycles, each through the slave's IK and `servo_jp`, the hand at rest. Stops at the
    /// first refusal (an unreachable pose, a joint limit, a state that takes no `servo_jp`) and
    /// returns `(cycles moved, refusal or None)`; the cycle of the refusal still runs, holding,
    /// and with `hold` the rest of the `n` cycles too.
    #[pyo3(signature = (velocity, n=1, hold=false))]
    fn servo_cv(
        &mut self,
        py: Python<'_>,
        velocity: PyReadonlyArray1<'_, f64>,
        n: u64,
        hold: bool,
    ) -> (u64, Option<String>) {
        let v = velocity.as_array();
        let v = Vector3::new(v[0], v[1], v[2]);
        let (station, events, robot) = (&mut self.station, &mut self.events, &self.robot);
        py.detach(|| servo_cv_cycles(robot, station, events, &v, n, hold))
    }

    /// CRTK `measured_js`: the compensated sensor readings `l0 l1 l2 theta0 theta1 theta2
    /// gripper` (m, rad).
    fn measured_js<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        array7(&self.station.state().slave.measured).into_pyarray(py)
    }

    /// CRTK `setpoint_js`: the servos' setpoints, in the order of `measured_js`.
    fn setpoint_js<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        array7(&self.station.state().slave.setpoint).into_pyarray(py)
    }

    /// The plant's true joints at the last sensor reading (the simulation's ground truth).
    fn actual_js<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        array7(&self.station.state().slave.actual).into_pyarray(py)
    }

    /// CRTK `measured_cp`: the slave's tool frame `g_ft` by FK of `measured_js`, `(4, 4)`.
    fn measured_cp<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        rows_of(&self.station.state().slave.measured_cp).into_pyarray(py)
    }

    /// CRTK `setpoint_cp`: the slave's pose setpoint, `(4, 4)`.
    fn setpoint_cp<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        rows_of(&self.station.state().slave.setpoint_cp).into_pyarray(py)
    }

    /// The gripper tip's position in F (m) by FK of `measured_js`, `(3,)`.
    fn measured_tip<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let t = self.robot.slave.tip(&self.station.state().slave.measured_cp);
        Array1::from_iter(t.iter().copied()).into_pyarray(py)
    }

    /// The tissue's force on the tool's tip at the last plant step (N): 0 without a tissue.
    fn contact_force(&self) -> f64 {
        self.station.contact_force()
    }

    /// The local force limiter's bound on the tissue force (N, `control.force_limit.tissue_bound`).
    #[getter]
    fn tissue_bound(&self) -> f64 {
        self.station.ws().control.force_limit.tissue_bound
    }

    /// The master's handle pose by FK of its encoders (the master's `measured_cp`), `(4, 4)`.
    fn master_measured_cp<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        rows_of(&self.station.state().master.master_cp).into_pyarray(py)
    }

    /// The master's joint positions (rad, m), `(6,)`.
    fn master_measured_js<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        Array1::from_iter(self.station.state().master.device.q.iter().copied()).into_pyarray(py)
    }

    /// The handle's rest pose (the master's zero configuration), `(4, 4)`.
    fn handle_home<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        rows_of(&self.station.ws().handle_home).into_pyarray(py)
    }

    /// CRTK `servo_jp`: a joint setpoint `l0 l1 l2 theta0 theta1 theta2 gripper`, accepted only
    /// when ENABLED, homed and not teleoperated, and within the joint and passive limits; a
    /// refusal raises `FulcrumError` naming the joint.
    fn servo_jp(&mut self, q: PyReadonlyArray1<'_, f64>) -> PyResult<()> {
        let q = q.as_array();
        let sp: [f64; 7] = std::array::from_fn(|k| q[k]);
        let (ws, s) = self.station.parts();
        ws.servo_jp(s, &sp).map_err(err)
    }

    /// CRTK `servo_cp`: a pose setpoint `g_ft` `(4, 4)`, by the slave's IK next to the current
    /// setpoint, then `servo_jp` (the gripper kept); `setpoint_cp` is then `g_ft`.
    fn servo_cp(&mut self, g: PyReadonlyArray2<'_, f64>) -> PyResult<()> {
        let pose = se3(g.as_array(), "g_ft").map_err(PyValueError::new_err)?;
        let (ws, s) = self.station.parts();
        let sp = s.slave.setpoint;
        let j = SlaveJoints::from_array(std::array::from_fn(|k| sp[k]));
        let sol = self.robot.slave.ik(&pose, Some(&j)).map_err(err)?;
        ws.servo_jp_solved(s, &sol, sp[6], &pose).map_err(err)
    }

    /// CRTK operating state: "DISABLED", "ENABLED", "PAUSED" or "FAULT".
    fn operating_state(&self) -> String {
        self.station.state().slave.machine.state.crtk().to_string()
    }

    /// CRTK `is_homed`.
    fn is_homed(&self) -> bool {
        self.station.state().slave.machine.is_homed
    }

    /// CRTK `is_busy`.
    fn is_busy(&self) -> bool {
        self.station.state().slave.machine.is_busy
    }

    /// Whether teleoperation is engaged.
    fn teleop_engaged(&self) -> bool {
        self.station.state().slave.machine.teleop_engaged
    }

    /// The operator presses a console button (`enable`, `disable`, `pause`, `resume`, `home`,
    /// `unhome`): the master side sends it over the link; it takes effect in the coming cycles.
    fn request(&mut self, command: &str) -> PyResult<()> {
        use fulcrum_link::StateCommand as C;
        let c = match command {
            "enable" => C::Enable,
            "disable" => C::Disable,
            "pause" => C::Pause,
            "resume" => C::Resume,
            "home" => C::Home,
            "unhome" => C::Unhome,
            other => {
                return Err(PyValueError::new_err(format!(
                    "command {other:?}: one of enable, disable, pause, resume, home, unhome"
                )));
            }
        };
        let (ws, s) = self.station.parts();
        ws.request(s, c);
        Ok(())
    }

    /// The workstation's events since the last reset, as JSON text (a list of objects with
    /// `time_s`, `cycle`, `event` and the event's fields).
    fn events_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.events).map_err(err)
    }

    /// The safety system's events since the last reset, as JSON text (empty without it).
    fn safety_events_json(&self) -> PyResult<String> {
        match &self.station {
            Station::Safe(_, s) => serde_json::to_string(&s.events).map_err(err),
            Station::Plain(..) => Ok("[]".into()),
        }
    }

    /// The strongest response the safety system has taken since the last reset: "stop" (power
    /// cut, FAULT), "pause", "clamp", or `None`.
    fn safety_response(&self) -> Option<&'static str> {
        RESPONSES[worst_response(&self.station)]
    }

    /// Runs a scenario from the initial state, as `fulcrum sim` does (the workstation's robot,
    /// seed and safety system): the summary as JSON text, the document of `fulcrum sim --json`.
    /// `log` writes the run's MCAP log there; `architecture` is the force feedback's, in place of
    /// the robot file's (`fulcrum sim --architecture`). The state is the run's final state
    /// afterwards.
    #[pyo3(signature = (scenario="suturing", duration=None, log=None, architecture=None))]
    fn run_json(
        &mut self,
        py: Python<'_>,
        scenario: &str,
        duration: Option<f64>,
        log: Option<PathBuf>,
        architecture: Option<&str>,
    ) -> PyResult<String> {
        let sc =
            Scenario::resolve(scenario, fulcrum_sim::jigsaws::Hand::Right, None, &self.robot.master).map_err(err)?;
        let opts = RunOptions { duration, seed: self.seed };
        let architecture = architecture_named(architecture)?;
        let session = SessionOptions { safety: self.safety, architecture, ..Default::default() };
        let robot = &self.robot;
        let out = py.detach(|| match &log {
            None => fulcrum_sim::run::simulate(robot, &sc, &opts, &session, &mut NoRecord, |_, _| {}),
            Some(path) => {
                let file = std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
                let meta = fulcrum_sim::record::sim_metadata(robot, &sc, opts.seed);
                let mut rec = McapRecorder::new(std::io::BufWriter::new(file), &meta).map_err(|e| e.to_string())?;
                let out = fulcrum_sim::run::simulate(robot, &sc, &opts, &session, &mut rec, |_, _| {})?;
                rec.finish().map_err(|e| e.to_string())?;
                Ok(out)
            }
        });
        let out = out.map_err(err)?;
        let json = serde_json::to_string(&out.summary).map_err(err)?;
        // The run's final state becomes the workstation's (the safety system's own state is not
        // kept by a run: it restarts from its initial state around the final workstation state).
        match &mut self.station {
            Station::Safe(sw, s) => {
                **s = sw.initial_state(self.seed, None);
                s.ws = out.state;
            }
            Station::Plain(_, s) => **s = out.state,
        }
        self.events.clear();
        Ok(json)
    }
}

/// Many workstations stepped together, over every core, in one call: the core of the vector
/// environments. Each has its own state and seed; all share the robot.
#[pyclass(name = "Workstations", module = "fulcrum")]
pub struct PyWorkstations {
    robot: Robot,
    stations: Vec<(Station, Vec<TimedEvent>)>,
    threads: usize,
}

impl PyWorkstations {
    /// Runs `f` on every station (with its index), the stations split over the threads.
    fn each<T: Send>(&mut self, f: impl Fn(usize, &mut Station, &mut Vec<TimedEvent>) -> T + Sync) -> Vec<T> {
        let chunk = self.stations.len().div_ceil(self.threads).max(1);
        let f = &f;
        std::thread::scope(|scope| {
            let handles: Vec<_> = self
                .stations
                .chunks_mut(chunk)
                .enumerate()
                .map(|(c, part)| {
                    scope.spawn(move || {
                        part.iter_mut().enumerate().map(|(i, (st, ev))| f(c * chunk + i, st, ev)).collect::<Vec<T>>()
                    })
                })
                .collect();
            handles.into_iter().flat_map(|h| h.join().expect("a workstation's thread panicked")).collect()
        })
    }
}

#[pymethods]
impl PyWorkstations {
    /// `Workstations(n, robot=None, seed=0, safety=True, threads=None, tissue_depth=None)`: `n`
    /// workstations, the `i`-th seeded `seed + i`, stepped over `threads` threads (default: every
    /// core); `tissue_depth` places the robot file's tissue as in `Workstation`.
    #[new]
    #[pyo3(signature = (n, robot=None, seed=0, safety=true, threads=None, tissue_depth=None))]
    fn new(
        n: usize,
        robot: Option<&PyRobot>,
        seed: u64,
        safety: bool,
        threads: Option<usize>,
        tissue_depth: Option<f64>,
    ) -> PyResult<Self> {
        if n == 0 {
            return Err(PyValueError::new_err("n = 0: at least one workstation"));
        }
        let robot = robot.map_or_else(Robot::berkeley_ucsf_1999, |r| r.robot.clone());
        let first = station_with(&robot, seed, safety, tissue_depth)?;
        let mut stations = Vec::with_capacity(n);
        for i in 1..n as u64 {
            let mut st = match &first {
                Station::Safe(sw, _) => Station::Safe(sw.clone(), Box::new(sw.initial_state(seed, None))),
                Station::Plain(ws, _) => Station::Plain(ws.clone(), Box::new(ws.initial_state(seed))),
            };
            st.reset(seed.wrapping_add(i));
            stations.push((st, Vec::new()));
        }
        stations.insert(0, (first, Vec::new()));
        let threads =
            threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).clamp(1, n);
        Ok(Self { robot, stations, threads })
    }

    fn __len__(&self) -> usize {
        self.stations.len()
    }

    /// Resets the workstations `indices` with `seeds`, then powers and homes them (at most
    /// `max_cycles` each): whether each homed.
    fn reset_and_home(
        &mut self,
        py: Python<'_>,
        indices: Vec<usize>,
        seeds: Vec<u64>,
        max_cycles: u64,
    ) -> PyResult<Vec<bool>> {
        let n = self.stations.len();
        if indices.len() != seeds.len() {
            return Err(PyValueError::new_err(format!(
                "{} indices and {} seeds: one seed per index",
                indices.len(),
                seeds.len()
            )));
        }
        let mut seed_of = vec![None; n];
        for (i, s) in indices.iter().zip(&seeds) {
            if *i >= n {
                return Err(PyValueError::new_err(format!("index {i}: there are {n} workstations")));
            }
            seed_of[*i] = Some(*s);
        }
        let homed = py.detach(|| {
            self.each(|i, st, ev| {
                seed_of[i].map(|seed| {
                    st.reset(seed);
                    ev.clear();
                    enable_and_home(st, ev, max_cycles)
                })
            })
        });
        Ok(indices.iter().map(|&i| homed[i].unwrap_or(false)).collect())
    }

    /// `servo_cv` on every workstation, `velocities` `(N, 3)` (m/s in F) for `n` cycles each, a
    /// refused one holding the rest of its `n` cycles (so that all keep one clock): `(cycles
    /// moved (N,), refusal or None per workstation)`.
    fn servo_cv<'py>(
        &mut self,
        py: Python<'py>,
        velocities: PyReadonlyArray2<'py, f64>,
        n: u64,
    ) -> PyResult<(Bound<'py, PyArray1<u64>>, Refusals)> {
        let v = velocities.as_array().to_owned();
        if v.shape() != [self.stations.len(), 3] {
            return Err(PyValueError::new_err(format!(
                "velocities: shape {:?}, expected ({}, 3)",
                v.shape(),
                self.stations.len()
            )));
        }
        let robot = self.robot.clone();
        let out = py.detach(|| {
            self.each(|i, st, ev| {
                servo_cv_cycles(&robot, st, ev, &Vector3::new(v[[i, 0]], v[[i, 1]], v[[i, 2]]), n, true)
            })
        });
        let done: Vec<u64> = out.iter().map(|(d, _)| *d).collect();
        Ok((done.into_pyarray(py), out.into_iter().map(|(_, r)| r).collect()))
    }

    /// Every workstation's `measured_js`, `(N, 7)`.
    fn measured_js<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let n = self.stations.len();
        Array2::from_shape_fn((n, 7), |(i, k)| self.stations[i].0.state().slave.measured[k]).into_pyarray(py)
    }

    /// Every workstation's gripper tip by FK of its measurements, `(N, 3)`.
    fn measured_tip<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let tips: Vec<Vector3<f64>> =
            self.stations.iter().map(|(st, _)| self.robot.slave.tip(&st.state().slave.measured_cp)).collect();
        Array2::from_shape_fn((tips.len(), 3), |(i, k)| tips[i][k]).into_pyarray(py)
    }

    /// Every workstation's tissue force on the tip at its last plant step (N), `(N,)`.
    fn contact_force<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let f: Vec<f64> = self.stations.iter().map(|(st, _)| st.contact_force()).collect();
        f.into_pyarray(py)
    }

    /// Every workstation's strongest safety response since its reset ("clamp", "pause", "stop" or
    /// None).
    fn safety_response(&self) -> Vec<Option<&'static str>> {
        self.stations.iter().map(|(st, _)| RESPONSES[worst_response(st)]).collect()
    }

    /// Servo period (s).
    #[getter]
    fn dt(&self) -> f64 {
        self.stations[0].0.ws().dt
    }

    /// The force limiter's bound on the tissue force (N, `control.force_limit.tissue_bound`).
    #[getter]
    fn tissue_bound(&self) -> f64 {
        self.stations[0].0.ws().control.force_limit.tissue_bound
    }

    /// The threads the workstations are stepped on.
    #[getter]
    fn threads(&self) -> usize {
        self.threads
    }
}

/// Every topic of a log `fulcrum sim` (or `fulcrum slave`) wrote: `{topic: {"log_time": (N,),
/// field: array or list}}`, fields by dotted name; numbers as float arrays (`(N,)` or `(N, k)`),
/// booleans as bool arrays, text as lists, anything else as lists of JSON text (the Python layer
/// parses them).
#[pyfunction]
fn read_log<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let (topics, note) = py
        .detach(|| {
            let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
            let topics = fulcrum_sim::record::read_topics(&bytes).map_err(|e| format!("{}: {e}", path.display()))?;
            Ok::<_, String>((topics, fulcrum_sim::record::incomplete_note(&bytes)))
        })
        .map_err(err)?;
    if let Some(note) = note {
        // A killed run's log: read up to its last complete chunk, and said so.
        let message = std::ffi::CString::new(format!("{}: {note}", path.display())).map_err(err)?;
        PyErr::warn(py, &py.get_type::<pyo3::exceptions::PyUserWarning>(), &message, 1)?;
    }
    let out = PyDict::new(py);
    for (name, topic) in topics {
        let t = PyDict::new(py);
        let n = topic.log_time.len();
        t.set_item("log_time", topic.log_time.into_pyarray(py))?;
        for (key, col) in topic.fields {
            match col {
                Column::Numbers { width: 0, values } => t.set_item(key, values.into_pyarray(py))?,
                Column::Numbers { width, values } => {
                    t.set_item(key, Array2::from_shape_vec((n, width), values).map_err(err)?.into_pyarray(py))?
                }
                Column::Bools(v) => t.set_item(key, v.into_pyarray(py))?,
                Column::Text(v) => t.set_item(key, v)?,
                Column::Json(v) => t.set_item(key, ("json", v))?,
            }
        }
        out.set_item(name, t)?;
    }
    Ok(out)
}

/// A sweep file run as `fulcrum [--robot R] sweep FILE --json` runs it (`fulcrum_sim::sweep`), on
/// `jobs` threads (every core by default), the GIL released: the document as JSON text. A bad key
/// or value in the file raises `ValueError` naming it, before any run.
#[pyfunction]
#[pyo3(signature = (path, robot=None, jobs=None))]
fn sweep_file_json(py: Python<'_>, path: PathBuf, robot: Option<PathBuf>, jobs: Option<usize>) -> PyResult<String> {
    use fulcrum_sim::sweep::{Sweep, SweepError};
    py.detach(|| {
        let sweep = Sweep::from_file(&path, robot.as_deref()).map_err(|e| match e {
            SweepError::Run { .. } => err(e),
            _ => PyValueError::new_err(e.to_string()),
        })?;
        let rows =
            fulcrum_sim::on_threads(jobs, || sweep.run(|_, _| {})).map_err(PyValueError::new_err)?.map_err(err)?;
        serde_json::to_string(&fulcrum_sim::sweep::json(&sweep, &rows)).map_err(err)
    })
}

/// Force feedback's architecture by its name (`fulcrum sim --architecture`'s), `ValueError`
/// naming the architectures for another.
fn architecture_named(name: Option<&str>) -> PyResult<Option<fulcrum_control::force_feedback::Architecture>> {
    use fulcrum_control::force_feedback::Architecture;
    name.map(|a| {
        Architecture::from_name(a).ok_or_else(|| {
            let names: Vec<&str> = Architecture::ALL.iter().map(|(n, _)| *n).collect();
            PyValueError::new_err(format!("architecture `{a}`: the architectures are {}", names.join(", ")))
        })
    })
    .transpose()
}

/// A setup of several arms run as `fulcrum sim --setup SETUP --scenario SCENARIO --json` runs it
/// (`fulcrum_sim::bimanual`), the GIL released: the document as JSON text. `setup` is a built-in
/// setup's name or a setup file; `log` writes the run's MCAP log, each arm's topics under its name.
#[pyfunction]
#[pyo3(signature = (setup="bimanual", scenario="bimanual-suturing", duration=None, seed=1, log=None, architecture=None))]
fn run_setup_json(
    py: Python<'_>,
    setup: &str,
    scenario: &str,
    duration: Option<f64>,
    seed: u64,
    log: Option<PathBuf>,
    architecture: Option<&str>,
) -> PyResult<String> {
    use fulcrum_sim::bimanual;
    let st = fulcrum_sim::setup::Setup::resolve(setup)
        .map_err(|e| PyValueError::new_err(format!("setup `{setup}`: {e}")))?;
    let architecture = architecture_named(architecture)?;
    let opts = RunOptions { duration, seed };
    let session = SessionOptions { architecture, ..Default::default() };
    let (b, scenarios) = bimanual::prepare(st, scenario, &opts, &session).map_err(PyValueError::new_err)?;
    let out = py.detach(|| match &log {
        None => bimanual::run(&b, &scenarios, &opts, &mut NoRecord, |_, _| {}).map_err(|e| e.to_string()),
        Some(path) => {
            let file = std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
            bimanual::run_logged(&b, &scenarios, &opts, std::io::BufWriter::new(file), |_, _| {})
                .map_err(|e| e.to_string())
        }
    });
    serde_json::to_string(&out.map_err(err)?.summary).map_err(err)
}

/// The names of the built-in scenarios.
#[pyfunction]
fn scenarios() -> Vec<&'static str> {
    fulcrum_sim::scenario::BUILT_IN.iter().map(|(name, _)| *name).collect()
}

#[pymodule]
fn _fulcrum(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyRobot>()?;
    m.add_class::<PyWorkstation>()?;
    m.add_class::<PyWorkstations>()?;
    m.add_function(wrap_pyfunction!(read_log, m)?)?;
    m.add_function(wrap_pyfunction!(scenarios, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_file_json, m)?)?;
    m.add_function(wrap_pyfunction!(run_setup_json, m)?)?;
    m.add("FulcrumError", m.py().get_type::<FulcrumError>())?;
    m.add("SLAVE_JOINTS", SLAVE_JOINT_NAMES.to_vec())?;
    m.add("SERVO_JOINTS", fulcrum_control::SERVO_JOINTS.to_vec())?;
    m.add("MASTER_JOINTS", fulcrum_kinematics::master::MASTER_JOINT_NAMES.to_vec())?;
    m.add("DEFAULT_SCENARIO", fulcrum_sim::scenario::DEFAULT)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
