//! Path tracking, eq. (15): a goal configuration moves along a polyline
//! through the via points and the vehicle chases it with configuration
//! control, (11)-(12) forward or (13)-(14) backward.
//!
//! The goal advances at s' = max(0, v_max - (1/k_q) sqrt(rho^2 + alpha^2 + phi^2)),
//! s always increasing from the first to the last via point; the direction
//! (the sign in (15)) says whether the vehicle drives along it forward or
//! backward. Deviation from print: for backward tracking the error in (15) is
//! taken in the reversed variables (rho, alpha - pi, phi + pi) that (13)-(14)
//! drive to zero. With the printed alpha, phi (which converge to pi there)
//! sqrt(...) >= pi sqrt(2) and, for k_q v_max < 4.4, the goal would never move.
//!
//! The goal's heading is the direction of the chord to the path point
//! [`HEADING_LEAD_M`] further on (plus pi when backward): the segment's own
//! direction on straight stretches, turning smoothly through corners. The
//! drive sign is locked to the direction (the printed v >= 0 of (11)): a
//! goal that falls behind is turned toward, not backed into. The tracker is done when the goal sits at the last via point and
//! the vehicle is within via_tolerance_m of it; the FSM then hands over to
//! configuration control.

use super::configuration::law_locked;
use super::nav::NavVars;
use super::{Command, ControlError, ControlParams, Direction, Limiter, Pose2, pose_finite};
use serde::Serialize;
use shared::geometry::{point_segment, wrap};

/// The goal starts this far along the path ahead of the vehicle's projection.
pub const START_LEAD_M: f64 = 0.1;

/// The goal's heading looks this far ahead along the path.
pub const HEADING_LEAD_M: f64 = 0.3;

/// A polyline through via points.
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    pts: Vec<(f64, f64)>,
    /// Arc length at each point.
    cum: Vec<f64>,
}

impl Path {
    /// Consecutive duplicates (closer than 1 mm) are dropped; at least two
    /// distinct finite points are needed.
    pub fn new(points: &[(f64, f64)]) -> Result<Self, ControlError> {
        let mut pts: Vec<(f64, f64)> = Vec::with_capacity(points.len());
        for &(x, y) in points {
            if !(x.is_finite() && y.is_finite()) {
                return Err(ControlError::Path(format!(
                    "via point ({x}, {y}) is not finite"
                )));
            }
            if pts
                .last()
                .is_none_or(|&(px, py)| (x - px).hypot(y - py) > 1e-3)
            {
                pts.push((x, y));
            }
        }
        if pts.len() < 2 {
            return Err(ControlError::Path("needs two distinct via points".into()));
        }
        let mut cum = vec![0.0];
        for w in pts.windows(2) {
            let d = (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1);
            cum.push(cum.last().copied().unwrap_or(0.0) + d);
        }
        Ok(Self { pts, cum })
    }

    pub fn points(&self) -> &[(f64, f64)] {
        &self.pts
    }

    pub fn length(&self) -> f64 {
        self.cum.last().copied().unwrap_or(0.0)
    }

    /// Arc length of via point `i`.
    pub fn via_s(&self, i: usize) -> f64 {
        self.cum[i.min(self.cum.len() - 1)]
    }

    fn segment_of(&self, s: f64) -> usize {
        let n = self.pts.len() - 1;
        (0..n).find(|&i| s < self.cum[i + 1]).unwrap_or(n - 1)
    }

    /// (x, y, heading of the segment) at arc length s (clamped to the path).
    pub fn point_at(&self, s: f64) -> (f64, f64, f64) {
        let s = if s.is_finite() {
            s.clamp(0.0, self.length())
        } else {
            0.0
        };
        let i = self.segment_of(s);
        let (a, b) = (self.pts[i], self.pts[i + 1]);
        let len = self.cum[i + 1] - self.cum[i];
        let t = ((s - self.cum[i]) / len).clamp(0.0, 1.0);
        (
            a.0 + t * (b.0 - a.0),
            a.1 + t * (b.1 - a.1),
            (b.1 - a.1).atan2(b.0 - a.0),
        )
    }

