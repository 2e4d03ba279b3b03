//! The teleoperation mapping (Fig. 12): master forward kinematics, the alignment of the master
//! with the camera and fulcrum frame, motion scaling, the clutch, then the slave inverse
//! kinematics.
//!
//! Positions are mapped incrementally from anchors taken when teleoperation engages, so that
//! releasing the clutch, moving the master and engaging again (indexing) leaves the slave where it
//! is; orientation is mapped absolutely and must already agree within a tolerance before engaging,
//! as research consoles require. A setpoint that the slave cannot reach is clamped to the farthest
//! reachable pose on the way to it and reported, never passed on as NaN.

use fulcrum_kinematics::se3::{Se3, exp3, log3};
use fulcrum_kinematics::{KinematicsError, SlaveJoints, SlaveModel};
use nalgebra::{Matrix3, Vector3};

/// The fixed part of the mapping.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TeleopConfig {
    /// Rotation taking master-base directions to fulcrum-frame directions (the camera alignment).
    pub r_fm: Matrix3<f64>,
    /// Orientation of the tool relative to the master handle: `R_tool = r_fm R_handle r_handle_tool`.
    pub r_handle_tool: Matrix3<f64>,
    /// Slave displacement per master displacement.
    pub position_scale: f64,
    /// Largest orientation mismatch at which teleoperation may engage (rad).
    pub engage_tolerance: f64,
}

/// The changing part of the mapping.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TeleopState {
    /// Engaged, with the master and slave poses at engagement.
    pub anchors: Option<(Se3, Se3)>,
    /// The residual orientation mismatch accepted at engagement (within the tolerance), kept as
    /// an offset on the tool side so that engaging moves nothing: `R = desired(handle) offset`.
    pub orientation_offset: Matrix3<f64>,
    /// The last setpoint sent to the slave and its joints.
    pub last: Option<(Se3, SlaveJoints)>,
    /// Setpoints clamped so far.
    pub clamped: u64,
}

impl Default for TeleopState {
    fn default() -> Self {
        Self { anchors: None, orientation_offset: Matrix3::identity(), last: None, clamped: 0 }
    }
}

/// Why teleoperation did not engage.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EngageRefusal {
    /// The handle's orientation does not match the tool's.
    #[error(
        "master and slave orientations differ by {angle_deg:.1} deg (tolerance {tolerance_deg:.1} deg): align the handle first"
    )]
    NotAligned {
        /// The mismatch (deg).
        angle_deg: f64,
        /// The tolerance (deg).
        tolerance_deg: f64,
    },
    /// The slave's current pose has no inverse kinematics.
    #[error("the slave's current pose is not reachable: {0}")]
    SlaveUnreachable(KinematicsError),
}

/// One output of the mapping.
#[derive(Clone, Debug, PartialEq)]
pub struct TeleopOutput {
    /// The slave setpoint pose.
    pub g_ft: Se3,
    /// Its joints.
    pub joints: SlaveJoints,
    /// `Some` when the commanded pose was out of reach and this is the nearest reachable one.
    pub clamped: Option<KinematicsError>,
}

impl TeleopConfig {
    /// The tool orientation the master handle asks for.
    pub fn desired_orientation(&self, handle: &Se3) -> Matrix3<f64> {
        self.r_fm * handle.r * self.r_handle_tool
    }

    /// Engages teleoperation at the current master handle and slave tool poses, if they are
    /// aligned; `slave_joints` seeds the slave IK.
    pub fn engage(
        &self,
        s: &mut TeleopState,
        slave: &SlaveModel,
        handle: &Se3,
        tool: &Se3,
        slave_joints: &SlaveJoints,
    ) -> Result<(), EngageRefusal> {
        let mismatch = log3(&(tool.r.transpose() * self.desired_orientation(handle))).norm();
        if mismatch > self.engage_tolerance {
            return Err(EngageRefusal::NotAligned {
                angle_deg: mismatch.to_degrees(),
                tolerance_deg: self.engage_tolerance.to_degrees(),
            });
        }
        let ik = slave.ik(tool, Some(slave_joints)).map_err(EngageRefusal::SlaveUnreachable)?;
        s.anchors = Some((*handle, *tool));
        s.orientation_offset = self.desired_orientation(handle).transpose() * tool.r;
        s.last = Some((*tool, ik.joints));
        Ok(())
    }

