//! The open-loop experiments of the paper on the simulated plant: the hydraulic line delay
//! (Sec. IV-A), the open-loop frequency response of each slave joint, and the millirobot's test
//! results (Table II) beside the design goals (Tables I and III).

use serde::Serialize;

use crate::analysis::{self, FrequencyPoint};
use crate::hydraulic::{BladderJointModel, SectionTransit, line_transit};
use crate::{AxisModel, Plant};

/// The hydraulic-delay experiment.
#[derive(Clone, Debug, Serialize)]
pub struct HydraulicDelay {
    /// Per section: wave speed by eq. (43), length, predicted transit.
    pub sections: Vec<SectionReport>,
    /// Sum of the section transits (ms).
    pub predicted_total_ms: f64,
    /// Apparent dead time of the roll joint's open-loop step response (pressure command to roll
    /// angle), by the tangent method: what the paper could measure (ms).
    pub measured_ms: f64,
    /// Apparent dead time of the bladder pressure's step response, tangent method (ms).
    pub bladder_ms: f64,
    /// When the bladder pressure first reaches 2 % of its final value (ms).
    pub wave_front_ms: f64,
    /// Time constant of the tube-bladder lag, two-point method on the bladder pressure (ms).
    pub lag_ms: f64,
    /// Time (s), bladder pressure and roll angle, both normalised to their final values.
    #[serde(skip)]
    pub trace: Vec<(f64, f64, f64)>,
}

/// One section in the report.
#[derive(Clone, Debug, Serialize)]
pub struct SectionReport {
    /// Name.
    pub name: String,
    /// Material.
    pub material: String,
    /// Wave speed (m/s).
    pub wave_speed_m_s: f64,
    /// Length (m).
    pub length_m: f64,
    /// Predicted delay (ms).
    pub delay_ms: f64,
}

/// Simulates a step of the roll's commanded differential pressure and measures the delays.
pub fn hydraulic_delay(plant: &Plant) -> HydraulicDelay {
    let (transits, total) = line_transit(&plant.description.hydraulic);
    let sections = transits
        .iter()
        .zip(&plant.description.hydraulic.sections)
        .map(|(t, s): (&SectionTransit, _)| SectionReport {
            name: t.name.clone(),
            material: s.material.clone(),
            wave_speed_m_s: t.wave_speed_m_s,
            length_m: t.length_m,
            delay_ms: t.delay_s * 1e3,
        })
        .collect();
    let roll = &plant.roll;
    let cmd = 0.2 * roll.d.supply_pressure;
    let n = (0.5 / roll.dt).round() as usize;
    let mut s = roll.rest(0.0);
    let (mut pb, mut pos) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for _ in 0..n {
        roll.step(&mut s, cmd, 0.0);
        pb.push(s.bladder_differential());
        pos.push(s.position);
    }
    let ms = |x: Option<f64>| x.map_or(f64::NAN, |v| v * 1e3);
    let pf = *pb.last().expect("steps");
    let xf = *pos.last().expect("steps");
    let norm: Vec<f64> = pb.iter().map(|v| v / pf).collect();
    let trace = (0..n).step_by(5).map(|k| ((k + 1) as f64 * roll.dt, pb[k] / pf, pos[k] / xf)).collect();
    HydraulicDelay {
        sections,
        predicted_total_ms: total * 1e3,
        measured_ms: ms(analysis::tangent_dead_time(&pos, roll.dt)),
        bladder_ms: ms(analysis::tangent_dead_time(&pb, roll.dt)),
        wave_front_ms: ms(analysis::crossing_time(&norm, 0.02, roll.dt)),
        lag_ms: ms(analysis::two_point_fopdt(&pb, roll.dt, cmd).map(|f| f.time_constant_s)),
        trace,
    }
}

/// The open-loop frequency response of one joint.
#[derive(Clone, Debug, Serialize)]
pub struct JointResponse {
    /// What is driven and what is measured.
    pub input_output: String,
    /// -3 dB bandwidth (Hz).
    pub bandwidth_hz: f64,
    /// Delay of a first-order-plus-dead-time fit over the pass band (ms).
    pub delay_ms: f64,
    /// Time constant of that fit (ms).
    pub time_constant_ms: f64,
    /// The measured points.
    pub points: Vec<FrequencyPoint>,
    /// For the hydraulic joints: the exact laminar theory of their lines at the same frequencies
    /// ([`crate::line_theory`]), beside which the simulated line model is judged.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub theory: Option<LineTheoryResponse>,
}

