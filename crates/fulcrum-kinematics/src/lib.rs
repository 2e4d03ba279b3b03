//! Kinematics of the laparoscopic telesurgical workstation of Cavusoglu, Tendick, Cohn and Sastry,
//! "A Laparoscopic Telesurgical Workstation", IEEE T-RA 15(4), 1999, Sec. III.
//!
//! - [`se3`]: twists, `exp6`, `log6`, adjoint (product of exponentials, Murray-Li-Sastry).
//! - [`master`]: the master, eqs. (40)-(42): forward kinematics, Jacobians, damped least-squares IK.
//! - [`slave`]: the slave: Lemma 1 and Lemma 2 (inverse), eqs. (27)-(39) (forward, Newton), Jacobian.
//! - [`workspace`]: the reachable region of the gross stage (Fig. 9), its size and precision.
//! - [`geometry`]: distances between the robot's bodies as capsules.
//! - [`description`]: the robot description file, with strict validation.
//!
//! Models are immutable and built once ([`Robot::new`]); every algorithm is a function of the
//! model and its inputs, on the stack, with no allocation.
//!
//! ```
//! use fulcrum_kinematics::{Robot, slave::NewtonOptions};
//! let robot = Robot::berkeley_ucsf_1999();
//! let q = robot.slave.ik(&robot.slave.home_pose(), None).unwrap();
//! let fk = robot.slave.fk(&q.joints, None, &NewtonOptions::default()).unwrap();
//! assert!((fk.g_ft.p - robot.slave.home_pose().p).norm() < 1e-9);
//! ```

pub mod description;
pub mod error;
pub mod geometry;
pub mod master;
pub mod se3;
pub mod slave;
pub mod workspace;

pub use description::RobotDescription;
pub use error::KinematicsError;
pub use master::MasterModel;
pub use se3::Se3;
pub use slave::{SlaveJoints, SlaveModel};

/// The kinematic models of one robot, built from its description.
#[derive(Clone, Debug)]
pub struct Robot {
    /// The description it was built from.
    pub description: RobotDescription,
    /// The master.
    pub master: MasterModel,
    /// The slave.
    pub slave: SlaveModel,
}

impl Robot {
    /// Builds the models from a validated description.
    pub fn new(description: RobotDescription) -> Self {
        let master = MasterModel::new(&description.master);
        let slave = SlaveModel::new(&description.slave);
        Self { description, master, slave }
    }

    /// The built-in 1999 robot.
    pub fn berkeley_ucsf_1999() -> Self {
        Self::new(RobotDescription::berkeley_ucsf_1999())
    }
}

impl SlaveModel {
    /// The home pose: tool arm on the nominal axis (F z), mid insertion, wrist straight.
    pub fn home_pose(&self) -> Se3 {
        let d = 0.5 * (self.insertion[0] + self.insertion[1]);
        Se3::from_translation(nalgebra::Vector3::new(0.0, 0.0, d))
    }
}
