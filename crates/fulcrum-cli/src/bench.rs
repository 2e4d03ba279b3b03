//! `fulcrum bench`: nanoseconds per call and heap allocations per call of the kinematics, the
//! plant and the control cycle, and the simulation's real-time factor.
//!
//! Each figure is the median of several timed runs over a fixed set of inputs that span the
//! workspace; allocations are counted by the process's counting allocator over every timed call.

use std::hint::black_box;
use std::time::Instant;

use clap::Args;
use fulcrum_kinematics::slave::NewtonOptions;
use fulcrum_kinematics::{Robot, Se3, SlaveJoints};
use serde::Serialize;

#[derive(Args)]
pub struct BenchArgs {
    /// One JSON document on stdout.
    #[arg(long)]
    json: bool,
    /// Fewer iterations (for smoke tests; the numbers are noisier).
    #[arg(long)]
    quick: bool,
}

#[derive(Serialize)]
struct BenchReport {
    master_fk_ns: f64,
    master_fk_jacobian_ns: f64,
    slave_ik_ns: f64,
    slave_fk_warm_ns: f64,
    slave_fk_cold_ns: f64,
    slave_fk_warm_iterations: f64,
    slave_fk_cold_iterations: f64,
    plant_step_ns: f64,
    control_cycle_ns: f64,
    force_feedback_cycle_ns: f64,
    four_channel_cycle_ns: f64,
    safety_cycle_ns: f64,
    log_cycle_ns: f64,
    sim_realtime_factor_logged: f64,
    sim_realtime_factor_unlogged: f64,
    sim_realtime_factor_tissue: f64,
    tissue_contact_s: f64,
    sim_realtime_factor_one_arm: f64,
    sim_realtime_factor_two_arms: f64,
    campaign_speedup: f64,
    campaign_threads: usize,
    campaign_serial_s: f64,
    campaign_parallel_s: f64,
    allocations_per_call: f64,
    calls: u64,
}

struct Timer {
    runs: usize,
    calls: u64,
    allocations: u64,
}

impl Timer {
    /// Median ns per call of `f` over `runs` runs of `n` calls each (`f` gets the call index).
    fn time(&mut self, n: usize, mut f: impl FnMut(usize)) -> f64 {
        for i in 0..n.min(1000) {
            f(i); // warm caches and branch predictors
        }
        let mut samples = Vec::with_capacity(self.runs);
        for _ in 0..self.runs {
            let a0 = crate::alloc::allocations();
            let t0 = Instant::now();
            for i in 0..n {
                f(i);
            }
            let dt = t0.elapsed().as_nanos() as f64 / n as f64;
            self.allocations += crate::alloc::allocations() - a0;
            self.calls += n as u64;
            samples.push(dt);
        }
        samples.sort_by(f64::total_cmp);
        samples[samples.len() / 2]
    }
}

/// A closed path through the workspace at servo-rate spacing: a 60 mm Lissajous figure at
/// 120-200 mm depth with the wrist rolling and bending.
/// The bench's path: poses, their joints and their gross-stage solutions.
type BenchPath = (Vec<Se3>, Vec<SlaveJoints>, Vec<[f64; 4]>);

fn path(robot: &Robot, n: usize) -> Result<BenchPath, String> {
    let s = &robot.slave;
    let (mut poses, mut joints, mut tfs) = (Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n));
    let mut prev: Option<SlaveJoints> = None;
    for k in 0..n {
        let t = std::f64::consts::TAU * k as f64 / n as f64;
        let p = nalgebra::Vector3::new(0.03 * t.sin(), 0.03 * (2.0 * t).sin(), 0.16 + 0.04 * t.cos());
        let n_f = p.normalize();
        let theta_s = [
            (-n_f.y).atan2(n_f.z),
            n_f.x.asin(),
            0.3 * t.sin(),
            p.norm(),
            0.4 * (3.0 * t).sin(),
            0.5 * (2.0 * t).cos(),
        ];
        let g = fulcrum_kinematics::SlaveModel::serial_fk(&theta_s);
        let ik = s.ik(&g, prev.as_ref()).map_err(|e| {
            format!(
                "the bench's path (a 60 mm Lissajous figure at 120-200 mm insertion) leaves this robot's workspace at {:.1} mm depth: {e}",
                p.norm() * 1e3
            )
        })?;
        prev = Some(ik.joints);
        poses.push(g);
        joints.push(ik.joints);
        tfs.push(ik.theta_f);
    }
    Ok((poses, joints, tfs))
}

