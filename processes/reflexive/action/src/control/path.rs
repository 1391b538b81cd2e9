//! Path tracking, eq. (15) at the truck's speed: a goal configuration on
//! the route leads the vehicle, which chases it with configuration control's
//! law, (11)-(12) forward or (13)-(14) backward.
//!
//! # What changed from the printed (15), and why it is still stable
//!
//! * The route: the via points' polyline with its corners rounded by arcs
//!   within control.corner_cut_m ([`super::profile::smooth`]); via-point
//!   events (VP) are still counted on the polyline.
//! * The speed: printed, the goal moves at s' = v_max - |e| / k_q and the
//!   vehicle follows at k1 rho, so it settles where k1 rho = s' (0.61 of
//!   0.8 m/s with k_q = 8). Here O_b is driven at the speed profile
//!   ([`super::profile::Profile`]: v_max on straights, slower on arcs,
//!   braking for the end) less eq. (15)'s |e| / k_q, |e| the distance to the
//!   route and the heading error to its tangent, and the law's output is
//!   time-scaled to it ([`time_scale`]): its steering, a positive scaling of
//!   its speed. On the kinematic model (1)-(3) a positive time scaling does
//!   not change the path in the plane, so the law's geometry is kept.
//! * The goal: [`LEAD_TIME_S`] x the speed ahead (at least [`LEAD_MIN_M`])
//!   on the route's tangent at the vehicle's projection, with the tangent's
//!   heading, instead of on the route itself; the route's curvature a
//!   little ahead is added as feedforward, w = w_law + u k
//!   ([`tracking_law`]). On a straight this is exactly the law toward a goal
//!   L ahead; linearised in the lateral offset e and heading error psi, in
//!   arc length: e'' + (k2 / (k1 L)) e' + ((2 k2 - k1) / (k1 L^2)) e = 0,
//!   stable for every L > 0 whenever k2 > k1 / 2 > 0, which the paper's
//!   condition k2 > 2 k1 > 0 implies (damping 0.67 for k1 = 0.4, k2 = 1.2,
//!   independent of speed). On an arc the feedforward supplies the
//!   curvature, so the equilibrium e = psi = 0 is kept; with the goal on
//!   the route itself the law steered away from a corner first (to reach a
//!   turned pose it comes from outside) and cut it by 0.38-0.60 m.
//! * Near the end (the goal at the last via point) and before a corner left
//!   sharp, the goal is the route's own point as before, its heading the
//!   chord [`HEADING_LEAD_M`] on.
//!
//! The drive sign is locked to the direction (the printed v >= 0 of (11)).
//! The tracker is done when the goal sits at the last via point and the
//! vehicle is within via_tolerance_m of it; the FSM then hands over to
//! configuration control.

