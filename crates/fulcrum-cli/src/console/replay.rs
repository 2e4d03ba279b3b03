//! A run's MCAP log played back through the console: the page's 3D view and plots follow the
//! log's time, which the page scrubs. The slave's bodies come from the forward kinematics of the
//! log's measured joints, the handle from `/master/measured_cp`, the state from
//! `/slave/operating_state`, the events from `/events` and `/safety/events`.

use std::path::Path;

use fulcrum_kinematics::SlaveJoints;
use fulcrum_kinematics::se3::Se3;
use fulcrum_link::message::TAXELS;
use fulcrum_sim::metrics::Trace;
use fulcrum_sim::record::{Column, Topic, log_arms, read_arm_tracking, read_metadata, read_topics};
use fulcrum_sim::safety::SafeWorkstation;
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use serde::Serialize;

use super::live::{Bodies, OtherArm, PLOT_WINDOW_S, StateFrame, Stats, pose};

/// Another arm of a setup's log, played beside the chosen one.
struct Other {
    name: String,
    robot: fulcrum_kinematics::Robot,
    /// Its fulcrum frame in the played arm's: `g_PF(played)^-1 g_PF(other)`.
    to_played: Se3,
    trace: Trace,
}

/// A log opened for playback.
pub struct Replay {
    /// The robot of the arm played back, where the log is a setup's (its setup names it).
    pub robot: Option<fulcrum_kinematics::Robot>,
    others: Vec<Other>,
    /// The log's file name.
    pub file: String,
    /// The scenario the log's metadata names, if any.
    pub scenario: Option<String>,
    trace: Trace,
    handle: Option<(Vec<f64>, Vec<Se3>)>,
    state_times: Vec<f64>,
    states: Vec<(String, bool, bool, bool)>,
    logs: Vec<(f64, String, bool)>,
    contact: Option<(Vec<f64>, Vec<[f64; 3]>)>,
    hand_force: Option<(Vec<f64>, Vec<[f64; 3]>)>,
    /// The supervisory mode's predicted and confirmed poses, where the log has them.
    prediction: Option<[(Vec<f64>, Vec<Se3>); 2]>,
    /// The tactile array as the log carries it (`/slave/tactile`, from the first touch on).
    tactile: Option<(Vec<f64>, Vec<[f64; TAXELS]>)>,
}

/// The joint window the page's plots show after a seek, sampled at the frame rate.
#[derive(Serialize)]
pub struct History {
    /// `history`.
    #[serde(rename = "type")]
    kind: &'static str,
    /// Times (s).
    t: Vec<f64>,
    /// Setpoints.
    setpoint: Vec<[f64; 7]>,
    /// Measured joints.
    measured: Vec<[f64; 7]>,
}

fn numbers<'a>(topic: &'a Topic, field: &str) -> Option<&'a [f64]> {
    match topic.fields.get(field) {
        Some(Column::Numbers { values, .. }) => Some(values),
        _ => None,
    }
}

fn texts<'a>(topic: &'a Topic, field: &str) -> Option<&'a [Option<String>]> {
    match topic.fields.get(field) {
        Some(Column::Text(v)) => Some(v),
        _ => None,
    }
}

fn bools<'a>(topic: &'a Topic, field: &str) -> Option<&'a [bool]> {
    match topic.fields.get(field) {
        Some(Column::Bools(v)) => Some(v),
        _ => None,
    }
}

/// A topic's three-vector field (`prefix.x`, `.y`, `.z`) over its messages.
fn vectors(topic: &Topic, prefix: &str) -> Option<(Vec<f64>, Vec<[f64; 3]>)> {
    let [x, y, z] = ["x", "y", "z"].map(|c| numbers(topic, &format!("{prefix}.{c}")));
    let (x, y, z) = (x?, y?, z?);
    Some((topic.log_time.clone(), (0..x.len()).map(|k| [x[k], y[k], z[k]]).collect()))
}

