//! The pose the laws use: the last NAV200 fix propagated with odometry
//! (the PLC's measured speed and steering angle, resource/vehicle) through
//! (1)-(3) between fixes. A fix is blended in with weight `fix_gain`: at 8 Hz
//! and gain 0.3 this cuts the NAV200's scatter about three times (near the
//! goal the bearing alpha is computed from millimetres, and a noisy bearing is
//! a noisy steering command), while a fix far from the estimate (a jump, a
//! restart) replaces it outright.

use super::{Pose2, finite, pose_finite};
use model::kinematics;
use shared::geometry::wrap;

/// A fix farther than this from the estimate replaces it.
pub const GATE_M: f64 = 0.3;
pub const GATE_RAD: f64 = 0.2;

#[derive(Debug, Clone, Default)]
pub struct PoseEstimator {
    pose: Option<Pose2>,
    gain: f64,
}

impl PoseEstimator {
    pub fn new(fix_gain: f64) -> Self {
        Self {
            pose: None,
            gain: if fix_gain.is_finite() {
                fix_gain.clamp(1e-3, 1.0)
            } else {
                1.0
            },
        }
    }

    pub fn pose(&self) -> Option<Pose2> {
        self.pose
    }

    pub fn reset(&mut self) {
        self.pose = None;
    }

    /// A NAV200 fix (of O_b). Non-finite fixes are ignored.
    pub fn fix(&mut self, z: Pose2) {
        if !pose_finite(&z) {
            return;
        }
        let z = Pose2::new(z.x, z.y, wrap(z.theta));
        self.pose = Some(match self.pose {
            Some(p)
                if (z.x - p.x).hypot(z.y - p.y) < GATE_M
                    && wrap(z.theta - p.theta).abs() < GATE_RAD =>
            {
                let k = self.gain;
                Pose2::new(
                    p.x + k * (z.x - p.x),
                    p.y + k * (z.y - p.y),
                    wrap(p.theta + k * wrap(z.theta - p.theta)),
                )
            }
            _ => z,
        });
    }

    /// Dead-reckon `dt` seconds with wheel speed v and steering delta.
    pub fn predict(&mut self, v: f64, delta: f64, dt: f64, l: f64) {
        let Some(p) = self.pose else { return };
        if !finite(&[v, delta, dt, l]) || dt <= 0.0 || l <= 0.0 {
            return;
        }
        let (_, _, w) = kinematics(p.theta, v, delta, l);
        let mid = p.theta + 0.5 * w * dt;
        let (dx, dy, _) = kinematics(mid, v, delta, l);
        self.pose = Some(Pose2::new(
            p.x + dx * dt,
            p.y + dy * dt,
            wrap(p.theta + w * dt),
        ));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blends_gates_and_propagates() {
        let mut e = PoseEstimator::new(0.5);
        assert!(e.pose().is_none());
        e.predict(1.0, 0.0, 0.1, 1.2);
        assert!(e.pose().is_none());
        e.fix(Pose2::new(1.0, 0.0, 0.0));
        e.fix(Pose2::new(1.1, 0.0, 0.0));
        assert!((e.pose().unwrap().x - 1.05).abs() < 1e-12);
        e.fix(Pose2::new(5.0, 0.0, 0.0));
        assert_eq!(e.pose().unwrap().x, 5.0, "a jump replaces the estimate");
        e.predict(0.5, 0.0, 1.0, 1.2);
        assert!((e.pose().unwrap().x - 5.5).abs() < 1e-12);
        e.fix(Pose2::new(f64::NAN, 0.0, 0.0));
        e.predict(f64::INFINITY, 0.0, 1.0, 1.2);
        assert!(pose_finite(&e.pose().unwrap()));
    }
}
