//! Configuration control, eq. (11)-(14): drive to a goal pose, forward when the
//! goal lies in front, backward when it lies behind.
//!
//! # The law in (u, w) form
//!
//! With u = v cos(delta) and w = theta' = -(v / l) sin(delta), eq. (11)-(12)
//! for cos(alpha) > 0 are exactly
//!
//!   u = k1 rho cos(alpha),  w = k2 sin(alpha) - (k2 - k1 cos(alpha)) phi,
//!
//! since v = sqrt(u^2 + l^2 w^2) and tan(delta) = -l w / u. Along (8)-(10) this
//! gives rho' = -k1 rho cos^2(alpha). Printed, (11) keeps v >= 0 for every
//! alpha, which for cos(alpha) < 0 flips the sign of both u and w and drives
//! the vehicle away from a goal it has overshot; the (u, w) form has no such
//! restriction: when the goal falls behind, u < 0 and the vehicle backs up a
//! little. Conversion to (v, delta):
//!
//!   v = s sqrt(u^2 + l^2 w^2),  delta = atan2(-l w s, u s) clamped to +-delta_max,
//!
//! with s the drive sign. When the wanted steering is saturated anyway
//! (|u| < l |w| cot(delta_max)) s keeps its previous value: this is the
//! hysteresis that stops chattering between forward and reverse when the goal
//! is beside the vehicle (cos(alpha) -> 0). Saturating delta keeps v: the
//! path's curvature is then the tightest the vehicle has.
//!
//! # Backward: (13)-(14) with the sign corrected
//!
//! The forward law applied to the reversed vehicle ([`NavVars::reversed`]),
//! mapped back by v = -v_r, delta = -delta_r. See the crate-level derivation.
//!
//! # Near the goal (what it takes to end within 2 cm and 1 degree)
//!
//! With the model's lag and the NAV200's noise the law as printed does not
//! get there; the closed-loop tests showed three causes, each fixed here:
//!
//! * Dead band: the PLC's drive loop is P only; below ~17 mm/s it cannot
//!   overcome rolling friction, and as v ~ k1 rho decays the vehicle stalls a
//!   few centimetres short. |v| is raised to v_min keeping delta: a positive
//!   time scaling, which leaves the closed-loop path unchanged.
//! * Bearing noise: in goal-frame coordinates (11)-(12) is a path follower
//!   whose curvature gains grow as 1/rho^2 on the lateral offset and 1/rho on
//!   the heading; with millimetres of pose noise the steering is noise below
//!   ~0.3 m. Inside [`TERMINAL_RADIUS_M`] the law chases a virtual goal on the
//!   goal's axis at least [`TERMINAL_LOOKAHEAD_M`] ahead ([`terminal_law`]):
//!   the gains stay bounded, the lateral correction fades out (a 1 degree
//!   tolerance is tighter than a 2 cm one) and the heading converges at
//!   3 / lookahead per metre.
//! * Overshoot: the printed (11) keeps v >= 0; a goal passed by a few
//!   millimetres then lies behind and the forward law loops around it at
//!   full speed. The (u, w) form backs up instead, the automatic direction
//!   follows the paper's rule with hysteresis ([`SWITCH_COS`]) outside the
//!   terminal radius, and inside it an overshoot beyond [`OVERSHOOT_M`] backs
//!   off to a standoff [`STANDOFF_M`] behind the goal on its axis and
//!   approaches again (a two-point turn).
//!
//! # The docking profile (a time scaling)
//!
//! Printed, (11)'s speed k1 rho decays exponentially: the last 0.1 m of an
//! engage took seconds at the dead-band floor. [`dock_profile`] raises the
//! speed of O_b to the trapezoid's tail on the distance left,
//! sqrt(2 a (rho - stop)), a = [`DOCK_DECEL_FRACTION`] x
//! profile_decel_mps2, at most the command's v_max, never below what the
//! law asks. It multiplies v by a positive factor and keeps delta: the
//! closed-loop path and the equilibrium of (11)-(14) are unchanged, and so
//! is the stability argument (rho' = -k1 rho cos^2(alpha) scaled by a
//! positive factor still decreases). Not during a terminal retreat.
//!
//! Stop: when the estimated error, and the error where the vehicle will come
//! to rest (one period at the current set-point, then braking at
//! accel_max), are inside stop_fraction x tolerance, the law latches
//! "reached" and commands zero; it lets go only if the error grows past twice
//! the tolerance (the vehicle was pushed), so noise cannot make it dither.