/// The exact line theory's open-loop response of a hydraulic joint.
#[derive(Clone, Debug, Serialize)]
pub struct LineTheoryResponse {
    /// -3 dB bandwidth (Hz).
    pub bandwidth_hz: f64,
    /// The largest gain difference of the simulated response from the theory up to 10 Hz (dB).
    pub worst_db_to_10_hz: f64,
    /// The largest phase difference up to 10 Hz (rad).
    pub worst_rad_to_10_hz: f64,
    /// The theory's points.
    pub points: Vec<FrequencyPoint>,
}

/// The frequency responses of all slave joints, keyed `l0 l1 l2 theta0 theta1 theta2 gripper`.
pub fn frequency_responses(plant: &Plant, quick: bool) -> Vec<(String, JointResponse)> {
    let freqs = analysis::log_space(0.5, 60.0, if quick { 12 } else { 30 });
    let (settle, measure) = if quick { (2, 2) } else { (4, 4) };
    let dt = plant.description.dt;
    let mut out = vec![];
    let axis = |name: &str, m: &AxisModel, x0: f64| {
        // Voltage to joint velocity about a moving operating point (so Coulomb friction does not
        // stick), with the joint far from its stops.
        let mut model = *m;
        model.limits = [-1e9, 1e9];
        let amp = 0.25 * m.d.motor.voltage_limit;
        let offset = 0.5 * m.d.motor.voltage_limit;
        let x = analysis::Excitation { dt, offset, amplitude: amp, settle, measure };
        let pts = analysis::frequency_response(
            &freqs,
            &x,
            || model.rest(x0),
            |s, u| {
                model.step(s, u, 0.0);
                s.velocity
            },
        );
        (name.to_string(), summarise("motor voltage -> joint velocity", pts))
    };
    for (k, name) in ["l0", "l1", "l2"].iter().enumerate() {
        out.push(axis(name, &plant.axes.linear[k], 0.45));
    }
    out.push(axis("theta0", &plant.axes.tool_roll, 0.0));
    let bladder = |name: &str, m: &BladderJointModel| {
        let amp = 0.3 * m.d.supply_pressure;
        let mid = 0.5 * (m.d.range[0] + m.d.range[1]);
        // Hold the joint at mid-range with a pressure offset, excite about it.
        let offset = m.d.stiffness * mid / (m.d.bladder_area * m.d.arm);
        let x = analysis::Excitation { dt, offset, amplitude: amp * 0.5, settle, measure };
        let pts = analysis::frequency_response(
            &freqs,
            &x,
            || m.rest(mid),
            |s, u| {
                m.step(s, u, 0.0);
                s.position
            },
        );
        let mut r = summarise("commanded bladder pressure -> joint position", pts);
        let theory = crate::line_theory::bladder_joint_points(&plant.description.hydraulic, &m.d, &freqs);
        let (db, rad) = analysis::largest_difference(&r.points, &theory, 10.0);
        r.theory = Some(LineTheoryResponse {
            bandwidth_hz: analysis::bandwidth(&theory).unwrap_or(f64::NAN),
            worst_db_to_10_hz: db,
            worst_rad_to_10_hz: rad,
            points: theory,
        });
        (name.to_string(), r)
    };
    out.push(bladder("theta1", &plant.roll));
    out.push(axis("theta2", &plant.axes.wrist_yaw, 0.0));
    out.push(bladder("gripper", &plant.gripper));
    out
}

fn summarise(io: &str, points: Vec<FrequencyPoint>) -> JointResponse {
    let bw = analysis::bandwidth(&points).unwrap_or(f64::NAN);
    let fit =
        analysis::fit_fopdt_frequency(&points, if bw.is_finite() { bw } else { points.last().map_or(1.0, |p| p.hz) });
    JointResponse {
        input_output: io.to_string(),
        bandwidth_hz: bw,
        delay_ms: fit.map_or(f64::NAN, |f| f.delay_s * 1e3),
        time_constant_ms: fit.map_or(f64::NAN, |f| f.time_constant_s * 1e3),
        points,
        theory: None,
    }
}

/// One row of the specification table.
#[derive(Clone, Debug, Serialize)]
pub struct SpecRow {
    /// Which table of the paper.
    pub table: &'static str,
    /// The parameter, as the paper words it.
    pub parameter: &'static str,
    /// The goal, as the paper states it.
    pub target: String,
    /// What the simulated robot achieves.
    pub value: f64,
    /// Unit of `value`.
    pub unit: &'static str,
    /// The paper's measured value (Table II), where it gives one.
    pub paper: Option<String>,
    /// Whether the goal is met.
    pub met: bool,
    /// How the value was obtained.
    pub how: &'static str,
}