/// The index of the last sample at or before `t` (the first when `t` is before all).
/// A topic of `foxglove.PoseInFrame`s: its times and poses.
fn poses(t: &Topic) -> Option<(Vec<f64>, Vec<Se3>)> {
    let (times, p) = vectors(t, "pose.position")?;
    let q = ["w", "x", "y", "z"].map(|c| numbers(t, &format!("pose.orientation.{c}")));
    let (w, x, y, z) = (q[0]?, q[1]?, q[2]?, q[3]?);
    let poses = (0..times.len())
        .map(|k| {
            let r: Matrix3<f64> =
                UnitQuaternion::from_quaternion(Quaternion::new(w[k], x[k], y[k], z[k])).to_rotation_matrix().into();
            Se3::new(r, Vector3::from(p[k]))
        })
        .collect();
    Some((times, poses))
}

fn at(times: &[f64], t: f64) -> usize {
    times.partition_point(|&x| x <= t).saturating_sub(1)
}

impl Replay {
    /// Reads a log, of arm `arm` where it is a setup's (a one-arm log has one); an error names the
    /// file and what is missing.
    pub fn open(path: &Path, arm: &str) -> Result<Self, String> {
        let name = path.display();
        let bytes = std::fs::read(path).map_err(|e| format!("--replay {name}: {e}"))?;
        if let Some(note) = fulcrum_sim::record::incomplete_note(&bytes) {
            eprintln!("--replay {name}: {note}");
        }
        let arms = log_arms(&bytes).map_err(|e| format!("--replay {name}: {e}"))?;
        let arm = match arms.as_slice() {
            [one] if one.is_empty() => "",
            _ if arms.iter().any(|a| a == arm) => arm,
            _ => {
                return Err(format!(
                    "--replay {name}: the log holds the arms {}: choose one with --arm",
                    arms.join(", ")
                ));
            }
        };
        let prefix = if arm.is_empty() { String::new() } else { format!("/{arm}") };
        let topic = |t: &str| format!("{prefix}{t}");
        let trace = read_arm_tracking(&bytes, arm).map_err(|e| format!("--replay {name}: {e}"))?;
        let meta = read_metadata(&bytes).map_err(|e| format!("--replay {name}: {e}"))?;
        // A setup's log: the setup its metadata names places the other arms (a setup that no
        // longer resolves leaves them out).
        let setup = meta.get("setup").and_then(|s| fulcrum_sim::setup::Setup::resolve(s).ok());
        let played = setup.as_ref().and_then(|st| st.arms.iter().find(|a| a.name == arm));
        let mut others = Vec::new();
        if let (Some(st), Some(me)) = (&setup, played) {
            for other in st.arms.iter().filter(|a| a.name != arm) {
                let Ok(trace) = read_arm_tracking(&bytes, &other.name) else { continue };
                others.push(Other {
                    name: other.name.clone(),
                    robot: other.robot.clone(),
                    to_played: me.port.inverse().compose(&other.port),
                    trace,
                });
            }
        }
        let robot = played.map(|a| a.robot.clone());
        let scenario = meta.get(&format!("{arm}.scenario")).or_else(|| meta.get("scenario")).cloned();
        if trace.time.is_empty() {
            return Err(format!("--replay {name}: the log has no cycle with setpoint, measured and true joints"));
        }
        let topics = read_topics(&bytes).map_err(|e| format!("--replay {name}: {e}"))?;
        let handle = topics.get(&topic("/master/measured_cp")).and_then(poses);
        let prediction = match (topics.get(&topic("/master/predicted_cp")), topics.get(&topic("/master/confirmed_cp")))
        {
            (Some(p), Some(c)) => poses(p).zip(poses(c)).map(|(p, c)| [p, c]),
            _ => None,
        };
        let states: Vec<(f64, String, bool, bool, bool)> = topics
            .get(&topic("/slave/operating_state"))
            .and_then(|t| {
                let s = texts(t, "state")?;
                let (homed, busy, engaged) = (bools(t, "is_homed")?, bools(t, "is_busy")?, bools(t, "teleop_engaged")?);
                Some(
                    (0..s.len())
                        .map(|k| (t.log_time[k], s[k].clone().unwrap_or_default(), homed[k], busy[k], engaged[k]))
                        .collect(),
                )
            })
            .unwrap_or_default();
        let mut logs: Vec<(f64, String, bool)> = Vec::new();
        for (t, safety) in [("/events", false), ("/safety/events", true)] {
            if let Some(t) = topics.get(&topic(t))
                && let Some(m) = texts(t, "message")
            {
                logs.extend(m.iter().enumerate().map(|(k, m)| (t.log_time[k], m.clone().unwrap_or_default(), safety)));
            }
        }
        logs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let contact = topics.get(&topic("/slave/measured_cf")).and_then(|t| vectors(t, "wrench.force"));
        let hand_force = topics.get(&topic("/master/servo_cf")).and_then(|t| vectors(t, "wrench.force"));
        let tactile = topics.get(&topic("/slave/tactile")).and_then(|t| match t.fields.get("pressure") {
            Some(Column::Numbers { width, values }) if *width == TAXELS => {
                Some((t.log_time.clone(), values.chunks_exact(TAXELS).map(|c| std::array::from_fn(|k| c[k])).collect()))
            }
            _ => None,
        });
        Ok(Self {
            file: path.file_name().map_or_else(|| name.to_string(), |f| f.to_string_lossy().into_owned())
                + &if arm.is_empty() { String::new() } else { format!(" ({arm})") },
            scenario,
            robot,
            others,
            trace,
            handle,
            state_times: states.iter().map(|s| s.0).collect(),
            states: states.into_iter().map(|s| (s.1, s.2, s.3, s.4)).collect(),
            logs,
            contact,
            hand_force,
            prediction,
            tactile,
        })
    }