use super::nav::NavVars;
use super::{Command, ControlParams, Direction, Gains, Limiter, Pose2, pose_finite};
use serde::Serialize;

/// A released goal is engaged again only beyond this multiple of the tolerance.
pub const RELEASE_FACTOR: f64 = 2.0;

/// Automatic direction: switch to backward when cos(alpha) < -this, back to
/// forward when cos(alpha) > this (the goal clearly behind / in front).
pub const SWITCH_COS: f64 = 0.25;

/// Steer first ([`steer_first`]): the wheel turns at most steer_rate_max, and
/// a vehicle that drives on while its wheel is still far from the wanted
/// angle follows the wrong path. Errors below STEER_DEAD_RAD (noise, the PD
/// loop's lag) do not slow it; at STEER_BAND_RAD it stands and steers.
pub const STEER_DEAD_RAD: f64 = 0.1;
pub const STEER_BAND_RAD: f64 = 0.4;

/// Terminal overshoot beyond the goal (along its axis) that starts a retreat.
pub const OVERSHOOT_M: f64 = 0.005;
/// A retreat ends this close to the standoff pose.
pub const STANDOFF_REACHED_M: f64 = 0.03;

/// The paper's direction rule: forward when the goal is in front (cos(alpha) >= 0).
pub fn choose_direction(pose: Pose2, goal: Pose2) -> Direction {
    if NavVars::new(pose, goal).alpha.cos() >= 0.0 {
        Direction::Forward
    } else {
        Direction::Backward
    }
}

/// Eq. (11)-(12) in (u, w) form: (v cos(delta), theta').
pub fn forward_uw(n: &NavVars, g: &Gains) -> (f64, f64) {
    let (sa, ca) = n.alpha.sin_cos();
    let u = g.k_v1() * n.rho * ca;
    let w = g.k_v2() * sa - (g.k_v2() - g.k_v1() * ca) * n.phi;
    (u, w)
}

/// (u, w) -> (v, delta) with the drive-sign hysteresis described above;
/// `lock` keeps the sign at +1 (the printed laws' v >= 0 in the law's frame).
pub fn uw_to_v_delta(
    u: f64,
    w: f64,
    l: f64,
    steer_max: f64,
    sign: &mut f64,
    lock: bool,
) -> (f64, f64) {
    let lw = l * w;
    let band = lw.abs() / steer_max.tan();
    if lock {
        *sign = 1.0;
    } else if u.abs() > band || *sign == 0.0 {
        *sign = if u < 0.0 { -1.0 } else { 1.0 };
    }
    let s = *sign;
    let v = s * u.hypot(lw);
    if v == 0.0 {
        return (0.0, 0.0);
    }
    let delta = (-lw * s).atan2(u * s).clamp(-steer_max, steer_max);
    (v, delta)
}

/// One step of eq. (11)-(14) toward a (possibly moving) goal: the raw
/// set-points before rate limits, |v| <= v_max, |delta| <= delta_max.
/// Configuration control lets the drive sign follow u (with hysteresis).
pub fn law(p: &ControlParams, n: &NavVars, dir: Direction, sign: &mut f64) -> Command {
    law_with(p, n, dir, sign, false)
}

/// [`law`] with the drive sign locked to the direction (path tracking: a
/// goal that fell behind is turned toward, not backed into).
pub fn law_locked(p: &ControlParams, n: &NavVars, dir: Direction) -> Command {
    law_with(p, n, dir, &mut 1.0, true)
}

fn law_with(p: &ControlParams, n: &NavVars, dir: Direction, sign: &mut f64, lock: bool) -> Command {
    let m = match dir {
        Direction::Forward => *n,
        Direction::Backward => n.reversed(),
    };
    let (u, w) = forward_uw(&m, &p.gains);
    let (v, d) = uw_to_v_delta(u, w, p.wheelbase_m, p.steer_max_rad, sign, lock);
    let (v, d) = match dir {
        Direction::Forward => (v, d),
        Direction::Backward => (-v, -d),
    };
    let v = v.clamp(-p.v_max_mps, p.v_max_mps);
    if !(v.is_finite() && d.is_finite()) {
        return Command::ZERO;
    }
    Command {
        v_mps: v,
        steer_rad: d,
    }
}

