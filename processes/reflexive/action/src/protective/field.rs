//! The protective field: the space the truck would sweep before it could
//! stop, as a safety laser scanner's field is sized from the speed.
//!
//! The motion is predicted with the command held: (1)-(3) per metre of
//! wheel travel, O_b advancing cos(delta) along the heading and the heading
//! turning by -sin(delta) / l, over the stopping distance
//!
//!   s_stop = |v| t_react + v^2 / (2 a_stop) + margin,
//!
//! with t_react the time until the next scan shows what entered (the
//! laser's measured period plus a control period and the bridge's cycle)
//! and a_stop the protective stop's deceleration. The outline is the body
//! and the fork ahead of it (a load's tines are the truck's foremost part).
//!
//! A point is in the field when, at some pose of the prediction, it comes
//! within `side_m` of the outline *and* at least [`APPROACH_M`] closer than
//! it is now: motion toward it. A wall the truck runs parallel to, or one it moves away
//! from, never stops it; a wall it turns into, or anything ahead within
//! the stopping distance, does. Points inside the muted zone are left out
//! (the pallet and its rack while docking, [`Mute`]).

use shared::geometry::Pose2;

/// The motion must bring a point this much closer to count as toward it: a
/// steering set-point a hair off straight turns the body by millimetres over
/// the stopping distance, which must not make a rack face beside the fork
/// (a truck backing out of a bay) look like something it drives into.
pub const APPROACH_M: f64 = 0.02;

/// The vehicle's outline about O_b: the body and the fork ahead of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outline {
    /// To the fork's tips (body front plus fork length).
    pub front_m: f64,
    pub rear_m: f64,
    pub half_width_m: f64,
}

impl Outline {
    /// Distance from a point given in the body frame to the outline (0 inside).
    pub fn distance_local(&self, x: f64, y: f64) -> f64 {
        let dx = (x - self.front_m).max(-self.rear_m - x).max(0.0);
        let dy = (y.abs() - self.half_width_m).max(0.0);
        dx.hypot(dy)
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldParams {
    pub outline: Outline,
    pub wheelbase_m: f64,
    pub side_m: f64,
    pub margin_m: f64,
    pub stop_decel_mps2: f64,
}

/// A zone the field ignores: a rectangle in the frame of `at`,
/// x in [x0, x1], |y| <= half_width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mute {
    pub at: Pose2,
    pub x0_m: f64,
    pub x1_m: f64,
    pub half_width_m: f64,
}

impl Mute {
    pub fn contains(&self, x: f64, y: f64) -> bool {
        let (s, c) = self.at.theta.sin_cos();
        let (dx, dy) = (x - self.at.x, y - self.at.y);
        let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
        lx >= self.x0_m && lx <= self.x1_m && ly.abs() <= self.half_width_m
    }
}

/// Poses along the predicted motion, every `ds` of wheel travel, the first
/// one after the current pose.
#[derive(Debug, Clone)]
pub struct Sweep {
    pub poses: Vec<Pose2>,
    /// The stopping distance swept (m of wheel travel).
    pub length_m: f64,
    /// +1 forward, -1 backward.
    pub sign: f64,
}

impl FieldParams {
    pub fn stopping_distance(&self, v_mps: f64, reaction_s: f64) -> f64 {
        let v = v_mps.abs();
        v * reaction_s + v * v / (2.0 * self.stop_decel_mps2) + self.margin_m
    }

    /// The largest speed whose stopping distance is at most `travel_m`
    /// (the inverse of [`Self::stopping_distance`]; 0 within the margin).
    pub fn speed_within(&self, travel_m: f64, reaction_s: f64) -> f64 {
        let (a, t) = (self.stop_decel_mps2, reaction_s.max(0.0));
        let s = travel_m - self.margin_m;
        if !(s > 0.0 && a > 0.0) {
            return 0.0;
        }
        // v t + v^2 / (2 a) = s.
        a * ((t * t + 2.0 * s / a).sqrt() - t)
    }

    /// The motion from `pose` at speed `v` (sign: direction) and steering
    /// `steer`, over the stopping distance.
    pub fn sweep(&self, pose: Pose2, v_mps: f64, steer_rad: f64, reaction_s: f64) -> Sweep {
        let sign = if v_mps < 0.0 { -1.0 } else { 1.0 };
        self.sweep_over(
            pose,
            sign,
            steer_rad,
            self.stopping_distance(v_mps, reaction_s),
        )
    }

