//! Navigation variables (rho, alpha, phi) and their kinematics, eq. (8)-(10).

use super::Pose2;
use shared::geometry::wrap;

/// Below this distance the bearing to the goal is not observable (a NAV200
/// fix scatters by millimetres): alpha is taken as 0 and the whole heading
/// error is put into phi, keeping alpha + phi = theta_g - theta.
pub const RHO_SINGULAR_M: f64 = 1e-3;

/// Eq. (8)-(10) state: distance to the goal and the split heading error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavVars {
    /// rho = |(x_g - x, y_g - y)|.
    pub rho: f64,
    /// alpha = atan2(y~, x~) - theta, wrapped to (-pi, pi].
    pub alpha: f64,
    /// phi = theta_g - atan2(y~, x~), wrapped.
    pub phi: f64,
}

impl NavVars {
    /// Navigation variables of `pose` with respect to `goal`.
    pub fn new(pose: Pose2, goal: Pose2) -> Self {
        let (dx, dy) = (goal.x - pose.x, goal.y - pose.y);
        let rho = dx.hypot(dy);
        let psi = if rho < RHO_SINGULAR_M {
            pose.theta
        } else {
            dy.atan2(dx)
        };
        Self {
            rho,
            alpha: wrap(psi - pose.theta),
            phi: wrap(goal.theta - psi),
        }
    }

    /// The variables of the reversed vehicle (heading + pi) toward the
    /// reversed goal (theta_g + pi): (rho, alpha - pi, phi + pi), wrapped.
    pub fn reversed(&self) -> Self {
        if self.rho < RHO_SINGULAR_M {
            // Bearing along the (reversed) heading, as in [`NavVars::new`].
            return Self {
                rho: self.rho,
                alpha: 0.0,
                phi: self.heading_error(),
            };
        }
        Self {
            rho: self.rho,
            alpha: wrap(self.alpha - std::f64::consts::PI),
            phi: wrap(self.phi + std::f64::consts::PI),
        }
    }

    /// theta_g - theta.
    pub fn heading_error(&self) -> f64 {
        wrap(self.alpha + self.phi)
    }

    pub fn is_finite(&self) -> bool {
        self.rho.is_finite() && self.alpha.is_finite() && self.phi.is_finite()
    }

    /// Eq. (8)-(10): (rho', alpha', phi') for the wheel speed v and steering delta.
    pub fn rates(&self, v: f64, delta: f64, l: f64) -> (f64, f64, f64) {
        let rho = self.rho.max(RHO_SINGULAR_M);
        let (sa, ca) = self.alpha.sin_cos();
        let (sd, cd) = delta.sin_cos();
        (
            -v * ca * cd,
            (v / rho) * sa * cd + (v / l) * sd,
            -(v / rho) * sa * cd,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use model::kinematics;

    /// (8)-(10) agree with a finite difference of the variables along (1)-(3).
    #[test]
    fn rates_match_the_kinematics() {
        let l = 1.2;
        let goal = Pose2::new(3.0, 1.0, 0.4);
        for &(x, y, th, v, d) in &[
            (0.0, 0.0, 0.2, 0.5, 0.3),
            (1.0, -2.0, 2.0, -0.4, -0.8),
            (5.0, 3.0, -2.5, 0.7, 1.2),
        ] {
            let pose = Pose2::new(x, y, th);
            let n0 = NavVars::new(pose, goal);
            let h = 1e-6;
            let (dx, dy, dth) = kinematics(th, v, d, l);
            let n1 = NavVars::new(Pose2::new(x + dx * h, y + dy * h, th + dth * h), goal);
            let (r, a, p) = n0.rates(v, d, l);
            assert!(((n1.rho - n0.rho) / h - r).abs() < 1e-4);
            assert!((wrap(n1.alpha - n0.alpha) / h - a).abs() < 1e-4);
            assert!((wrap(n1.phi - n0.phi) / h - p).abs() < 1e-4);
        }
    }

    #[test]
    fn singular_distance_keeps_the_heading_error() {
        let n = NavVars::new(Pose2::new(1.0, 1.0, 0.3), Pose2::new(1.0, 1.0, -0.2));
        assert_eq!(n.alpha, 0.0);
        assert!((n.heading_error() + 0.5).abs() < 1e-12);
        let (r, a, p) = n.rates(0.5, 0.2, 1.2);
        assert!(r.is_finite() && a.is_finite() && p.is_finite());
    }
}