/// Terminal regularisation radius (see the module docs).
pub const TERMINAL_RADIUS_M: f64 = 0.3;
/// The virtual goal's lead along the goal's axis in the terminal phase.
pub const TERMINAL_LOOKAHEAD_M: f64 = 0.1;
/// A terminal retreat backs off to this distance behind the goal on its axis.
pub const STANDOFF_M: f64 = 0.6;

/// Eq. (11)-(14) with the terminal regularisation: within
/// [`TERMINAL_RADIUS_M`] the law chases a virtual goal (same heading) on the
/// goal's axis, at least [`TERMINAL_LOOKAHEAD_M`] ahead of the vehicle's
/// projection (behind when backward), whose lateral position fades from the
/// axis to the vehicle's own offset between TERMINAL_RADIUS_M and the
/// lookahead; the speed is scaled by rho / rho_virtual (a time scaling).
pub fn terminal_law(
    p: &ControlParams,
    pose: Pose2,
    goal: Pose2,
    dir: Direction,
    sign: &mut f64,
) -> Command {
    let n = NavVars::new(pose, goal);
    if n.rho >= TERMINAL_RADIUS_M {
        return law(p, &n, dir, sign);
    }
    let s = dir.sign();
    let (ex, ey) = goal.to_local(pose.x, pose.y);
    let xv = s * (s * ex + TERMINAL_LOOKAHEAD_M).max(0.0);
    let h = ((TERMINAL_RADIUS_M - ex.abs()) / (TERMINAL_RADIUS_M - TERMINAL_LOOKAHEAD_M))
        .clamp(0.0, 1.0);
    let (vx, vy) = goal.to_world(xv, h * ey);
    let nv = NavVars::new(pose, Pose2::new(vx, vy, goal.theta));
    let c = law(p, &nv, dir, sign);
    let scale = (n.rho / nv.rho.max(1e-9)).min(1.0);
    Command {
        v_mps: c.v_mps * scale,
        ..c
    }
}

/// The docking profile brakes at this fraction of profile_decel_mps2.
pub const DOCK_DECEL_FRACTION: f64 = 0.5;

/// The docking profile: O_b at least at the speed that still stops in the
/// distance left (`left_m`, braking at profile_decel_mps2), at most v_max,
/// never slower than the law asks. A positive time scaling of the law (the
/// steering is the law's), so its path and its equilibrium are unchanged;
/// it replaces the k1 rho decay of (11), whose last 0.1 m took seconds at
/// v_min, by a trapezoid on the distance left.
pub fn dock_profile(p: &ControlParams, c: Command, left_m: f64, wheel: f64) -> Command {
    // Half the profile's braking: the last centimetres are where the pose
    // lag and the drive's dead band show (7 mm off at the full rate, 4 mm
    // before the profile).
    let decel = DOCK_DECEL_FRACTION * p.profile_decel_mps2;
    let u = super::profile::stopping_speed(left_m, decel, 0.0, p.v_max_mps);
    if c.v_mps == 0.0 || !u.is_finite() || u <= 0.0 {
        return c;
    }
    let cos = c
        .steer_rad
        .cos()
        .max(if wheel.is_finite() { wheel.cos() } else { 0.0 })
        .max(1e-3);
    if c.v_mps.abs() * c.steer_rad.cos() >= u {
        return c;
    }
    Command {
        v_mps: (u / cos)
            .min(p.v_max_mps)
            .max(c.v_mps.abs())
            .copysign(c.v_mps),
        ..c
    }
}

/// Raise |v| to the dead-band floor, keeping delta (a time scaling).
pub fn floor_speed(c: Command, v_min: f64) -> Command {
    if c.v_mps != 0.0 && c.v_mps.abs() < v_min {
        Command {
            v_mps: v_min.copysign(c.v_mps),
            ..c
        }
    } else {
        c
    }
}