    /// Closest point: (arc length, distance) — the cross-track error.
    pub fn project(&self, x: f64, y: f64) -> (f64, f64) {
        let mut best = (0.0, f64::INFINITY);
        for i in 0..self.pts.len() - 1 {
            let (a, b) = (self.pts[i], self.pts[i + 1]);
            let seg = [a.0, a.1, b.0, b.1];
            let d = point_segment(x, y, &seg);
            if d < best.1 {
                let (ex, ey) = (b.0 - a.0, b.1 - a.1);
                let len2 = ex * ex + ey * ey;
                let t = (((x - a.0) * ex + (y - a.1) * ey) / len2).clamp(0.0, 1.0);
                best = (self.cum[i] + t * len2.sqrt(), d);
            }
        }
        best
    }
}

/// What one step of path tracking decided.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PathOutput {
    pub command: Command,
    /// The moving goal configuration.
    pub goal_x_m: f64,
    pub goal_y_m: f64,
    pub goal_theta_rad: f64,
    pub s_m: f64,
    /// Eq. (15).
    pub s_dot_mps: f64,
    /// Index of the next via point not yet passed (VP events).
    pub next_via: usize,
    /// The goal is at the end and the vehicle within via_tolerance_m of it (FVP).
    pub done: bool,
    pub cross_track_m: f64,
    pub invalid_input: bool,
}

#[derive(Debug, Clone)]
pub struct PathTracker {
    path: Path,
    direction: Direction,
    s: f64,
    started: bool,
    done: bool,
    next_via: usize,
    limiter: Limiter,
}

impl PathTracker {
    pub fn new(path: Path, direction: Direction) -> Self {
        Self {
            path,
            direction,
            s: 0.0,
            started: false,
            done: false,
            next_via: 1,
            limiter: Limiter::new(),
        }
    }