    /// The motion from `pose` in direction `sign` with steering `steer`
    /// over `length` of wheel travel.
    pub fn sweep_over(&self, pose: Pose2, sign: f64, steer_rad: f64, length: f64) -> Sweep {
        let length = if length.is_finite() {
            length.max(0.0)
        } else {
            0.0
        };
        let ds = 0.05;
        let n = ((length / ds).ceil() as usize).clamp(1, 200);
        let ds = length / n as f64;
        let (sd, cd) = steer_rad.sin_cos();
        let mut p = pose;
        let poses = (0..n)
            .map(|_| {
                // Midpoint in theta, as the vehicle model integrates.
                let dth = -sign * ds * sd / self.wheelbase_m;
                let mid = p.theta + 0.5 * dth;
                p.x += sign * ds * cd * mid.cos();
                p.y += sign * ds * cd * mid.sin();
                p.theta += dth;
                p
            })
            .collect();
        Sweep {
            poses,
            length_m: length,
            sign,
        }
    }

    /// Distance from a world point to the outline at `pose`.
    fn distance(&self, pose: &Pose2, x: f64, y: f64) -> f64 {
        let (s, c) = pose.theta.sin_cos();
        let (dx, dy) = (x - pose.x, y - pose.y);
        self.outline
            .distance_local(c * dx + s * dy, -s * dx + c * dy)
    }

    /// Whether the motion from `now` along `sweep` comes within `side_m`
    /// of (x, y), closer than it is at `now`, and (x, y) within `radius`
    /// of the outline counts (a disk).
    pub fn intrudes(&self, now: &Pose2, sweep: &Sweep, x: f64, y: f64, radius: f64) -> bool {
        self.travel_to_intrusion(now, sweep, x, y, radius).is_some()
    }