    /// The log's first and last cycle times (s).
    pub fn span(&self) -> [f64; 2] {
        [self.trace.time[0], self.trace.time[self.trace.time.len() - 1]]
    }

    /// The frame at time `t`; the events after `since` up to `t` go with it.
    pub fn frame(&self, sw: &SafeWorkstation, t: f64, since: f64, stats: Stats, clients: usize) -> StateFrame {
        let k = at(&self.trace.time, t);
        let (sp, m) = (self.trace.setpoint[k], self.trace.measured[k]);
        let slave = &sw.ws.robot.slave;
        let fk = |q: &[f64; 7]| {
            slave
                .fk(&SlaveJoints::from_array(std::array::from_fn(|j| q[j])), None, &sw.ws.newton)
                .map(|f| f.g_ft)
                .unwrap_or(sw.ws.home_pose)
        };
        let (tool, target) = (fk(&m), fk(&sp));
        let v3 = |x: &Vector3<f64>| [x.x, x.y, x.z];
        let handle = self.handle.as_ref().map_or(sw.ws.handle_home, |(ts, ps)| ps[at(ts, t)]);
        let sample = |s: &Option<(Vec<f64>, Vec<[f64; 3]>)>| s.as_ref().map_or([0.0; 3], |(ts, v)| v[at(ts, t)]);
        let state = self.states.get(at(&self.state_times, t));
        let crtk = match state.map(|s| s.0.as_str()) {
            Some("ENABLED") => "ENABLED",
            Some("PAUSED") => "PAUSED",
            Some("FAULT") => "FAULT",
            _ => "DISABLED",
        };
        let (homed, busy, engaged) = state.map_or((false, false, self.trace.engaged[k]), |s| (s.1, s.2, s.3));
        let lo = self.logs.partition_point(|l| l.0 <= since);
        let hi = self.logs.partition_point(|l| l.0 <= t);
        let notes = if t >= since {
            self.logs[lo..hi.max(lo)]
                .iter()
                .map(|(time, m, safety)| format!("{time:.3} s  {}{m}", if *safety { "SAFETY " } else { "" }))
                .collect()
        } else {
            Vec::new()
        };
        StateFrame {
            kind: "state",
            t,
            cycle: k as u64,
            session: 1,
            state: crtk,
            homed,
            busy,
            engaged,
            powered: crtk == "ENABLED" || crtk == "PAUSED",
            clutch: false,
            engage: engaged,
            grip: 0.0,
            scale: sw.ws.teleop.position_scale,
            setpoint: sp,
            measured: m,
            tip: v3(&slave.tip(&tool)),
            setpoint_tip: v3(&slave.tip(&target)),
            bodies: Bodies::of(slave, &tool),
            tool: pose(&tool),
            handle: pose(&handle),
            hand: pose(&handle),
            hand_force: sample(&self.hand_force),
            // Where the run predicted at this time: none before the first prediction or in a gap.
            // The array the console showed: the slave's, as logged (zero before the first touch).
            tactile: self.tactile.as_ref().map_or([0.0; TAXELS], |(ts, v)| {
                let k = at(ts, t);
                if ts[k] <= t { v[k] } else { [0.0; TAXELS] }
            }),
            prediction: self.prediction.as_ref().and_then(|[p, c]| {
                let recent = |(ts, ps): &(Vec<f64>, Vec<Se3>)| {
                    let k = at(ts, t);
                    (ts[k] <= t && t - ts[k] < 0.05).then_some(ps[k])
                };
                Some(super::live::Prediction::of(slave, &recent(p)?, &recent(c)?))
            }),
            contact_force: sample(&self.contact),
            link_rtt_ms: None,
            events: Vec::new(),
            safety: Vec::new(),
            notes,
            stop: None,
            stats,
            clients,
            playing: None,
            others: self
                .others
                .iter()
                .map(|o| {
                    let q = o.trace.measured[at(&o.trace.time, t)];
                    let j = SlaveJoints::from_array(std::array::from_fn(|k| q[k]));
                    let g = o.robot.slave.fk(&j, None, &sw.ws.newton).map_or(sw.ws.home_pose, |f| f.g_ft);
                    OtherArm { name: o.name.clone(), bodies: Bodies::of_in(&o.robot.slave, &g, &o.to_played) }
                })
                .collect(),
        }
    }