/// Steer first: no change while the wheel is within [`STEER_DEAD_RAD`] of
/// the wanted angle, a linear slow-down to a standstill at [`STEER_BAND_RAD`]
/// (`wheel`: measured, else the previous set-point), and a moving vehicle is
/// kept above the drive's dead band `v_min`. A positive scaling keeps the
/// path; at zero the vehicle steers standing.
pub fn steer_first(c: Command, wheel: f64, v_min: f64) -> Command {
    if !wheel.is_finite() {
        return c;
    }
    let e = (c.steer_rad - wheel).abs();
    let f = (1.0 - (e - STEER_DEAD_RAD) / (STEER_BAND_RAD - STEER_DEAD_RAD)).clamp(0.0, 1.0);
    if f == 0.0 {
        return Command { v_mps: 0.0, ..c };
    }
    floor_speed(
        Command {
            v_mps: c.v_mps * f,
            ..c
        },
        v_min,
    )
}

/// Eq. (11)-(12) exactly as printed (valid for cos(alpha) > 0).
pub fn printed_forward(n: &NavVars, g: &Gains, l: f64) -> (f64, f64) {
    let (k1, k2) = (g.k_v1(), g.k_v2());
    let (sa, ca) = n.alpha.sin_cos();
    let num = k2 * sa - (k2 - k1 * ca) * n.phi;
    let v = ((k1 * n.rho * ca).powi(2) + l * l * num * num).sqrt();
    let d = -(l * num / (k1 * n.rho * ca)).atan();
    (v, d)
}

/// Eq. (13)-(14) exactly as printed: (14)'s sign is wrong (see module docs).
pub fn printed_backward(n: &NavVars, g: &Gains, l: f64) -> (f64, f64) {
    let (v, d) = corrected_backward(n, g, l);
    (v, -d)
}

/// Eq. (13) and the sign-corrected (14) of docs/design.md (control laws), closed form
/// (valid for cos(alpha) < 0), with phi - pi wrapped.
pub fn corrected_backward(n: &NavVars, g: &Gains, l: f64) -> (f64, f64) {
    let (k1, k2) = (g.k_v1(), g.k_v2());
    let (sa, ca) = n.alpha.sin_cos();
    let phi_pi = shared::geometry::wrap(n.phi - std::f64::consts::PI);
    let num = k2 * sa + (k2 + k1 * ca) * phi_pi;
    let v = -((k1 * n.rho * ca).powi(2) + l * l * num * num).sqrt();
    let d = (l * num / (k1 * n.rho * ca)).atan();
    (v, d)
}

/// What one step of configuration control decided.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ConfigOutput {
    pub command: Command,
    pub direction: Direction,
    /// Estimated distance and heading error to the goal.
    pub position_error_m: f64,
    pub heading_error_rad: f64,
    pub reached: bool,
    /// The pose or goal was not finite: the command is a stop.
    pub invalid_input: bool,
    /// Forward/backward switches so far (automatic direction only).
    pub switches: u32,
    /// Terminal overshoots backed off from so far.
    pub retreats: u32,
}

/// Configuration control with its state: the direction (with hysteresis),
/// the drive sign, the reached latch and the rate limiter.
///
/// Automatic direction follows the paper's rule "whenever" the goal is in
/// front / behind, with hysteresis ([`SWITCH_COS`]): a goal overshot by a few
/// centimetres is then backed into with (13)-(14), whose equilibrium is
/// exactly that configuration, instead of the forward law's loop around it.
#[derive(Debug, Clone)]
pub struct ConfigurationControl {
    goal: Pose2,
    forced: Option<Direction>,
    direction: Option<Direction>,
    sign: f64,
    reached: bool,
    switches: u32,
    retreat: bool,
    retreats: u32,
    limiter: Limiter,
}

impl ConfigurationControl {
    /// `direction: None` chooses by where the goal lies at the first step.
    pub fn new(goal: Pose2, direction: Option<Direction>) -> Self {
        Self {
            goal,
            forced: direction,
            direction,
            sign: 1.0,
            reached: false,
            switches: 0,
            retreat: false,
            retreats: 0,
            limiter: Limiter::new(),
        }
    }

    pub fn goal(&self) -> Pose2 {
        self.goal
    }