pub fn run(robot: &Robot, args: &BenchArgs) -> Result<(), String> {
    let (n, runs) = if args.quick { (2_000, 3) } else { (200_000, 7) };
    let m = &robot.master;
    let s = &robot.slave;
    let count = 4096;
    let (poses, joints, tfs) = path(robot, count)?;
    let qs: Vec<[f64; 6]> = (0..count)
        .map(|k| {
            let t = k as f64 * 0.01;
            [0.3 * t.sin(), 0.2 * t.cos(), 0.05 * (0.5 * t).sin(), t.sin(), 0.4 * t.cos(), 0.7 * t.sin()]
        })
        .collect();
    let opts = NewtonOptions::default();

    // Iteration counts, outside the timed loops.
    let warm_it: usize =
        (1..count).map(|k| s.fk(&joints[k], Some(&tfs[k - 1]), &opts).map_or(0, |f| f.iterations)).sum();
    let cold_it: usize = (0..count).map(|k| s.fk(&joints[k], None, &opts).map_or(0, |f| f.iterations)).sum();

    let mut timer = Timer { runs, calls: 0, allocations: 0 };
    let master_fk_ns = timer.time(n, |i| {
        black_box(m.fk(black_box(&qs[i % count])));
    });
    let master_fk_jacobian_ns = timer.time(n, |i| {
        black_box(m.fk_jacobian_body(black_box(&qs[i % count])));
    });
    let slave_ik_ns = timer.time(n, |i| {
        let k = i % count;
        let prev = &joints[(k + count - 1) % count];
        let _ = black_box(s.ik(black_box(&poses[k]), Some(prev)));
    });
    let slave_fk_warm_ns = timer.time(n, |i| {
        let k = i % count;
        let warm = &tfs[(k + count - 1) % count];
        let _ = black_box(s.fk(black_box(&joints[k]), Some(warm), &opts));
    });
    let slave_fk_cold_ns = timer.time(n / 4, |i| {
        let _ = black_box(s.fk(black_box(&joints[i % count]), None, &opts));
    });
    // The plant's 10 kHz step: all slave axes, both hydraulic lines, the master and the hand.
    let plant = fulcrum_plant::Plant::new(&robot.description).map_err(|e| e.to_string())?;
    let mut ps = plant.rest(&joints[0], 1);
    let hand = fulcrum_plant::master_device::HandIntent {
        pose: robot.master.fk(&[0.0; 6]),
        velocity: nalgebra::Vector3::zeros(),
        angular_velocity: nalgebra::Vector3::zeros(),
    };
    let inputs: Vec<fulcrum_plant::PlantInput> = (0..count)
        .map(|k| {
            let t = k as f64 * 1e-4;
            fulcrum_plant::PlantInput {
                voltages: [t.sin(), t.cos(), -t.sin(), 0.5, -0.5],
                roll_pressure: 1e5 * (3.0 * t).sin(),
                gripper_pressure: 1e5,
                external: [0.0; 7],
            }
        })
        .collect();
    // The plant step: the slave's plant and the master device with the hand on it.
    let mut ms = fulcrum_plant::master_device::MasterState::default();
    let plant_step_ns = timer.time(n, |i| {
        plant.step(&mut ps, black_box(&inputs[i % count]));
        plant.master.step(&mut ms, &[0.0; 6], black_box(&hand));
    });
    black_box((&ps, &ms));
    use fulcrum_control::force_feedback::Architecture;
    let control_cycle_ns = control_cycle(robot, &mut timer, n, Architecture::None)?;
    let force_feedback_cycle_ns = control_cycle(robot, &mut timer, n, Architecture::PositionForce)?;
    let four_channel_cycle_ns = control_cycle(robot, &mut timer, n, Architecture::FourChannel)?;
    let safety_cycle_ns = safety_cycle(robot, &mut timer, n, &joints)?;
    let (sim_realtime_factor_logged, sim_realtime_factor_unlogged, log_cycle_ns) = realtime_factors(robot, args.quick)?;
    let (campaign_serial_s, campaign_parallel_s) = campaign_times(robot, args.quick)?;
    let (sim_realtime_factor_tissue, tissue_contact_s) = tissue_realtime_factor(robot, args.quick)?;
    let (sim_realtime_factor_one_arm, sim_realtime_factor_two_arms) = two_arm_realtime_factors(args.quick)?;
    let report = BenchReport {
        master_fk_ns,
        master_fk_jacobian_ns,
        slave_ik_ns,
        slave_fk_warm_ns,
        slave_fk_cold_ns,
        slave_fk_warm_iterations: warm_it as f64 / (count - 1) as f64,
        slave_fk_cold_iterations: cold_it as f64 / count as f64,
        plant_step_ns,
        control_cycle_ns,
        force_feedback_cycle_ns,
        four_channel_cycle_ns,
        safety_cycle_ns,
        log_cycle_ns,
        sim_realtime_factor_logged,
        sim_realtime_factor_unlogged,
        sim_realtime_factor_tissue,
        tissue_contact_s,
        sim_realtime_factor_one_arm,
        sim_realtime_factor_two_arms,
        campaign_speedup: campaign_serial_s / campaign_parallel_s.max(1e-9),
        campaign_threads: rayon::current_num_threads(),
        campaign_serial_s,
        campaign_parallel_s,
        allocations_per_call: timer.allocations as f64 / timer.calls as f64,
        calls: timer.calls,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?);
        return Ok(());
    }
    println!("{:<34} {:>12} {:>12}", "kernel", "ns/call", "target");
    for (name, v, target) in [
        ("master FK", report.master_fk_ns, None),
        ("master FK + body Jacobian", report.master_fk_jacobian_ns, Some(150.0)),
        ("slave IK", report.slave_ik_ns, Some(1000.0)),
        ("slave FK, warm", report.slave_fk_warm_ns, Some(2000.0)),
        ("slave FK, cold", report.slave_fk_cold_ns, None),
        ("plant step (10 kHz)", report.plant_step_ns, Some(120.0)),
        ("control cycle (1 kHz)", report.control_cycle_ns, Some(800.0)),
        ("control cycle, force feedback (pf)", report.force_feedback_cycle_ns, Some(1.2 * report.control_cycle_ns)),
        ("control cycle, four channels", report.four_channel_cycle_ns, Some(1.2 * report.control_cycle_ns)),
        ("safety monitor cycle (1 kHz)", report.safety_cycle_ns, None),
        ("logging a cycle (the loop's share)", report.log_cycle_ns, Some(1500.0)),
    ] {
        let t = target.map_or("-".to_string(), |t: f64| format!("<= {t:.0}"));
        println!("{name:<34} {v:>12.1} {t:>12}");
    }
    println!("{:<34} {:>12} {:>12}", "simulation", "real-time x", "target");
    println!("{:<34} {:>12.1} {:>12}", "with the MCAP log", report.sim_realtime_factor_logged, ">= 300");
    println!("{:<34} {:>12.1} {:>12}", "without a log", report.sim_realtime_factor_unlogged, ">= 500");
    println!(
        "{:<34} {:>12.1} {:>12}",
        format!("in contact with tissue ({:.1} s)", report.tissue_contact_s),
        report.sim_realtime_factor_tissue,
        ">= 300"
    );
    println!("{:<34} {:>12.1} {:>12}", "one arm of the setup, safety on", report.sim_realtime_factor_one_arm, "-");
    println!(
        "{:<34} {:>12.1} {:>12}",
        "two arms (bimanual, a thread each)",
        report.sim_realtime_factor_two_arms,
        format!(">= {:.1}", 0.5 * report.sim_realtime_factor_one_arm)
    );
    println!(
        "{:<34} {:>12.2} {:>12}",
        format!("fault campaign, {} threads / 1", report.campaign_threads),
        report.campaign_speedup,
        ">= 1.7"
    );
    println!(
        "Newton iterations: {:.2} warm, {:.2} cold",
        report.slave_fk_warm_iterations, report.slave_fk_cold_iterations
    );
    println!("heap allocations per call: {} ({} calls timed)", report.allocations_per_call, report.calls);
    Ok(())
}