/// Runs `model` from rest at `x0` under a held command for `seconds`; returns the final state.
fn hold_axis(m: &AxisModel, x0: f64, u: f64, seconds: f64) -> crate::AxisState {
    let mut s = m.rest(x0);
    for _ in 0..(seconds / m.dt).round() as usize {
        m.step(&mut s, u, 0.0);
    }
    s
}

fn hold_bladder(m: &BladderJointModel, x0: f64, dp: f64, seconds: f64) -> crate::hydraulic::BladderJointState {
    let mut s = m.rest(x0);
    for _ in 0..(seconds / m.dt).round() as usize {
        m.step(&mut s, dp, 0.0);
    }
    s
}

/// The specification rows for the robot's version: Tables I and II for the 1999 robot (version 1),
/// Table III and the Table I rows it does not supersede for the second version.
pub fn specs(plant: &Plant, kin: &fulcrum_kinematics::RobotDescription, roll_bandwidth_hz: f64) -> Vec<SpecRow> {
    let rows = table_i_ii(plant, kin, roll_bandwidth_hz);
    if kin.robot.version < 2 {
        return rows;
    }
    let iii = table_iii(plant, kin, &rows);
    let superseded = [
        "wrist joint to grasper",
        "torque about the grasper axis",
        "gripping force while driving the needle",
        "gripper jaw opening",
        "rotation about the grasper axis (roll)",
        "wrist flexion (yaw) torque",
        "wrist flexion (yaw) range",
    ];
    let mut out: Vec<SpecRow> =
        rows.into_iter().filter(|r| r.table == "I" && !superseded.contains(&r.parameter)).collect();
    out.extend(iii);
    out
}

/// Average speed over the middle 80 % of a recorded travel (positions `dt` apart).
fn average_speed(positions: &[f64], dt: f64) -> f64 {
    let (x0, x1) = (positions[0], *positions.last().expect("samples"));
    let at = |f: f64| positions.iter().position(|x| (x - x0).abs() >= f * (x1 - x0).abs());
    match (at(0.1), at(0.9)) {
        (Some(a), Some(b)) if b > a => 0.8 * (x1 - x0).abs() / ((b - a) as f64 * dt),
        _ => f64::NAN,
    }
}

fn trace_bladder(m: &BladderJointModel, x0: f64, dp: f64, seconds: f64) -> Vec<f64> {
    let mut s = m.rest(x0);
    (0..(seconds / m.dt).round() as usize)
        .map(|_| {
            m.step(&mut s, dp, 0.0);
            s.position
        })
        .collect()
}