use super::nav::NavVars;
use super::profile::{self, Profile, Route};
use super::{Command, ControlError, ControlParams, Direction, Limiter, Pose2, pose_finite};
use serde::Serialize;
use shared::geometry::{point_segment, wrap};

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
        self.project_within(x, y, f64::NEG_INFINITY, f64::INFINITY)
    }

    /// [`Path::project`] over the segments that overlap [s_lo, s_hi] only.
    pub fn project_within(&self, x: f64, y: f64, s_lo: f64, s_hi: f64) -> (f64, f64) {
        let mut best = (0.0, f64::INFINITY);
        for i in 0..self.pts.len() - 1 {
            if self.cum[i + 1] < s_lo || self.cum[i] > s_hi {
                continue;
            }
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
        if best.1.is_infinite() && (s_lo.is_finite() || s_hi.is_finite()) {
            return self.project(x, y);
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
    /// The goal's arc length along the route.
    pub s_m: f64,
    /// The speed O_b is asked to drive (the profile less eq. (15)'s
    /// slow-down for the tracking error).
    pub s_dot_mps: f64,
    /// Index of the next via point not yet passed (VP events).
    pub next_via: usize,
    /// The goal is at the end and the vehicle within via_tolerance_m of it (FVP).
    pub done: bool,
    /// Distance to the via points' polyline (not to the rounded route).
    pub cross_track_m: f64,
    pub invalid_input: bool,
    /// The wheel has driven [`STALL_TRAVEL_M`] while the vehicle's
    /// projection on the route gained less than [`STALL_PROGRESS_M`]: the
    /// truck circles a goal it cannot reach ahead (reported as blocked).
    pub stalled: bool,
}

/// A stall is this much wheel travel ...
pub const STALL_TRAVEL_M: f64 = 8.0;
/// ... with less progress along the route than this. At full lock the
/// rear wheel runs on a circle of l / sin(delta_max) (1.25 m for the
/// paper's truck), so one whole turn round is 7.8 m; the sharpest corner a
/// route keeps costs a quarter of that.
pub const STALL_PROGRESS_M: f64 = 0.5;

/// The goal leads the vehicle's projection on the route by this at least ...
pub const LEAD_MIN_M: f64 = 0.4;
/// ... and by the distance this long at the profile's speed.
pub const LEAD_TIME_S: f64 = 1.2;
/// The projection is searched this far behind / ahead of the last one (a
/// U-shaped route passes close to itself).
pub const PROJECT_BACK_M: f64 = 0.5;
pub const PROJECT_AHEAD_M: f64 = 2.0;

#[derive(Debug, Clone)]
struct Rounded {
    route: Path,
    profile: Profile,
}

#[derive(Debug, Clone)]
pub struct PathTracker {
    path: Path,
    direction: Direction,
    /// The route with its corners rounded and its speed profile, built at
    /// the first step from that step's parameters.
    rounded: Option<Rounded>,
    /// The vehicle's projection on the route.
    s_vehicle: f64,
    s: f64,
    done: bool,
    next_via: usize,
    limiter: Limiter,
    /// The furthest projection so far, and the wheel travel since the
    /// projection last gained STALL_PROGRESS_M.
    progress_s: f64,
    travel_m: f64,
}

impl PathTracker {
    pub fn new(path: Path, direction: Direction) -> Self {
        Self {
            path,
            direction,
            rounded: None,
            s_vehicle: 0.0,
            s: 0.0,
            done: false,
            next_via: 1,
            limiter: Limiter::new(),
            progress_s: 0.0,
            travel_m: 0.0,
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

    /// The rounded route (after the first step).
    pub fn route(&self) -> Option<&Path> {
        self.rounded.as_ref().map(|r| &r.route)
    }

    pub fn direction(&self) -> Direction {
        self.direction
    }

    fn rounded(&mut self, p: &ControlParams) -> &Rounded {
        self.rounded.get_or_insert_with(|| {
            let r_min = profile::min_radius(p.wheelbase_m, p.steer_max_rad);
            let route = profile::smooth(self.path.points(), r_min, p.corner_cut_m)
                .ok()
                .and_then(|r| Some((Path::new(&r.points).ok()?, r)));
            let (route, r) = match route {
                Some(x) => x,
                // The polyline itself, every corner sharp (cannot happen for
                // a valid path, but no input may panic).
                None => {
                    let n = self.path.points().len();
                    let r = Route {
                        points: self.path.points().to_vec(),
                        kappa: vec![0.0; n - 1],
                        sharp: vec![true; n],
                    };
                    (self.path.clone(), r)
                }
            };
            let pivot = profile::curve_speed(1.0 / r_min, p.wheelbase_m, p.v_min_mps.max(0.1));
            let profile = Profile::new(
                &r,
                p.wheelbase_m,
                p.v_max_mps,
                pivot.max(p.v_min_mps),
                p.profile_decel_mps2,
            );
            Rounded { route, profile }
        })
    }

    fn goal_at(route: &Path, direction: Direction, s: f64) -> Pose2 {
        let (x, y, h) = route.point_at(s);
        // Heading of the chord to a point HEADING_LEAD_M further on: it turns
        // smoothly through a corner instead of jumping by the corner's angle.
        let ahead = (s + HEADING_LEAD_M).min(route.length());
        let (ax, ay, _) = route.point_at(ahead);
        let h = if (ax - x).hypot(ay - y) > 0.5 * HEADING_LEAD_M {
            (ay - y).atan2(ax - x)
        } else {
            h
        };
        let h = match direction {
            Direction::Forward => h,
            Direction::Backward => wrap(h + std::f64::consts::PI),
        };
        Pose2::new(x, y, h)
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
        let started = self.rounded.is_some();
        let Rounded { route, profile } = self.rounded(p).clone();
        if !pose_finite(&pose) {
            let g = Self::goal_at(&route, self.direction, self.s);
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
                stalled: false,
            };
        }
        let (s_poly, cross) = self.path.project(pose.x, pose.y);
        let (lo, hi) = if started {
            (
                self.s_vehicle - PROJECT_BACK_M,
                self.s_vehicle + PROJECT_AHEAD_M,
            )
        } else {
            (0.0, route.length())
        };
        let (s_v, _) = route.project_within(pose.x, pose.y, lo, hi);
        self.s_vehicle = s_v;
        // What was sent last moved the wheel (a protective stop's zero
        // included: the limiter is reset to what went out).
        self.travel_m += self.limiter.previous().v_mps.abs() * dt;
        if !started || s_v >= self.progress_s + STALL_PROGRESS_M {
            self.progress_s = s_v;
            self.travel_m = 0.0;
        }
        let stalled = !self.done && self.travel_m > STALL_TRAVEL_M;
        let last = self.path.points().len() - 1;
        while self.next_via < last {
            let (vx, vy) = self.path.points()[self.next_via];
            let near = (pose.x - vx).hypot(pose.y - vy) < p.via_tolerance_m;
            if near || s_poly >= self.path.via_s(self.next_via) {
                self.next_via += 1;
            } else {
                break;
            }
        }
        // The speed: the profile at the vehicle, less eq. (15)'s slow-down
        // for the error from the route (cross-track and heading).
        let (_, _, tangent) = route.point_at(s_v);
        let heading = match self.direction {
            Direction::Forward => pose.theta,
            Direction::Backward => wrap(pose.theta + std::f64::consts::PI),
        };
        let (_, off) = route.project_within(pose.x, pose.y, lo, hi);
        let err = off.hypot(wrap(heading - tangent));
        let u_prof = profile.speed_at(s_v);
        let u = (u_prof - err / p.gains.k_q()).max(p.v_min_mps.min(u_prof.max(0.0)));
        let lead = (u * LEAD_TIME_S).max(LEAD_MIN_M);
        self.s = (s_v + lead).min(route.length()).max(self.s);
        let sharp_ahead = rounded_sharp_within(&profile, s_v, self.s);
        let on_tangent = self.s < route.length() && !sharp_ahead;
        // The goal: `lead` ahead on the route's tangent at the vehicle's
        // projection, with the tangent's heading (the law corrects the
        // offset from the route); the route's own point near the end or a
        // sharp corner.
        let goal = if on_tangent {
            let (px, py, _) = route.point_at(s_v);
            let h = match self.direction {
                Direction::Forward => tangent,
                Direction::Backward => wrap(tangent + std::f64::consts::PI),
            };
            Pose2::new(px + lead * tangent.cos(), py + lead * tangent.sin(), h)
        } else {
            Self::goal_at(&route, self.direction, self.s)
        };
        let n = NavVars::new(pose, goal);
        let at_end = self.s >= route.length();
        if at_end && n.rho < p.via_tolerance_m {
            self.done = true;
            self.next_via = last + 1;
        }
        let command = if self.done {
            self.limiter.stop(p, dt)
        } else {
            let wheel = measured_steer
                .filter(|s| s.is_finite())
                .unwrap_or(self.limiter.previous().steer_rad);
            // The route's curvature a little ahead (the wheel's lag): the
            // feedforward that the law's goal on the tangent does not give.
            let k_ff = if on_tangent {
                profile.kappa_at(s_v + u * FEEDFORWARD_LEAD_S)
            } else {
                0.0
            };
            let raw = tracking_law(p, &n, self.direction, k_ff);
            let raw = time_scale(raw, u.max(p.v_min_mps), wheel, p.v_max_mps);
            self.limiter.apply_steer_first(raw, measured_steer, p, dt)
        };
        PathOutput {
            command,
            goal_x_m: goal.x,
            goal_y_m: goal.y,
            goal_theta_rad: goal.theta,
            s_m: self.s,
            s_dot_mps: u,
            next_via: self.next_via,
            done: self.done,
            cross_track_m: cross,
            invalid_input: false,
            stalled,
        }
    }
}

fn rounded_sharp_within(profile: &Profile, s0: f64, s1: f64) -> bool {
    profile.sharp_within(s0, s1)
}

/// The curvature feedforward looks this far ahead in time (the wheel turns
/// at steer_rate_max and the PLC's loop lags).
pub const FEEDFORWARD_LEAD_S: f64 = 0.4;

/// Eq. (11)-(14) toward the goal on the tangent, in (u, w) form, plus the
/// route's curvature `k_ff` (signed, left > 0, along the direction of
/// travel): w = w_law + u k_ff. The drive sign is locked to the direction.
pub fn tracking_law(p: &ControlParams, n: &NavVars, dir: Direction, k_ff: f64) -> Command {
    let m = match dir {
        Direction::Forward => *n,
        Direction::Backward => n.reversed(),
    };
    let (u, w) = super::configuration::forward_uw(&m, &p.gains);
    if !(u.is_finite() && w.is_finite()) {
        return Command::ZERO;
    }
    let k_ff = if k_ff.is_finite() { k_ff } else { 0.0 };
    let w = w + u.max(0.0) * k_ff;
    let (v, d) =
        super::configuration::uw_to_v_delta(u, w, p.wheelbase_m, p.steer_max_rad, &mut 1.0, true);
    let (v, d) = match dir {
        Direction::Forward => (v, d),
        Direction::Backward => (-v, -d),
    };
    if !(v.is_finite() && d.is_finite()) {
        return Command::ZERO;
    }
    Command {
        v_mps: v.clamp(-p.v_max_mps, p.v_max_mps),
        steer_rad: d,
    }
}

/// The law's steering with O_b driven at `u` (a positive time scaling of
/// the law: the same curvature, so the same path in the plane): the wheel
/// speed is u / cos(delta), delta the larger of the wanted and the wheel's
/// present angle (so that O_b is not faster than `u` while the wheel is
/// still turning), at most `v_max`. A stop stays a stop.
pub fn time_scale(c: Command, u: f64, wheel: f64, v_max: f64) -> Command {
    if c.v_mps == 0.0 || !(u.is_finite() && u > 0.0) {
        return c;
    }
    let cos = c
        .steer_rad
        .cos()
        .max(if wheel.is_finite() { wheel.cos() } else { 0.0 });
    let v = (u / cos.max(1e-3)).min(v_max);
    Command {
        v_mps: v.copysign(c.v_mps),
        ..c
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::testutil::{drive_model, params};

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
    fn straight_and_clear_it_asks_v_max_and_slows_for_the_error() {
        let p = params();
        let path = Path::new(&[(0.0, 0.0), (10.0, 0.0)]).unwrap();
        let mut t = PathTracker::new(path.clone(), Direction::Forward);
        let o = t.step(&p, Pose2::new(0.0, 0.0, 0.0), None, p.period_s);
        assert!((o.s_dot_mps - p.v_max_mps).abs() < 1e-9, "{o:?}");
        assert!(o.command.v_mps > 0.0 && o.command.v_mps <= p.accel_max_mps2 * p.period_s + 1e-12);
        // 1 m off the route and 1 rad off its heading: eq. (15)'s slow-down.
        let mut t = PathTracker::new(path, Direction::Forward);
        let o = t.step(&p, Pose2::new(0.0, 1.0, 1.0), None, p.period_s);
        let expect = p.v_max_mps - 2f64.sqrt() / p.gains.k_q();
        assert!((o.s_dot_mps - expect).abs() < 1e-9, "{o:?}");
        assert!(o.command.is_finite());
    }

    /// Drives the tracker on kinematics (1)-(3) with the wheel at
    /// steer_rate_max from `pose`, until `stop` says so or 4000 steps; the
    /// last pose and the number of steps.
    fn drive(
        t: &mut PathTracker,
        mut pose: Pose2,
        mut stop: impl FnMut(&PathOutput, Pose2) -> bool,
    ) -> (Pose2, usize) {
        let p = params();
        let mut steer = 0.0;
        for n in 0..4000 {
            let o = t.step(&p, pose, Some(steer), p.period_s);
            if stop(&o, pose) {
                return (pose, n);
            }
            let ds = p.steer_rate_max_radps * p.period_s;
            steer += (o.command.steer_rad - steer).clamp(-ds, ds);
            pose = drive_model(pose, o.command.v_mps, steer, p.wheelbase_m, 50);
        }
        (pose, 4000)
    }

    /// A right angle and a U-turn of 3 m are driven within 0.15 m of the via
    /// points' polyline, at the profile's speed, and never seen as a stall.
    #[test]
    fn corners_are_taken_at_speed_within_the_cut() {
        let p = params();
        for (pts, min_mean) in [
            (vec![(0.0, 0.0), (6.0, 0.0), (6.0, 4.0), (12.0, 4.0)], 0.55),
            (vec![(0.0, 0.0), (6.0, 0.0), (6.0, 3.0), (0.0, 3.0)], 0.5),
        ] {
            let path = Path::new(&pts).unwrap();
            let mut t = PathTracker::new(path.clone(), Direction::Forward);
            let (mut worst, mut done, mut stalled) = (0.0f64, false, false);
            let (pose, steps) = drive(&mut t, Pose2::default(), |o, pose| {
                worst = worst.max(path.project(pose.x, pose.y).1);
                stalled |= o.stalled;
                done = o.done;
                done
            });
            assert!(done, "{pts:?}: {pose:?}");
            assert!(!stalled, "{pts:?}");
            assert!(worst <= 0.15, "{pts:?}: cross-track {worst:.3} m");
            let time = steps as f64 * p.period_s;
            let mean = path.length() / time;
            assert!(mean >= min_mean, "{pts:?}: {mean:.2} m/s over {time:.1} s");
        }
    }

    /// The cross-dock mission's orbit: facing west 1.3 m short of a via
    /// point whose next leg turns 130 deg, the forward law circles at full
    /// lock. That is reported as a stall after about one turn round, and
    /// not before the truck has driven STALL_TRAVEL_M past the progress it
    /// made on the first leg (up to 1.3 m).
    #[test]
    fn circling_a_corner_it_cannot_take_is_a_stall() {
        let p = params();
        let pts = [(31.0, 3.84), (30.0, 3.0), (30.0, 9.6), (22.0, 9.6)];
        let mut t = PathTracker::new(Path::new(&pts).unwrap(), Direction::Forward);
        let mut wheel = 0.0;
        let (pose, steps) = drive(
            &mut t,
            Pose2::new(31.0, 3.84, std::f64::consts::PI),
            |o, _| {
                wheel += o.command.v_mps.abs() * p.period_s;
                o.stalled
            },
        );
        assert!(steps < 4000, "no stall seen: {pose:?}");
        assert!(
            (STALL_TRAVEL_M..STALL_TRAVEL_M + 2.0).contains(&wheel),
            "{wheel:.2} m driven"
        );
        assert!(pose.y < 5.0, "it had not got round: {pose:?}");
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