/// The control program's cycle (sensors, master FK, mapping, slave IK, slave FK, every servo)
/// while teleoperating, the master's joints moving along a path; the plant is not stepped. With
/// `architecture` other than none the master also renders the slave's force (`pf`: the tool's
/// force sensor) through its Jacobian.
fn control_cycle(
    robot: &Robot,
    timer: &mut Timer,
    n: usize,
    architecture: fulcrum_control::force_feedback::Architecture,
) -> Result<f64, String> {
    use fulcrum_sim::Workstation;
    use fulcrum_sim::experiments::{enabled_and_homed, resting_hand};
    let mut ws = Workstation::new(robot.clone()).map_err(|e| e.to_string())?;
    ws.control.force_feedback.architecture = architecture;
    let mut s = enabled_and_homed(&ws, 1);
    let mut events = Vec::with_capacity(1024);
    let mut input = resting_hand(&ws);
    input.engage = true;
    ws.cycle(&mut s, &input, &mut events);
    if !s.slave.machine.teleop_engaged {
        return Err("bench: teleoperation did not engage".into());
    }
    // A loop of the handle about its home, 20 mm across, held by the master's joints.
    let count = 1024;
    let opts = fulcrum_kinematics::master::DlsOptions::default();
    let mut q = s.master.device.q;
    let qs: Vec<[f64; 6]> = (0..count)
        .map(|k| {
            let t = std::f64::consts::TAU * k as f64 / count as f64;
            let mut g = ws.handle_home;
            g.p += nalgebra::Vector3::new(0.01 * t.sin(), 0.01 * (2.0 * t).sin(), 0.005 * t.cos());
            q = robot.master.ik_dls_nearest(&g, &q, &opts).0;
            q
        })
        .collect();
    events.clear();
    // Both sides' control programs and the link between them: the master side's forward
    // kinematics and command, the slave side's decoding, mapping, IK, FK, servos and feedback.
    let ns = timer.time(n, |i| {
        s.master.device.q = qs[i % count];
        ws.master_side(&mut s, black_box(&input));
        black_box(ws.control(&mut s, &mut events));
        ws.send_feedback(&mut s);
        events.clear();
    });
    if s.slave.teleop.clamped > 0 {
        return Err(format!("bench: {} control-cycle setpoints were clamped", s.slave.teleop.clamped));
    }
    Ok(ns)
}

