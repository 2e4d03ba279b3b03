//! The simulated physical plant of the laparoscopic telesurgical workstation (Cavusoglu et al.,
//! IEEE T-RA 1999, Sec. II-B and IV-A): the robot that the controllers drive.
//!
//! - [`axis`]: a DC servo motor through a transmission (lead screw, tendon reduction or direct
//!   drive) with backlash and end stops; the gross stage's linear joints, the tool-arm roll and the
//!   wrist yaw are instances of it.
//! - [`hydraulic`]: the pressure-wave speed of eq. (43), the transit of each tube section, and the
//!   lines and bladders of the roll and the gripper.
//! - [`line_theory`]: the exact laminar theory of the lines, and the fit of their friction.
//! - [`sensors`]: encoders, the analog sensors of the hydraulic joints, their calibration.
//! - [`master_device`]: the master's dynamics and the surgeon's hand.
//! - [`tissue`]: contact laws, needle insertion, a tissue block with an inclusion, the trocar.
//! - [`tactile`]: the tactile array at the jaws' tip, reading the block's pressure.
//! - [`literature`]: the cited tissue moduli and needle insertion sets the contact laws come from.
//! - [`analysis`] and [`experiments`]: bench measurements and the paper's open-loop experiments.
//! - [`description`]: the `[plant]` section of the robot description.
//!
//! Models are built once and checked for a stable integration step; states are plain values.

pub mod analysis;
pub mod axis;
pub mod description;
pub mod experiments;
pub mod hydraulic;
pub mod line_theory;
pub mod literature;
pub mod master_device;
pub mod sensors;
pub mod tactile;
pub mod tissue;

use fulcrum_kinematics::RobotDescription;

pub use axis::{AxisModel, AxisState, StepTooLarge};
pub use description::{PlantDescription, PlantDescriptionError};

/// The electromechanical axes of the slave, built from a robot description.
#[derive(Clone, Debug)]
pub struct SlaveAxes {
    /// `l0`, `l1`, `l2`.
    pub linear: [AxisModel; 3],
    /// `theta0`.
    pub tool_roll: AxisModel,
    /// `theta2`.
    pub wrist_yaw: AxisModel,
}