    /// A new goal: direction chosen afresh (unless forced), latch cleared.
    pub fn set_goal(&mut self, goal: Pose2) {
        self.goal = goal;
        self.direction = self.forced;
        self.sign = 1.0;
        self.reached = false;
        self.switches = 0;
        self.retreat = false;
        self.retreats = 0;
    }

    /// The direction automatic selection has chosen for `n` (with hysteresis).
    fn select(&mut self, n: &NavVars) -> Direction {
        if let Some(d) = self.forced {
            return d;
        }
        let ca = n.alpha.cos();
        let d = match self.direction {
            None if ca >= 0.0 => Direction::Forward,
            None => Direction::Backward,
            Some(Direction::Forward) if ca < -SWITCH_COS => Direction::Backward,
            Some(Direction::Backward) if ca > SWITCH_COS => Direction::Forward,
            Some(d) => d,
        };
        if self.direction.is_some_and(|old| old != d) {
            self.switches += 1;
            self.sign = 1.0;
        }
        self.direction = Some(d);
        d
    }

    pub fn limiter_mut(&mut self) -> &mut Limiter {
        &mut self.limiter
    }

    /// One control step. `measured_steer`: the wheel's angle from the PLC
    /// (resource/vehicle), else the previous set-point is used.
    pub fn step(
        &mut self,
        p: &ControlParams,
        pose: Pose2,
        measured_steer: Option<f64>,
        dt: f64,
    ) -> ConfigOutput {
        let dir = self.direction.unwrap_or(Direction::Forward);
        if !pose_finite(&pose) || !pose_finite(&self.goal) {
            return ConfigOutput {
                command: self.limiter.stop(p, dt),
                direction: dir,
                position_error_m: f64::NAN,
                heading_error_rad: f64::NAN,
                reached: false,
                invalid_input: true,
                switches: self.switches,
                retreats: self.retreats,
            };
        }
        let n = NavVars::new(pose, self.goal);
        // Judge the goal by where the vehicle will come to rest: one period of
        // latency at the current set-point speed, then braking at accel_max.
        let v0 = self.limiter.previous().v_mps;
        let coast = v0 * dt + v0 * v0.abs() / (2.0 * p.accel_max_mps2);
        let rest = Pose2::new(
            pose.x + coast * pose.theta.cos(),
            pose.y + coast * pose.theta.sin(),
            pose.theta,
        );
        let n_rest = NavVars::new(rest, self.goal);
        let terminal = n.rho < TERMINAL_RADIUS_M;
        // The paper's direction rule outside the terminal radius; inside it
        // the approach direction is kept (the bearing is noise there).
        let dir = if terminal || self.retreat {
            dir
        } else {
            self.select(&n)
        };
        self.direction = Some(dir);
        let (e_pos, e_head) = (n.rho, n.heading_error());
        let (stop_m, stop_rad) = p.stop_tolerance();
        if self.reached {
            if e_pos > RELEASE_FACTOR * p.goal_tolerance_m
                || e_head.abs() > RELEASE_FACTOR * p.goal_tolerance_rad
            {
                self.reached = false;
            }
        } else if e_pos < stop_m && n_rest.rho < stop_m && e_head.abs() < stop_rad {
            self.reached = true;
            self.retreat = false;
        }
        let command = if self.reached {
            self.limiter.stop(p, dt)
        } else {
            // Overshoot inside the terminal radius: back off to the standoff
            // on the goal's axis and approach again (a two-point turn).
            let (ex, _) = self.goal.to_local(pose.x, pose.y);
            let along = ex * dir.sign();
            if terminal && !self.retreat && along > OVERSHOOT_M {
                self.retreat = true;
                self.retreats += 1;
                self.sign = 1.0;
            }
            let (sx, sy) = self.goal.to_world(-dir.sign() * STANDOFF_M, 0.0);
            let standoff = Pose2::new(sx, sy, self.goal.theta);
            if self.retreat
                && (NavVars::new(pose, standoff).rho < STANDOFF_REACHED_M || along < -STANDOFF_M)
            {
                self.retreat = false;
                self.sign = 1.0;
            }
            let (target, law_dir) = if self.retreat {
                (standoff, opposite(dir))
            } else {
                (self.goal, dir)
            };
            let raw = terminal_law(p, pose, target, law_dir, &mut self.sign);
            let raw = if self.retreat {
                raw
            } else {
                let wheel = measured_steer
                    .filter(|s| s.is_finite())
                    .unwrap_or(self.limiter.previous().steer_rad);
                dock_profile(p, raw, n.rho - stop_m, wheel)
            };
            self.limiter.apply_steer_first(raw, measured_steer, p, dt)
        };
        ConfigOutput {
            command,
            direction: dir,
            position_error_m: e_pos,
            heading_error_rad: e_head,
            reached: self.reached,
            invalid_input: false,
            switches: self.switches,
            retreats: self.retreats,
        }
    }
}