/// A recorder that times another's calls on the loop's thread.
struct Timed<R> {
    inner: R,
    ns: u128,
    cycles: u64,
}

impl<R: fulcrum_sim::record::Recorder> fulcrum_sim::record::Recorder for Timed<R> {
    fn record(
        &mut self,
        ws: &fulcrum_sim::Workstation,
        s: &fulcrum_sim::workstation::WorkstationState,
        events: &[fulcrum_sim::workstation::TimedEvent],
    ) -> Result<(), fulcrum_sim::record::RecordError> {
        let t0 = Instant::now();
        let r = self.inner.record(ws, s, events);
        self.ns += t0.elapsed().as_nanos();
        self.cycles += 1;
        r
    }

    fn record_safety(
        &mut self,
        events: &[fulcrum_safety::SafetyEvent],
    ) -> Result<(), fulcrum_sim::record::RecordError> {
        let t0 = Instant::now();
        let r = self.inner.record_safety(events);
        self.ns += t0.elapsed().as_nanos();
        r
    }
}

/// Simulated seconds per wall second of the default run, logging to memory and not logging, and
/// the loop thread's time in the recorder per servo cycle of the logged run (ns: the messages'
/// encoding; the compression and the writing are on the log's own thread).
fn realtime_factors(robot: &Robot, quick: bool) -> Result<(f64, f64, f64), String> {
    use fulcrum_sim::record::{McapRecorder, NoRecord};
    use fulcrum_sim::{RunOptions, Scenario, Workstation};
    let ws = Workstation::new(robot.clone()).map_err(|e| e.to_string())?;
    let sc = Scenario::built_in(fulcrum_sim::scenario::DEFAULT).expect("the default scenario is built in");
    let opts = RunOptions { duration: Some(if quick { 1.0 } else { 10.0 }), seed: 1 };
    let rec = McapRecorder::new(std::io::Cursor::new(Vec::new()), &Default::default()).map_err(|e| e.to_string())?;
    let mut rec = Timed { inner: rec, ns: 0, cycles: 0 };
    let logged = fulcrum_sim::run(&ws, &sc, &opts, &mut rec, |_, _| {}).map_err(|e| e.to_string())?;
    let log_cycle_ns = rec.ns as f64 / rec.cycles.max(1) as f64;
    black_box(rec.inner.finish().map_err(|e| e.to_string())?);
    let unlogged = fulcrum_sim::run(&ws, &sc, &opts, &mut NoRecord, |_, _| {}).map_err(|e| e.to_string())?;
    Ok((logged.summary.realtime_factor, unlogged.summary.realtime_factor, log_cycle_ns))
}