/// Why the plant could not be built.
#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    /// The description was refused.
    #[error(transparent)]
    Description(#[from] PlantDescriptionError),
    /// The step is too coarse for a parameter set.
    #[error(transparent)]
    Step(#[from] StepTooLarge),
    /// The step is too coarse for a hydraulic line.
    #[error(transparent)]
    LineStep(#[from] hydraulic::LineStepTooLarge),
}

/// The slave's plant: the electromechanical axes and the two hydraulic joints.
#[derive(Clone, Debug)]
pub struct Plant {
    /// The validated `[plant]` description.
    pub description: PlantDescription,
    /// `l0 l1 l2`, `theta0`, `theta2`.
    pub axes: SlaveAxes,
    /// The wrist roll `theta1`.
    pub roll: hydraulic::BladderJointModel,
    /// The gripper.
    pub gripper: hydraulic::BladderJointModel,
    /// The master device and the hand.
    pub master: master_device::MasterDevice,
}

impl Plant {
    /// Builds the plant from a robot description, refusing bad parameters and unstable steps.
    pub fn new(robot: &RobotDescription) -> Result<Self, PlantError> {
        let (axes, description) = SlaveAxes::new(robot)?;
        let roll = hydraulic::BladderJointModel::new("roll", &description.hydraulic, description.roll, description.dt)?;
        let gripper =
            hydraulic::BladderJointModel::new("gripper", &description.hydraulic, description.gripper, description.dt)?;
        let master = master_device::MasterDevice {
            kin: fulcrum_kinematics::MasterModel::new(&robot.master),
            d: description.master,
            hand: description.hand,
            dt: description.dt,
        };
        let (key, what, w) = master.stiffest_mode();
        if !(w <= axis::MAX_OMEGA_DT) {
            return Err(PlantError::Step(StepTooLarge {
                axis: "the master with the hand on it".into(),
                what,
                key: key.into(),
                dt: description.dt,
                omega_dt: w,
                max: axis::MAX_OMEGA_DT,
                suggested: description.dt * axis::MAX_OMEGA_DT / w,
            }));
        }
        Ok(Self { description, axes, roll, gripper, master })
    }
}

impl SlaveAxes {
    /// Builds the axes from a robot description; joint limits (the end stops) come from the
    /// kinematic description.
    pub fn new(robot: &RobotDescription) -> Result<(Self, PlantDescription), PlantError> {
        let p = PlantDescription::from_table(robot.plant.as_ref())?;
        let jl = &robot.slave.joint_limits;
        let lin = |joint, limits| AxisModel::new("linear_joint", joint, p.linear_joint, limits, p.dt);
        let linear = [lin("l0", jl.l0)?, lin("l1", jl.l1)?, lin("l2", jl.l2)?];
        let tool_roll = AxisModel::new("tool_roll", "theta0", p.tool_roll, jl.theta0, p.dt)?;
        let wrist_yaw = AxisModel::new("wrist_yaw", "theta2", p.wrist_yaw, jl.theta2, p.dt)?;
        Ok((Self { linear, tool_roll, wrist_yaw }, p))
    }
}

/// The state of the slave's plant: one value that can be cloned, compared and replayed. The
/// master device's state is apart ([`master_device::MasterState`], stepped by
/// [`master_device::MasterDevice::step`]): the two devices stand at the two ends of the link and
/// share nothing but what the link carries.
#[derive(Clone, Debug, PartialEq)]
pub struct PlantState {
    /// `l0 l1 l2`.
    pub linear: [AxisState; 3],
    /// `theta0`.
    pub tool_roll: AxisState,
    /// `theta2`.
    pub wrist_yaw: AxisState,
    /// `theta1`.
    pub roll: hydraulic::BladderJointState,
    /// The gripper (closing travel, m).
    pub gripper: hydraulic::BladderJointState,
    /// Noise and drift of the roll's analog sensor.
    pub roll_sensor: sensors::AnalogSensorState,
    /// Noise and drift of the gripper's analog sensor.
    pub gripper_sensor: sensors::AnalogSensorState,
}

/// The slave plant's inputs for one step.
#[derive(Clone, Copy, Debug)]
pub struct PlantInput {
    /// Amplifier voltages of `l0, l1, l2, theta0, theta2` (V).
    pub voltages: [f64; 5],
    /// Commanded differential pressure of the roll's bladders (Pa).
    pub roll_pressure: f64,
    /// Commanded differential pressure of the gripper's bladders (Pa).
    pub gripper_pressure: f64,
    /// External forces on `l0, l1, l2, theta0, theta1, theta2, gripper` (N or N m), e.g. from
    /// tissue and trocar through the Jacobian.
    pub external: [f64; 7],
}

/// What the sensors read.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantReadings {
    /// Encoder counts of `l0, l1, l2, theta0, theta2`.
    pub counts: [i64; 5],
    /// Roll sensor output (V).
    pub roll_volts: f64,
    /// Gripper sensor output (V).
    pub gripper_volts: f64,
}

impl Plant {
    /// The slave's plant at rest at the joints `j`, gripper open, sensor noise from the stream
    /// `seed`.
    pub fn rest(&self, j: &fulcrum_kinematics::SlaveJoints, seed: u64) -> PlantState {
        let s = &self.description.sensors;
        PlantState {
            linear: [self.axes.linear[0].rest(j.l0), self.axes.linear[1].rest(j.l1), self.axes.linear[2].rest(j.l2)],
            tool_roll: self.axes.tool_roll.rest(j.theta0),
            wrist_yaw: self.axes.wrist_yaw.rest(j.theta2),
            roll: self.roll.rest(j.theta1),
            gripper: self.gripper.rest(self.gripper.d.range[0]),
            roll_sensor: s.roll_sensor.state(seed),
            gripper_sensor: s.gripper_sensor.state(seed.wrapping_add(1)),
        }
    }

    /// One fixed step of every part of the slave's plant.
    #[inline]
    pub fn step(&self, s: &mut PlantState, u: &PlantInput) {
        for k in 0..3 {
            self.axes.linear[k].step(&mut s.linear[k], u.voltages[k], u.external[k]);
        }
        self.axes.tool_roll.step(&mut s.tool_roll, u.voltages[3], u.external[3]);
        self.roll.step(&mut s.roll, u.roll_pressure, u.external[4]);
        self.axes.wrist_yaw.step(&mut s.wrist_yaw, u.voltages[4], u.external[5]);
        self.gripper.step(&mut s.gripper, u.gripper_pressure, u.external[6]);
    }

    /// The slave's kinetic energy (J): every axis's load and motor rotor, and the roll's and the
    /// gripper's moving parts (the fluid in the lines is left out).
    pub fn kinetic_energy(&self, s: &PlantState) -> f64 {
        let axis = |m: &AxisModel, a: &AxisState| {
            m.d.load.inertia * a.velocity * a.velocity + m.d.motor.rotor_inertia * a.motor_speed * a.motor_speed
        };
        let ax = &self.axes;
        let motors = (0..3).map(|i| axis(&ax.linear[i], &s.linear[i])).sum::<f64>()
            + axis(&ax.tool_roll, &s.tool_roll)
            + axis(&ax.wrist_yaw, &s.wrist_yaw);
        let bladders = self.roll.d.inertia * s.roll.velocity * s.roll.velocity
            + self.gripper.d.inertia * s.gripper.velocity * s.gripper.velocity;
        0.5 * (motors + bladders)
    }

    /// The sensor readings now; `dt` since the last reading (for the drift).
    pub fn read(&self, s: &mut PlantState, dt: f64) -> PlantReadings {
        let se = &self.description.sensors;
        PlantReadings {
            counts: [
                se.linear_encoder.count(s.linear[0].motor_angle),
                se.linear_encoder.count(s.linear[1].motor_angle),
                se.linear_encoder.count(s.linear[2].motor_angle),
                se.tool_roll_encoder.count(s.tool_roll.motor_angle),
                se.wrist_yaw_encoder.count(s.wrist_yaw.motor_angle),
            ],
            roll_volts: se.roll_sensor.read(&mut s.roll_sensor, s.roll.position, dt),
            gripper_volts: se.gripper_sensor.read(&mut s.gripper_sensor, s.gripper.position, dt),
        }
    }
}