/// Table III, measured on the simulated robot.
/// `i_ii` are the Table I-II measurements of the same robot, which Table III reuses.
fn table_iii(plant: &Plant, kin: &fulcrum_kinematics::RobotDescription, i_ii: &[SpecRow]) -> Vec<SpecRow> {
    let get = |name: &str| i_ii.iter().find(|r| r.parameter == name).map_or(f64::NAN, |r| r.value);
    let roll = &plant.roll;
    let grip = &plant.gripper;
    let yaw = &plant.axes.wrist_yaw;
    let dt = plant.description.dt;
    // Roll speed: from one stop to the other at full pressure.
    let xs = trace_bladder(roll, roll.d.range[0], roll.d.supply_pressure, 1.5);
    let roll_speed = average_speed(&xs, dt).to_degrees();
    // Grasper: from fully open, full closing pressure; the time to 95 % of the closing travel.
    let xs = trace_bladder(grip, grip.d.range[0], grip.d.supply_pressure, 2.0);
    let travel = grip.d.range[1] - grip.d.range[0];
    let close_s =
        xs.iter().position(|x| x - grip.d.range[0] >= 0.95 * travel).map_or(f64::INFINITY, |k| (k + 1) as f64 * dt);
    // Yaw speed: from one stop towards the other at full voltage.
    let mut ys = yaw.rest(yaw.limits[0]);
    let yx: Vec<f64> = (0..(1.0 / dt) as usize)
        .map(|_| {
            yaw.step(&mut ys, yaw.d.motor.voltage_limit, 0.0);
            ys.position
        })
        .collect();
    let yaw_speed = average_speed(&yx, dt).to_degrees();
    let jl = &kin.slave.joint_limits;
    let yaw_range = (jl.theta2[1] - jl.theta2[0]).to_degrees();
    let w2g = kin.slave.wrist_to_gripper * 1e3;
    let row = |parameter, target: &str, value: f64, unit, met: bool, how| SpecRow {
        table: "III",
        parameter,
        target: target.to_string(),
        value,
        unit,
        paper: None,
        met,
        how,
    };
    vec![
        row("wrist joint to grasper length", "50 mm max", w2g, "mm", w2g <= 50.0 + 1e-9, "robot description"),
        row(
            "gripping force",
            "40 N min",
            get("gripping force while driving the needle"),
            "N",
            get("gripping force while driving the needle") >= 40.0,
            "jaws closed on an object at mid-travel, full supply",
        ),
        row(
            "grasper opening width",
            "8 mm min",
            get("gripper jaw opening"),
            "mm",
            get("gripper jaw opening") >= 8.0 - 1e-6,
            "from stop to stop",
        ),
        row(
            "grasper speed: full close",
            "0.5 s max",
            close_s,
            "s",
            close_s <= 0.5,
            "full supply from fully open, to 95 % of the travel",
        ),
        row(
            "wrist roll torque",
            "100 N-mm min",
            get("torque about the grasper axis") * 10.0,
            "N-mm",
            get("torque about the grasper axis") * 10.0 >= 100.0 - 1e-6,
            "roll blocked, full supply pressure",
        ),
        row(
            "wrist roll range of motion",
            "270 deg min",
            get("rotation about the grasper axis (roll)"),
            "deg",
            get("rotation about the grasper axis (roll)") >= 270.0 - 1e-6,
            "full supply pressure each way",
        ),
        row(
            "wrist roll speed",
            "540 deg/s min",
            roll_speed,
            "deg/s",
            roll_speed >= 540.0,
            "stop to stop at full supply, mean over the middle 80 %",
        ),
        row(
            "wrist flexion (yaw) torque",
            "300 N-mm min",
            get("wrist flexion (yaw) torque") * 10.0,
            "N-mm",
            get("wrist flexion (yaw) torque") * 10.0 >= 300.0 - 1e-6,
            "stall against the stop",
        ),
        row("wrist flexion range of motion", "90 deg min", yaw_range, "deg", yaw_range >= 90.0, "joint limits"),
        row(
            "wrist flexion speed",
            "360 deg/s min",
            yaw_speed,
            "deg/s",
            yaw_speed >= 360.0,
            "stop to stop at full voltage, mean over the middle 80 %",
        ),
    ]
}