/// The real-time factor of the default run with the safety system and a tissue plane 2 mm short
/// of the motion's deepest reach (so that its deepest parts press on it, under the force
/// limiter), unlogged; and the simulated time in contact (s), refused if there is none.
fn tissue_realtime_factor(robot: &Robot, quick: bool) -> Result<(f64, f64), String> {
    use fulcrum_sim::run::{motion_start, operator_input, power_up};
    use fulcrum_sim::safety::SafeWorkstation;
    let mut sw = SafeWorkstation::new(robot.clone(), None).map_err(|e| e.to_string())?;
    let sc = fulcrum_sim::Scenario::built_in(fulcrum_sim::scenario::DEFAULT).expect("the default scenario is built in");
    let end = motion_start(&sw.ws) + if quick { 3.0 } else { 10.0f64 }.min(sc.duration());
    // The deepest reach of the same span, without tissue.
    let deepest = fulcrum_sim::campaign::run_one(&sw, &sc, None, Some(end), 1, None).deepest;
    sw.tissue = Some(fulcrum_sim::campaign::tissue_at_depth(&sw.ws, deepest - 2e-3));
    let ws = &sw.ws;
    let mut s = sw.initial_state(1, None);
    let mut events = Vec::with_capacity(64);
    power_up(ws, &mut s.ws);
    let mut in_contact = 0u64;
    let cycles = (end / ws.dt).round() as u64;
    let t0 = Instant::now();
    for _ in 0..cycles {
        let t = ws.time(&s.ws);
        sw.cycle(&mut s, &operator_input(ws, &sc, t), &mut events);
        in_contact += u64::from(s.contact_force > 0.0);
        events.clear();
    }
    let wall = t0.elapsed().as_secs_f64();
    if in_contact == 0 {
        return Err("bench: the tissue run never touched the tissue".into());
    }
    Ok((cycles as f64 * ws.dt / wall.max(1e-9), in_contact as f64 * ws.dt))
}

/// The real-time factors of the built-in two-arm setup on the default scenario (both hands), the
/// whole run as `fulcrum sim --setup bimanual` makes it (its arms a thread each where there are
/// the cores: `fulcrum_sim::lockstep`), and of its first arm alone with its safety system on one
/// thread, the same span, unlogged: the best of three runs each, alternated, against the
/// machine's noise. Quick: the first second.
fn two_arm_realtime_factors(quick: bool) -> Result<(f64, f64), String> {
    use fulcrum_sim::bimanual::{self, Bimanual};
    use fulcrum_sim::record::NoRecord;
    let setup = fulcrum_sim::setup::Setup::resolve("bimanual").map_err(|e| e.to_string())?;
    let b = Bimanual::new(setup, &Default::default()).map_err(|e| e.to_string())?;
    let sc = fulcrum_sim::Scenario::built_in(fulcrum_sim::scenario::DEFAULT).expect("the default scenario is built in");
    let scenarios = [sc.clone(), sc.clone()];
    let opts = fulcrum_sim::RunOptions { duration: quick.then_some(1.0), seed: 1 };
    let (mut one, mut two) = (0.0f64, 0.0f64);
    for _ in 0..3 {
        let alone = fulcrum_sim::run::run_safe(&b.arms[0], &sc, &opts, None, &mut NoRecord, |_, _| {})
            .map_err(|e| e.to_string())?;
        one = one.max(alone.summary.realtime_factor);
        let both = bimanual::run(&b, &scenarios, &opts, &mut NoRecord, |_, _| {}).map_err(|e| e.to_string())?;
        two = two.max(both.summary.realtime_factor);
    }
    Ok((one, two))
}