fn opposite(d: Direction) -> Direction {
    match d {
        Direction::Forward => Direction::Backward,
        Direction::Backward => Direction::Forward,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::testutil::params;
    use model::kinematics;
    use shared::geometry::wrap;

    fn gains() -> Gains {
        Gains::new(0.4, 1.2, 2.0).unwrap()
    }

    #[test]
    fn uw_form_equals_printed_forward_law_in_front() {
        let g = gains();
        let l = 1.2;
        for i in 0..200 {
            let a = -1.5 + 3.0 * (i as f64 / 199.0);
            for &phi in &[-2.0, -0.5, 0.0, 0.7, 2.5] {
                let n = NavVars {
                    rho: 2.3,
                    alpha: a,
                    phi,
                };
                let (u, w) = forward_uw(&n, &g);
                let mut s = 1.0;
                let (v, d) =
                    uw_to_v_delta(u, w, l, std::f64::consts::FRAC_PI_2 - 1e-9, &mut s, false);
                let (vp, dp) = printed_forward(&n, &g, l);
                assert!(
                    (v - vp).abs() < 1e-9 && (d - dp).abs() < 1e-9,
                    "alpha {a} phi {phi}"
                );
            }
        }
    }

    #[test]
    fn backward_law_is_the_corrected_13_14() {
        let g = gains();
        let l = 1.2;
        let p = ControlParams {
            steer_max_rad: std::f64::consts::FRAC_PI_2 - 1e-9,
            v_max_mps: 1e9,
            ..params()
        };
        for i in 0..100 {
            // Goal behind: cos(alpha) < 0.
            let a = 1.65 + 2.9 * (i as f64 / 99.0);
            for &phi in &[-3.0, -2.0, 2.9, 3.1] {
                let n = NavVars {
                    rho: 1.7,
                    alpha: wrap(a),
                    phi,
                };
                let mut s = 1.0;
                let c = law(&p, &n, Direction::Backward, &mut s);
                let (vb, db) = corrected_backward(&n, &g, l);
                assert!((c.v_mps - vb).abs() < 1e-9, "v {} vs {vb}", c.v_mps);
                assert!(
                    (c.steer_rad - db).abs() < 1e-9,
                    "delta {} vs {db}",
                    c.steer_rad
                );
                let (_, dp) = printed_backward(&n, &g, l);
                assert!(dp * db <= 0.0, "printed (14) has the opposite sign");
            }
        }
    }

    /// Pure kinematics (1)-(3), no lag: the corrected backward law converges
    /// from goals behind; the printed (14) drives the vehicle away.
    #[test]
    fn printed_14_diverges_and_the_corrected_sign_converges() {
        let g = gains();
        let l = 1.2;
        let goal = Pose2::new(0.0, 0.0, 0.0);
        for &(x, y, th) in &[
            (2.0, 0.5, 0.2),
            (3.0, -1.0, -0.4),
            (1.5, 0.3, -0.1),
            (4.0, 1.5, 0.5),
        ] {
            let run = |law: &dyn Fn(&NavVars) -> (f64, f64)| {
                let mut s = Pose2::new(x, y, th);
                for _ in 0..60_000 {
                    let n = NavVars::new(s, goal);
                    if n.rho < 1e-3 {
                        break;
                    }
                    let (v, d) = law(&n);
                    let (v, d) = (v.clamp(-1.0, 1.0), d.clamp(-1.55, 1.55));
                    let (dx, dy, dth) = kinematics(s.theta, v, d, l);
                    s = Pose2::new(s.x + dx * 1e-3, s.y + dy * 1e-3, wrap(s.theta + dth * 1e-3));
                }
                NavVars::new(s, goal)
            };
            let ok = run(&|n| corrected_backward(n, &g, l));
            let bad = run(&|n| printed_backward(n, &g, l));
            assert!(
                ok.rho < 0.01 && ok.heading_error().abs() < 0.01,
                "corrected law from ({x},{y},{th}): {ok:?}"
            );
            // It never gets there: it turns the vehicle until the goal is
            // beside it (cos(alpha) -> 0, where (14) is singular) or beyond.
            assert!(
                bad.rho > 0.5,
                "printed (14) from ({x},{y},{th}) ends at {bad:?}"
            );
            println!(
                "from ({x},{y},{th}): corrected rho {:.4}, printed (14) rho {:.2} alpha {:.2}",
                ok.rho, bad.rho, bad.alpha
            );
        }
    }

    #[test]
    fn direction_rule_and_no_nan_anywhere() {
        let p = params();
        let goal = Pose2::new(0.0, 0.0, 0.0);
        assert_eq!(
            choose_direction(Pose2::new(-3.0, 0.0, 0.0), goal),
            Direction::Forward
        );
        assert_eq!(
            choose_direction(Pose2::new(3.0, 0.0, 0.0), goal),
            Direction::Backward
        );
        let vals = [
            0.0,
            1e-12,
            -1e-9,
            1e-3,
            0.5,
            -2.0,
            std::f64::consts::PI,
            -std::f64::consts::FRAC_PI_2,
            1e6,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        for &x in &vals {
            for &y in &vals {
                for &th in &vals {
                    let mut c = ConfigurationControl::new(goal, None);
                    for _ in 0..3 {
                        let o = c.step(&p, Pose2::new(x, y, th), None, p.period_s);
                        assert!(o.command.is_finite(), "({x},{y},{th}) -> {:?}", o.command);
                        assert!(o.command.v_mps.abs() <= p.v_max_mps);
                        assert!(o.command.steer_rad.abs() <= p.steer_max_rad);
                        if !(x.is_finite() && y.is_finite() && th.is_finite()) {
                            assert_eq!(o.command.v_mps, 0.0);
                        }
                    }
                }
            }
        }
        // A NaN goal stops too.
        let mut c = ConfigurationControl::new(Pose2::new(f64::NAN, 0.0, 0.0), None);
        assert_eq!(
            c.step(&p, Pose2::default(), None, p.period_s).command.v_mps,
            0.0
        );
    }

    #[test]
    fn goal_beside_does_not_chatter_between_forward_and_reverse() {
        let p = params();
        let n = NavVars {
            rho: 1.0,
            alpha: std::f64::consts::FRAC_PI_2,
            phi: -std::f64::consts::FRAC_PI_2,
        };
        let mut s = 1.0;
        let mut signs = Vec::new();
        for k in 0..50 {
            let jitter = if k % 2 == 0 { 1e-3 } else { -1e-3 };
            let m = NavVars {
                alpha: n.alpha + jitter,
                ..n
            };
            signs.push(law(&p, &m, Direction::Forward, &mut s).v_mps.signum());
        }
        assert!(signs.windows(2).all(|w| w[0] == w[1]), "{signs:?}");
    }

    #[test]
    fn inside_tolerance_it_stops_and_stays_stopped() {
        let p = params();
        let goal = Pose2::new(1.0, 2.0, 0.3);
        let mut c = ConfigurationControl::new(goal, None);
        let o = c.step(&p, Pose2::new(1.005, 2.003, 0.302), None, p.period_s);
        assert!(o.reached && o.command.v_mps == 0.0);
        // Noise of a few millimetres does not release it.
        for k in 0..100 {
            let e = if k % 2 == 0 { 0.012 } else { -0.012 };
            let o = c.step(&p, Pose2::new(1.0 + e, 2.0 - e, 0.3 + e), None, p.period_s);
            assert!(o.reached && o.command.v_mps == 0.0);
        }
        // Pushed well away: it drives again.
        let mut o = c.step(&p, Pose2::new(0.5, 2.0, 0.3), None, p.period_s);
        for _ in 0..20 {
            o = c.step(&p, Pose2::new(0.5, 2.0, 0.3), None, p.period_s);
        }
        assert!(!o.reached && o.command.v_mps != 0.0, "{o:?}");
    }
}