/// Tables I and II, row by row, measured on the simulated robot.
fn table_i_ii(plant: &Plant, kin: &fulcrum_kinematics::RobotDescription, roll_bandwidth_hz: f64) -> Vec<SpecRow> {
    let roll = &plant.roll;
    let grip = &plant.gripper;
    let yaw = &plant.axes.wrist_yaw;
    // Roll torque: the grasper held at 0 (an immovable load), full supply pressure. The variant is
    // rebuilt through the checked constructor, so it is as stable as the robot's own model.
    let h = &plant.description.hydraulic;
    let dt = plant.description.dt;
    let mut d = roll.d;
    d.inertia = 1e6;
    let blocked = BladderJointModel::new("roll (blocked)", h, d, dt).expect("an immovable load is stable");
    let s = hold_bladder(&blocked, 0.0, roll.d.supply_pressure, 1.0);
    let roll_torque = roll.bladder_force(s.bladder_pressure()) - roll.d.stiffness * s.position;
    // Roll range: full pressure each way.
    let up = hold_bladder(roll, 0.0, roll.d.supply_pressure, 1.0).position;
    let down = hold_bladder(roll, 0.0, -roll.d.supply_pressure, 1.0).position;
    let roll_range = (up - down).to_degrees();
    // Grip force on an object held at mid-travel.
    let mid = 0.5 * (grip.d.range[0] + grip.d.range[1]);
    let mut d = grip.d;
    d.range = [grip.d.range[0], mid];
    let held = BladderJointModel::new("gripper (holding)", h, d, dt).expect("same stop as the robot's");
    let s = hold_bladder(&held, mid, grip.d.supply_pressure, 2.0);
    let grip_force = grip.bladder_force(s.bladder_pressure()) - grip.d.stiffness * s.position;
    // Opening: the travel between the pressures that hold the jaws on each stop with 10 % over the
    // return spring (full supply would also measure how far the stops give; capped at the supply,
    // a weak supply shows as a short opening).
    let hold =
        |x: f64| (1.1 * grip.d.stiffness * x.abs() / (grip.d.bladder_area * grip.d.arm)).min(grip.d.supply_pressure);
    let open = hold_bladder(grip, mid, -hold(grip.d.range[0]).max(0.05 * grip.d.supply_pressure), 3.0).position;
    let closed = hold_bladder(grip, mid, hold(grip.d.range[1]), 3.0).position;
    let opening_mm = (closed - open) * 1e3;
    // Yaw torque at stall against its stop.
    let ys = hold_axis(yaw, yaw.limits[1], yaw.d.motor.voltage_limit, 2.0);
    let yaw_torque = -yaw.end_stop_force(ys.position, 0.0);
    // Knot tension: the linear joints' stall force.
    let lin = &plant.axes.linear[0];
    let ls = hold_axis(lin, lin.limits[1], lin.d.motor.voltage_limit, 1.0);
    let lin_force = -lin.end_stop_force(ls.position, 0.0);
    let jl = &kin.slave.joint_limits;
    let yaw_range = (jl.theta2[1] - jl.theta2[0]).to_degrees();
    let pronation = (jl.theta0[1] - jl.theta0[0]).to_degrees();
    let needle_lever = 0.015; // Table I: curved needle, 15 mm from grasper to needle tip
    let row = |table, parameter, target: &str, value: f64, unit, paper: Option<&str>, met: bool, how| SpecRow {
        table,
        parameter,
        target: target.to_string(),
        value,
        unit,
        paper: paper.map(str::to_string),
        met,
        how,
    };
    let dia = kin.slave.instrument_diameter * 1e3;
    let w2g = kin.slave.wrist_to_gripper * 1e3;
    vec![
        row("I", "overall diameter", "10-15 mm max", dia, "mm", None, dia <= 15.0, "robot description"),
        row("I", "wrist joint to grasper", "100 mm max", w2g, "mm", None, w2g <= 100.0 + 1e-9, "robot description"),
        row(
            "I",
            "force at the point of the needle",
            "1.5 N min",
            roll_torque / needle_lever,
            "N",
            None,
            roll_torque / needle_lever >= 1.5,
            "roll torque over the 15 mm needle",
        ),
        row(
            "I",
            "torque about the grasper axis",
            "2.2 N-cm min",
            roll_torque * 100.0,
            "N-cm",
            Some("8.8 N-cm"),
            roll_torque * 100.0 >= 2.2,
            "roll blocked, full supply pressure",
        ),
        row(
            "I",
            "gripping force while driving the needle",
            "5 N min",
            grip_force,
            "N",
            Some("15 N"),
            grip_force >= 5.0,
            "jaws closed on an object at mid-travel, full supply",
        ),
        row(
            "I",
            "knot tightening tension",
            "2.2 N min",
            lin_force,
            "N",
            None,
            lin_force >= 2.2,
            "stall force of a linear joint",
        ),
        row(
            "I",
            "gripper jaw opening",
            "2-3 mm min",
            opening_mm,
            "mm",
            Some("6 mm"),
            opening_mm >= 2.0,
            "full opening to full closing pressure",
        ),
        row(
            "I",
            "rotation about the grasper axis (roll)",
            "180-270 deg min",
            roll_range,
            "deg",
            Some("90 deg"),
            roll_range >= 180.0,
            "full supply pressure each way",
        ),
        row("I", "wrist flexion (yaw) range", "90 deg min", yaw_range, "deg", None, yaw_range >= 90.0, "joint limits"),
        row(
            "II",
            "wrist flexion (yaw) torque",
            "10-15 N-cm",
            yaw_torque * 100.0,
            "N-cm",
            Some("30 N-cm"),
            yaw_torque * 100.0 >= 10.0,
            "stall against the stop",
        ),
        row(
            "I",
            "wrist pronation (tool-arm roll)",
            "360 deg min",
            pronation,
            "deg",
            None,
            pronation >= 360.0 - 1e-9,
            "joint limits",
        ),
        row(
            "I",
            "bandwidth",
            "5 Hz min",
            roll_bandwidth_hz,
            "Hz",
            Some("~6 Hz"),
            roll_bandwidth_hz >= 5.0,
            "-3 dB of the roll's open-loop response",
        ),
    ]
}