/// Wall time (s) of one fault campaign on one thread and on every core (rayon's global pool):
/// one fault of each class into the suturing scenario (a fault of every fourth class, quick),
/// and the fault-free run. Refused if the two disagree: the speedup is of the same work.
fn campaign_times(robot: &Robot, quick: bool) -> Result<(f64, f64), String> {
    use fulcrum_sim::safety::{FAULTS, SafeWorkstation};
    let sw = SafeWorkstation::new(robot.clone(), None).map_err(|e| e.to_string())?;
    let sc = [fulcrum_sim::Scenario::built_in(fulcrum_sim::scenario::DEFAULT).expect("built in")];
    let classes: Vec<_> = FAULTS.iter().copied().step_by(if quick { 4 } else { 1 }).collect();
    let run = |jobs| {
        let t0 = Instant::now();
        let out = fulcrum_sim::on_threads(jobs, || {
            fulcrum_sim::campaign::campaign(&sw, &sc, &[], &classes, classes.len(), 1, |_, _| {})
        });
        out.map(|summary| (summary, t0.elapsed().as_secs_f64()))
    };
    let (serial, t_serial) = run(Some(1))?;
    let (parallel, t_parallel) = run(None)?;
    // Compared as written (a NaN reading, as JSON's null, equals itself).
    if serde_json::to_value(&serial).ok() != serde_json::to_value(&parallel).ok() {
        return Err("bench: the parallel fault campaign differs from the serial one".into());
    }
    Ok((t_serial, t_parallel))
}

/// The safety monitor's cycle (its sensors' checks, its own forward kinematics of the measured
/// joints and of the setpoint) along the bench path, nothing tripping.
fn safety_cycle(robot: &Robot, timer: &mut Timer, n: usize, joints: &[SlaveJoints]) -> Result<f64, String> {
    use fulcrum_safety::monitor::{MonitorInput, MonitorState, SafetyMonitor};
    let mut d =
        fulcrum_safety::SafetyDescription::from_table(robot.description.safety.as_ref()).map_err(|e| e.to_string())?;
    // The bench path is not a physical motion (it wraps around, its samples are far apart): the
    // motion bounds are widened so that nothing trips. Every check still runs, at the same cost.
    d.velocity_max = [1e9; 7];
    d.acceleration_max = [1e12; 7];
    d.setpoint_step_max = [1e9; 7];
    d.tracking_error_max = [1e9; 7];
    d.tip_distance = [0.0, 1e9];
    d.cone_half_angle_deg = 180.0;
    d.forbidden.clear();
    let yaw_stretch = 0.5 * d.disagreement_per_amp[4];
    let m = SafetyMonitor::new(d, robot.slave.clone());
    let dt = 1e-3;
    let inputs: Vec<MonitorInput> = joints
        .iter()
        .enumerate()
        .map(|(k, j)| {
            let a = j.to_array();
            let q = [a[0], a[1], a[2], a[3], a[4], a[5], 1e-3];
            MonitorInput {
                t: k as f64 * dt,
                dt,
                primary: q,
                // The yaw's tendons stretched by the 0.5 A its motor carries.
                redundant: [q[0], q[1], q[2], q[3], f64::NAN, q[5] - yaw_stretch, f64::NAN],
                analog_volts: [2.5, 1.0],
                analog_range: [0.0, 5.0],
                currents: [0.5; 5],
                pressure_command: [1e5, 1e5],
                pressure_measured: [1e5, 1e5],
                trocar_force: 0.0,
                setpoint: q,
                controller_cycle: dt,
                force_limiter_failed: false,
                plant_failed: false,
                powered: true,
            }
        })
        .collect();
    let mut s = MonitorState::default();
    let mut events = Vec::with_capacity(64);
    let count = inputs.len();
    let mut t = 0.0;
    let ns = timer.time(n, |i| {
        let mut u = inputs[i % count];
        t += dt;
        u.t = t;
        black_box(m.step(&mut s, black_box(&u), &mut events));
    });
    if !events.is_empty() {
        return Err(format!("bench: the safety monitor tripped on the bench path: {:?}", events[0]));
    }
    Ok(ns)
}