    /// The wheel travel along `sweep` to its first pose at which (x, y)
    /// intrudes as [`Self::intrudes`] counts it; None if it never does.
    pub fn travel_to_intrusion(
        &self,
        now: &Pose2,
        sweep: &Sweep,
        x: f64,
        y: f64,
        radius: f64,
    ) -> Option<f64> {
        let d0 = self.distance(now, x, y) - radius;
        // Nothing within reach of the sweep: skip the poses.
        let reach = sweep.length_m
            + self.outline.front_m.max(self.outline.rear_m)
            + self.outline.half_width_m
            + self.side_m;
        if d0 > reach {
            return None;
        }
        let ds = sweep.length_m / sweep.poses.len().max(1) as f64;
        sweep
            .poses
            .iter()
            .position(|p| {
                let d = self.distance(p, x, y) - radius;
                d < self.side_m && d < d0 - APPROACH_M
            })
            .map(|i| (i + 1) as f64 * ds)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> FieldParams {
        FieldParams {
            outline: Outline {
                front_m: 1.35,
                rear_m: 1.55,
                half_width_m: 0.5,
            },
            wheelbase_m: 1.2,
            side_m: 0.1,
            margin_m: 0.15,
            stop_decel_mps2: 0.6,
        }
    }

    #[test]
    fn the_field_grows_with_the_speed_as_the_stopping_distance_does() {
        let f = params();
        let now = Pose2::new(0.0, 0.0, 0.0);
        // 0.8 m/s, 0.2 s reaction: 0.16 + 0.533 + 0.15 = 0.843 m beyond the tips.
        let s = f.sweep(now, 0.8, 0.0, 0.2);
        assert!((s.length_m - 0.8433).abs() < 1e-3, "{}", s.length_m);
        assert!(f.intrudes(&now, &s, 1.35 + 0.9, 0.0, 0.0));
        assert!(!f.intrudes(&now, &s, 1.35 + 1.05, 0.0, 0.0));
        let slow = f.sweep(now, 0.2, 0.0, 0.2);
        assert!(!f.intrudes(&now, &slow, 1.35 + 0.5, 0.0, 0.0));
        assert!(f.intrudes(&now, &slow, 1.35 + 0.2, 0.0, 0.0));
        // Ahead but beside the way: only within side_m of the outline.
        assert!(f.intrudes(&now, &s, 2.0, 0.58, 0.0));
        assert!(!f.intrudes(&now, &s, 2.0, 0.65, 0.0));
    }

    /// What the law's field cap builds on: the speed whose stopping distance
    /// is a given travel, and the travel to the first intruding pose.
    #[test]
    fn speed_within_inverts_the_stopping_distance_and_travel_agrees_with_intrudes() {
        let f = params();
        for v in [0.05, 0.3, 0.8] {
            let s = f.stopping_distance(v, 0.2);
            assert!((f.speed_within(s, 0.2) - v).abs() < 1e-9, "{v}");
        }
        assert_eq!(f.speed_within(0.1, 0.2), 0.0, "within the margin");
        let now = Pose2::new(0.0, 0.0, 0.0);
        for steer in [0.0, 0.4, -1.0] {
            let s = f.sweep(now, 0.8, steer, 0.2);
            for (x, y) in [
                (2.0, 0.0),
                (2.3, 0.3),
                (1.0, -0.58),
                (-1.4, 0.58),
                (5.0, 0.0),
            ] {
                let t = f.travel_to_intrusion(&now, &s, x, y, 0.0);
                assert_eq!(t.is_some(), f.intrudes(&now, &s, x, y, 0.0), "{x}, {y}");
                if let Some(t) = t {
                    assert!(t > 0.0 && t <= s.length_m + 1e-9, "{t}");
                }
            }
        }
        // Straight ahead: the tips come within side_m of x after
        // x - front - side of travel (to the sweep's 5 cm).
        let s = f.sweep(now, 0.8, 0.0, 0.2);
        let t = f.travel_to_intrusion(&now, &s, 2.0, 0.0, 0.0).unwrap();
        assert!((t - (2.0 - 1.35 - 0.1)).abs() <= 0.05 + 1e-9, "{t}");
    }

    #[test]
    fn a_wall_alongside_never_stops_the_truck_but_one_it_turns_into_does() {
        let f = params();
        let now = Pose2::new(0.0, 0.0, 0.0);
        let straight = f.sweep(now, 0.8, 0.0, 0.2);
        // 5 cm beside the body, along it.
        for x in [-1.0, 0.0, 1.0] {
            assert!(!f.intrudes(&now, &straight, x, 0.55, 0.0));
        }
        // Steering hard: the heading turns toward -y for positive delta
        // (theta' = -(v/l) sin delta); the rear swings toward +y.
        let turning = f.sweep(now, 0.8, 1.0, 0.2);
        assert!(f.intrudes(&now, &turning, 1.0, -0.58, 0.0));
        assert!(
            f.intrudes(&now, &turning, -1.4, 0.58, 0.0),
            "the rear swings out"
        );
    }

    #[test]
    fn reversing_sweeps_behind_and_a_disk_counts_with_its_radius() {
        let f = params();
        let now = Pose2::new(2.0, 1.0, std::f64::consts::FRAC_PI_2);
        let back = f.sweep(now, -0.4, 0.0, 0.1);
        // Behind the rear (the truck faces +y): y = 1 - 1.55 - 0.2.
        assert!(f.intrudes(&now, &back, 2.0, 1.0 - 1.75, 0.0));
        assert!(!f.intrudes(&now, &back, 2.0, 1.0 + 1.5, 0.0), "ahead");
        assert!(
            f.intrudes(&now, &back, 2.0, 1.0 - 2.3, 0.5),
            "a disk's edge"
        );
    }

    #[test]
    fn a_muted_zone_is_a_rectangle_in_its_pose_frame() {
        let m = Mute {
            at: Pose2::new(10.0, 5.0, -std::f64::consts::FRAC_PI_2),
            x0_m: 1.3,
            x1_m: 2.8,
            half_width_m: 0.65,
        };
        assert!(m.contains(10.0, 5.0 - 2.0));
        assert!(m.contains(10.6, 5.0 - 1.4));
        assert!(!m.contains(10.0, 5.0 - 1.0));
        assert!(!m.contains(10.7, 5.0 - 2.0));
        assert!(!m.contains(10.0, 5.0 + 2.0));
    }
}