    /// The plots' window ending at `t`, sampled every `dt`.
    pub fn history(&self, t: f64, dt: f64) -> History {
        let t0 = (t - PLOT_WINDOW_S).max(self.span()[0]);
        let n = ((t - t0) / dt).floor().max(0.0) as usize;
        let times: Vec<f64> = (0..=n).map(|i| t0 + i as f64 * dt).collect();
        let ks: Vec<usize> = times.iter().map(|&x| at(&self.trace.time, x)).collect();
        History {
            kind: "history",
            setpoint: ks.iter().map(|&k| self.trace.setpoint[k]).collect(),
            measured: ks.iter().map(|&k| self.trace.measured[k]).collect(),
            t: times,
        }
    }

    /// The page's first message's replay part.
    pub fn info(&self) -> ReplayInfo {
        let [start_s, end_s] = self.span();
        ReplayInfo { file: self.file.clone(), scenario: self.scenario.clone(), start_s, end_s }
    }
}

/// What the page is told of a replay.
#[derive(Clone, Debug, Serialize)]
pub struct ReplayInfo {
    /// The log's file name.
    pub file: String,
    /// The scenario its metadata names.
    pub scenario: Option<String>,
    /// First cycle time (s).
    pub start_s: f64,
    /// Last cycle time (s).
    pub end_s: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use fulcrum_control::force_feedback::Architecture;
    use fulcrum_sim::record::McapRecorder;
    use fulcrum_sim::run::{RunOptions, simulate};

    #[test]
    fn a_supervisory_run_s_log_plays_back_with_its_prediction_and_another_without() {
        let robot = fulcrum_kinematics::Robot::berkeley_ucsf_1999();
        let sc = fulcrum_sim::Scenario::built_in("palpation").unwrap();
        let dir = std::env::temp_dir().join(format!("fulcrum-replay-prediction-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let logged = |architecture: Architecture, name: &str| {
            let path = dir.join(name);
            let file = std::fs::File::create(&path).unwrap();
            let mut rec = McapRecorder::new(std::io::BufWriter::new(file), &Default::default()).unwrap();
            let session = fulcrum_sim::delay_sweep::round_trip_session(architecture, 300.0).unwrap();
            simulate(&robot, &sc, &RunOptions { duration: Some(3.0), seed: 1 }, &session, &mut rec, |_, _| {}).unwrap();
            rec.finish().unwrap();
            Replay::open(&path, "arm1").unwrap()
        };
        let sw = SafeWorkstation::new(robot.clone(), None).unwrap();
        let stats = Stats::default();
        let r = logged(Architecture::Supervisory, "supervisory.mcap");
        let [t0, t1] = r.span();
        assert!(r.frame(&sw, t0, t0, stats, 1).prediction.is_none(), "nothing predicted before engaging");
        let p = r.frame(&sw, t1, t1, stats, 1).prediction.expect("the prediction at the end of the run");
        assert!(p.predicted_tip.iter().chain(&p.confirmed_tip).all(|x| x.is_finite()));
        let r = logged(Architecture::PositionForce, "pf.mcap");
        assert!(r.frame(&sw, r.span()[1], 0.0, stats, 1).prediction.is_none());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
