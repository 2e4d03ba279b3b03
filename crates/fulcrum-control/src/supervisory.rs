//! The supervisory mode for long delays (Sec. VI-A): the master sends goals, CRTK `move_cp`, not
//! a stream to follow; the slave moves to each goal on its own, along a straight line at bounded
//! speeds, under its force limiter; the master shows where the tool will be (predicted) beside
//! where the slave last said it is (confirmed). No loop closes through the delay, so the delay
//! cannot destabilise it (Sheridan, *Telerobotics, Automation, and Human Supervisory Control*,
//! MIT Press 1992, ch. 4; Ferrell and Sheridan, "Supervisory control of remote manipulation",
//! IEEE Spectrum 4(10), 1967).
//!
//! The prediction is Bejczy, Kim and Venema's phantom robot ("The phantom robot: predictive
//! displays for teleoperation with time delay", ICRA 1990), corrected as a Smith predictor is: the
//! master runs the slave's own motion block, [`GoalMotion`], on the handle's side of the mapping
//! (a phantom handle moving to each goal at the slave's bounds over the motion scale), and the
//! prediction is the slave's last reported setpoint moved by the phantom's motion since the
//! command that setpoint answered. The block commutes with the mapping (a rotation and a uniform
//! scale: `docs/teleoperation.md` derives it), so with no clamp and no limiter the prediction is
//! exactly the setpoint the slave will reach when the commands in flight arrive; a clamp shows in
//! the prediction one round trip later, the force limiter's hold (which moves the joints'
//! setpoint, not `setpoint_cp`) in the confirmed pose.

use fulcrum_kinematics::se3::{Se3, exp3, log3};

/// The slave's motion to a goal: a straight line (position linear, rotation along the geodesic),
/// position and rotation arriving together, at most `speed` and `turn_rate`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GoalMotion {
    /// Largest speed of the tool's tip (m/s).
    pub speed: f64,
    /// Largest rate of turn (rad/s).
    pub turn_rate: f64,
}

impl GoalMotion {
    /// The same motion on the handle's side of a mapping that scales motion by `scale` (slave
    /// displacement per master displacement): the speed divided by it, the rate of turn the same.
    pub fn on_master(&self, scale: f64) -> Self {
        Self { speed: self.speed / scale, turn_rate: self.turn_rate }
    }

    /// One period `dt` from `from` towards `goal`: the pose reached and whether it is the goal.
    pub fn step(&self, from: &Se3, goal: &Se3, dt: f64) -> (Se3, bool) {
        if !(goal.p.iter().chain(goal.r.iter()).all(|x| x.is_finite())) {
            // A goal that is not a pose is not moved to.
            return (*from, false);
        }
        let d = goal.p - from.p;
        // The rotation in the body frame: from.r exp(w), so that the block commutes with a
        // mapping that turns the handle's rotation on both sides.
        let w = log3(&(from.r.transpose() * goal.r));
        let (distance, angle) = (d.norm(), w.norm());
        let fraction = (self.speed * dt / distance).min(self.turn_rate * dt / angle).min(1.0);
        // Within a step of the goal: there.
        if fraction >= 1.0 {
            return (*goal, true);
        }
        let r = if angle > 0.0 { from.r * exp3(&(w / angle), angle * fraction) } else { from.r };
        (Se3::new(r, from.p + d * fraction), false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::force_feedback::moved_setpoint;
    use nalgebra::Vector3;

    fn pose(axis: [f64; 3], angle: f64, p: [f64; 3]) -> Se3 {
        Se3::new(exp3(&Vector3::from(axis).normalize(), angle), Vector3::from(p))
    }

    #[test]
    fn a_goal_is_reached_in_a_straight_line_at_the_bounds_with_both_parts_together() {
        let m = GoalMotion { speed: 0.05, turn_rate: 1.0 };
        let from = pose([0.0, 0.0, 1.0], 0.0, [0.0, 0.0, 0.1]);
        // 10 mm at 0.05 m/s takes 0.2 s, a 0.5 rad turn at 1 rad/s 0.5 s: the turn bounds it.
        let goal = pose([1.0, 0.0, 0.0], 0.5, [0.01, 0.0, 0.1]);
        let dt = 1e-3;
        let mut g = from;
        let mut cycles = 0;
        loop {
            let (next, reached) = m.step(&g, &goal, dt);
            let step = (next.p - g.p).norm();
            let turn = log3(&(g.r.transpose() * next.r)).norm();
            assert!(step <= m.speed * dt * (1.0 + 1e-9) && turn <= m.turn_rate * dt * (1.0 + 1e-9));
            // On the line from the start to the goal.
            let along = (next.p - from.p).cross(&(goal.p - from.p)).norm();
            assert!(along < 1e-12, "{along}");
            g = next;
            cycles += 1;
            if reached {
                break;
            }
            assert!(cycles < 10_000);
        }
        assert_eq!(g, goal);
        assert!((499..=501).contains(&cycles), "{cycles} cycles for a 0.5 rad turn at 1 rad/s");
        // Half way in time, half way in both.
        let mut g = from;
        for _ in 0..250 {
            g = m.step(&g, &goal, dt).0;
        }
        assert!(((g.p - from.p).norm() - 0.005).abs() < 1e-9);
        assert!((log3(&(from.r.transpose() * g.r)).norm() - 0.25).abs() < 1e-9);
    }

    #[test]
    fn the_motion_commutes_with_the_teleoperation_mapping() {
        // The slave's block in F on mapped goals, and the master's on the handle's side mapped
        // after: the same poses, so that the phantom predicts the slave.
        let m = GoalMotion { speed: 0.04, turn_rate: 2.0 };
        let (scale, r_fm) = (0.4, exp3(&Vector3::new(0.3, -0.5, 0.8).normalize(), 2.1));
        let (h0, t0) = (pose([0.0, 1.0, 0.0], 0.3, [0.1, 0.2, 0.3]), pose([1.0, 1.0, 0.0], 1.0, [0.0, 0.0, 0.12]));
        let map = |h: &Se3| moved_setpoint(&t0, &h0, h, &r_fm, scale);
        let goals = [
            pose([0.0, 1.0, 1.0], 0.6, [0.12, 0.21, 0.28]),
            pose([1.0, 0.0, 1.0], -0.2, [0.09, 0.25, 0.31]),
            pose([0.0, 1.0, 0.0], 0.3, [0.1, 0.2, 0.3]),
        ];
        let (mut h, mut t) = (h0, t0);
        for goal in goals.iter().cycle().take(3 * 700) {
            h = m.on_master(scale).step(&h, goal, 1e-3).0;
            t = m.step(&t, &map(goal), 1e-3).0;
            let mapped = map(&h);
            assert!((mapped.p - t.p).norm() < 1e-9, "{}", (mapped.p - t.p).norm());
            assert!((mapped.r - t.r).abs().max() < 1e-9);
        }
    }

    #[test]
    fn a_goal_within_a_step_is_taken_and_one_not_finite_is_not_moved_to() {
        let m = GoalMotion { speed: 0.05, turn_rate: 1.0 };
        let from = pose([0.0, 0.0, 1.0], 0.0, [0.0, 0.0, 0.1]);
        let near = pose([0.0, 0.0, 1.0], 1e-4, [1e-5, 0.0, 0.1]);
        assert_eq!(m.step(&from, &near, 1e-3), (near, true));
        assert_eq!(m.step(&from, &from, 1e-3), (from, true));
        let nan = Se3::new(from.r, Vector3::new(f64::NAN, 0.0, 0.1));
        assert_eq!(m.step(&from, &nan, 1e-3), (from, false));
    }
}