    /// Forward when the first via point after the start lies in front.
    pub fn auto_direction(path: &Path, pose: Pose2) -> Direction {
        let (x, y, _) = path.point_at(path.via_s(1));
        super::choose_direction(pose, Pose2::new(x, y, pose.theta))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn direction(&self) -> Direction {
        self.direction
    }

    fn goal_at(&self, s: f64) -> Pose2 {
        let (x, y, h) = self.path.point_at(s);
        // Heading of the chord to a point HEADING_LEAD_M further on: it turns
        // smoothly through a corner instead of jumping by the corner's angle
        // (a jump in phi stops the goal in (15) and the vehicle overruns it).
        let ahead = (s + HEADING_LEAD_M).min(self.path.length());
        let (ax, ay, _) = self.path.point_at(ahead);
        let h = if (ax - x).hypot(ay - y) > 0.5 * HEADING_LEAD_M {
            (ay - y).atan2(ax - x)
        } else {
            h
        };
        let h = match self.direction {
            Direction::Forward => h,
            Direction::Backward => wrap(h + std::f64::consts::PI),
        };
        Pose2::new(x, y, h)
    }

    /// Eq. (15)'s error measure in the variables the chasing law drives to 0.
    fn error(&self, n: &NavVars) -> f64 {
        let m = match self.direction {
            Direction::Forward => *n,
            Direction::Backward => n.reversed(),
        };
        (m.rho * m.rho + m.alpha * m.alpha + m.phi * m.phi).sqrt()
    }

    pub fn limiter_mut(&mut self) -> &mut Limiter {
        &mut self.limiter
    }

    /// One control step; `measured_steer` as for configuration control.
    pub fn step(
        &mut self,
        p: &ControlParams,
        pose: Pose2,
        measured_steer: Option<f64>,
        dt: f64,
    ) -> PathOutput {
        let dt = if dt.is_finite() && dt > 0.0 {
            dt
        } else {
            p.period_s
        };
        if !pose_finite(&pose) {
            let g = self.goal_at(self.s);
            return PathOutput {
                command: self.limiter.stop(p, dt),
                goal_x_m: g.x,
                goal_y_m: g.y,
                goal_theta_rad: g.theta,
                s_m: self.s,
                s_dot_mps: 0.0,
                next_via: self.next_via,
                done: self.done,
                cross_track_m: f64::NAN,
                invalid_input: true,
            };
        }
        let (s_vehicle, cross) = self.path.project(pose.x, pose.y);
        if !self.started {
            // A little ahead of the vehicle: at rho ~ 0 the bearing alpha is
            // noise and (15) would hold the goal still.
            self.s = (s_vehicle + START_LEAD_M).min(self.path.length());
            self.started = true;
        }
        let last = self.path.points().len() - 1;
        while self.next_via < last {
            let (vx, vy) = self.path.points()[self.next_via];
            let near = (pose.x - vx).hypot(pose.y - vy) < p.via_tolerance_m;
            if near || s_vehicle >= self.path.via_s(self.next_via) {
                self.next_via += 1;
            } else {
                break;
            }
        }
        let n = NavVars::new(pose, self.goal_at(self.s));
        let s_dot = (p.v_max_mps - self.error(&n) / p.gains.k_q()).max(0.0);
        self.s = (self.s + s_dot * dt).min(self.path.length());
        let goal = self.goal_at(self.s);
        let n = NavVars::new(pose, goal);
        let at_end = self.s >= self.path.length();
        if at_end && n.rho < p.via_tolerance_m {
            self.done = true;
            self.next_via = last + 1;
        }
        let command = if self.done {
            self.limiter.stop(p, dt)
        } else {
            let raw = law_locked(p, &n, self.direction);
            self.limiter.apply_steer_first(raw, measured_steer, p, dt)
        };
        PathOutput {
            command,
            goal_x_m: goal.x,
            goal_y_m: goal.y,
            goal_theta_rad: goal.theta,
            s_m: self.s,
            s_dot_mps: s_dot,
            next_via: self.next_via,
            done: self.done,
            cross_track_m: cross,
            invalid_input: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::testutil::params;

    #[test]
    fn polyline_geometry() {
        let p = Path::new(&[(0.0, 0.0), (0.0, 0.0), (4.0, 0.0), (4.0, 3.0)]).unwrap();
        assert_eq!(p.points().len(), 3);
        assert!((p.length() - 7.0).abs() < 1e-12);
        let (x, y, h) = p.point_at(5.0);
        assert!((x - 4.0).abs() < 1e-12 && (y - 1.0).abs() < 1e-12);
        assert!((h - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let (s, d) = p.project(2.0, 0.5);
        assert!((s - 2.0).abs() < 1e-12 && (d - 0.5).abs() < 1e-12);
        assert!(Path::new(&[(1.0, 1.0)]).is_err());
        assert!(Path::new(&[(1.0, 1.0), (f64::NAN, 0.0)]).is_err());
    }

    #[test]
    fn goal_moves_at_v_max_when_aligned_and_waits_when_far() {
        let p = params();
        let path = Path::new(&[(0.0, 0.0), (10.0, 0.0)]).unwrap();
        let mut t = PathTracker::new(path.clone(), Direction::Forward);
        let o = t.step(&p, Pose2::new(0.0, 0.0, 0.0), None, p.period_s);
        // The goal starts START_LEAD_M ahead: (15) gives v_max - lead / k_q.
        let expect = p.v_max_mps - START_LEAD_M / p.gains.k_q();
        assert!((o.s_dot_mps - expect).abs() < 1e-9, "{o:?}");
        assert!(o.command.v_mps >= 0.0);
        // Farther than v_max k_q from the goal: the goal waits.
        let far = p.v_max_mps * p.gains.k_q() + 1.0;
        let mut t = PathTracker::new(path, Direction::Forward);
        let o = t.step(&p, Pose2::new(0.0, far, 3.0), None, p.period_s);
        assert_eq!(o.s_dot_mps, 0.0);
        assert!(o.command.is_finite());
    }

    #[test]
    fn backward_tracking_moves_the_goal() {
        let p = params();
        let path = Path::new(&[(0.0, 0.0), (-10.0, 0.0)]).unwrap();
        assert_eq!(
            PathTracker::auto_direction(&path, Pose2::new(0.0, 0.0, 0.0)),
            Direction::Backward
        );
        let mut t = PathTracker::new(path, Direction::Backward);
        let o = t.step(&p, Pose2::new(0.0, 0.0, 0.0), None, p.period_s);
        assert!(o.s_dot_mps > 0.5 * p.v_max_mps, "{o:?}");
        let mut last = o;
        for _ in 0..5 {
            last = t.step(&p, Pose2::new(0.0, 0.0, 0.0), None, p.period_s);
        }
        assert!(last.command.v_mps < 0.0, "{last:?}");
    }

    #[test]
    fn nan_pose_stops() {
        let p = params();
        let mut t = PathTracker::new(
            Path::new(&[(0.0, 0.0), (5.0, 0.0)]).unwrap(),
            Direction::Forward,
        );
        let o = t.step(&p, Pose2::new(f64::NAN, 0.0, 0.0), None, p.period_s);
        assert!(o.invalid_input && o.command.v_mps == 0.0);
    }
}