    /// Releases the clutch: the slave holds its last setpoint.
    pub fn disengage(&self, s: &mut TeleopState) {
        s.anchors = None;
    }

    /// Maps the master handle pose to a slave setpoint; `None` when not engaged.
    pub fn step(&self, s: &mut TeleopState, slave: &SlaveModel, handle: &Se3) -> Option<TeleopOutput> {
        self.step_at(s, slave, handle, None)
    }

    /// The tool position the handle maps to (fulcrum frame), while engaged.
    pub fn mapped_position(&self, s: &TeleopState, handle: &Se3) -> Option<Vector3<f64>> {
        let (m0, s0) = s.anchors?;
        Some(s0.p + self.r_fm * (handle.p - m0.p) * self.position_scale)
    }

    /// [`TeleopConfig::step`], the tool's position `position` in place of the one the handle maps
    /// to when given (wave variables move the tool by the velocity their wave gives); the
    /// orientation is the handle's as ever.
    pub fn step_at(
        &self,
        s: &mut TeleopState,
        slave: &SlaveModel,
        handle: &Se3,
        position: Option<Vector3<f64>>,
    ) -> Option<TeleopOutput> {
        let p = position.or_else(|| self.mapped_position(s, handle))?;
        let target = Se3::new(self.desired_orientation(handle) * s.orientation_offset, p);
        self.servo_to(s, slave, &target)
    }

    /// The tool pose the handle maps to (fulcrum frame), while engaged: the mapped position and
    /// the handle's orientation with the offset accepted at engagement.
    pub fn mapped_pose(&self, s: &TeleopState, handle: &Se3) -> Option<Se3> {
        let p = self.mapped_position(s, handle)?;
        Some(Se3::new(self.desired_orientation(handle) * s.orientation_offset, p))
    }

    /// The setpoint for a tool pose `target` (fulcrum frame), while engaged: its joints, or the
    /// farthest reachable pose on the way to it from the last setpoint, reported as clamped.
    pub fn servo_to(&self, s: &mut TeleopState, slave: &SlaveModel, target: &Se3) -> Option<TeleopOutput> {
        s.anchors?;
        let (last_pose, last_joints) = s.last?;
        let target = *target;
        match slave.ik(&target, Some(&last_joints)) {
            Ok(ik) => {
                s.last = Some((target, ik.joints));
                Some(TeleopOutput { g_ft: target, joints: ik.joints, clamped: None })
            }
            Err(e) => {
                // The farthest reachable pose on the way from the last setpoint to the target.
                let (pose, joints) = farthest_reachable(slave, &last_pose, &last_joints, &target);
                s.last = Some((pose, joints));
                s.clamped += 1;
                Some(TeleopOutput { g_ft: pose, joints, clamped: Some(e) })
            }
        }
    }
}

/// Bisection on `t` in [0, 1] along the path from `from` (reachable) to `to`: position linear,
/// rotation along the geodesic.
fn farthest_reachable(slave: &SlaveModel, from: &Se3, from_joints: &SlaveJoints, to: &Se3) -> (Se3, SlaveJoints) {
    let w = log3(&(from.r.transpose() * to.r));
    let at = |t: f64| {
        let angle = w.norm() * t;
        let r = if w.norm() > 0.0 { from.r * exp3(&(w / w.norm()), angle) } else { from.r };
        Se3::new(r, from.p + (to.p - from.p) * t)
    };
    let (mut lo, mut hi) = (0.0, 1.0);
    let mut best = (*from, *from_joints);
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        let g = at(mid);
        match slave.ik(&g, Some(&best.1)) {
            Ok(ik) => {
                lo = mid;
                best = (g, ik.joints);
            }
            Err(_) => hi = mid,
        }
    }
    best
}