/// One cited material's contact laws at an instrument's tip.
#[derive(Clone, Debug, Serialize)]
pub struct MaterialReport {
    /// The set's name.
    pub name: &'static str,
    /// The tissue.
    pub tissue: &'static str,
    /// Young's modulus (Pa).
    pub youngs_modulus_pa: f64,
    /// `E / (1 - nu^2)` (Pa).
    pub contact_modulus_pa: f64,
    /// Hertz stiffness of the tip as a sphere (N/m^1.5): Hunt-Crossley's `k`, `n = 3/2`.
    pub hunt_crossley_stiffness: f64,
    /// Flat-punch stiffness of the tip (N/m): Kelvin-Voigt's `k`.
    pub kelvin_voigt_stiffness: f64,
    /// Elastic force of each law 5 mm deep (N): `[hunt_crossley, kelvin_voigt]`.
    pub force_at_5mm_n: [f64; 2],
    /// How it was measured.
    pub measurement: &'static str,
    /// The citation.
    pub source: &'static str,
}

/// A needle set driven through the tissue at constant speed.
#[derive(Clone, Debug, Serialize)]
pub struct NeedleReport {
    /// The set's name.
    pub name: &'static str,
    /// The tissue and needle.
    pub tissue: &'static str,
    /// Where the capsule polynomial reaches the puncture force (mm).
    pub puncture_depth_mm: f64,
    /// The paper's puncture depth, mean and standard deviation (mm).
    pub paper_puncture_depth_mm: [f64; 2],
    /// Largest force before puncture (N).
    pub peak_force_n: f64,
    /// The force just after puncture (N): friction of the short inserted length and cutting.
    pub after_puncture_n: f64,
    /// The force at the deepest point, still advancing (N).
    pub deepest_force_n: f64,
    /// The force while withdrawing from the deepest point (N, negative pulls the needle in).
    pub withdrawing_force_n: f64,
    /// Depth (mm) and force (N) along the insertion and the withdrawal.
    pub trace: Vec<[f64; 2]>,
    /// The citation.
    pub source: &'static str,
}

/// The forces of every cited material at a tip of radius `tip_radius` (m).
pub fn material_reports(tip_radius: f64) -> Vec<MaterialReport> {
    crate::literature::MATERIALS
        .iter()
        .map(|m| {
            let (kh, kp) = (m.hertz_stiffness(tip_radius), m.punch_stiffness(tip_radius));
            MaterialReport {
                name: m.name,
                tissue: m.tissue,
                youngs_modulus_pa: m.youngs_modulus(),
                contact_modulus_pa: m.contact_modulus(),
                hunt_crossley_stiffness: kh,
                kelvin_voigt_stiffness: kp,
                force_at_5mm_n: [kh * 5e-3f64.powf(1.5), kp * 5e-3],
                measurement: m.measurement,
                source: m.source,
            }
        })
        .collect()
}

/// Drives each cited needle set in at `speed` (m/s) to `depth` (m), then out, with the robot's
/// static band; steps of 1 ms.
pub fn needle_reports(stick_speed: f64, speed: f64, depth: f64) -> Vec<NeedleReport> {
    use crate::tissue::{NeedleDescription, NeedlePhase, NeedleState};
    crate::literature::NEEDLES
        .iter()
        .map(|set| {
            let n = NeedleDescription::from_set(set, stick_speed);
            let dt = 1e-3;
            let steps = (depth / (speed * dt)).round() as usize;
            let mut s = NeedleState::outside();
            let (mut peak, mut after, mut deepest) = (0.0f64, f64::NAN, 0.0);
            let mut trace = Vec::with_capacity(2 * steps);
            for i in 1..=steps {
                let z = i as f64 * speed * dt;
                let was = s.phase;
                let f = n.force(&mut s, z, speed);
                if s.phase == NeedlePhase::Deflecting {
                    peak = peak.max(f);
                } else if was == NeedlePhase::Deflecting {
                    after = f;
                }
                deepest = f;
                trace.push([z * 1e3, f]);
            }
            let mut withdrawing = f64::NAN;
            for i in (0..steps).rev() {
                let z = i as f64 * speed * dt;
                let f = n.force(&mut s, z, -speed);
                if i == steps - 1 {
                    withdrawing = f;
                }
                trace.push([z * 1e3, f]);
            }
            NeedleReport {
                name: set.name,
                tissue: set.tissue,
                puncture_depth_mm: n.puncture_depth() * 1e3,
                paper_puncture_depth_mm: [set.puncture_depth[0] * 1e3, set.puncture_depth[1] * 1e3],
                peak_force_n: peak,
                after_puncture_n: after,
                deepest_force_n: deepest,
                withdrawing_force_n: withdrawing,
                trace,
                source: set.source,
            }
        })
        .collect()
}
