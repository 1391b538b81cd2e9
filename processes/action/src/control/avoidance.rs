//! Collision avoidance: the navigation function (16) as printed and a
//! descent law derived for it (the printed law (17)-(25) is incomplete: z,
//! k_rho, k_{v,d} and k_alpha are never defined and (23) lacks parentheses).
//!
//! # The navigation function, eq. (16)
//!
//!   V = 1/2 q / (q^kappa + G + B)^(1/kappa),  q = rho^2 + phi^2 + alpha^2,
//!   G = prod gamma_i,  gamma_i = rho_i^2 - (r + r_i)^2,  B = prod beta_i^2,
//!   beta_i = atan2(y_i - y, x_i - x) - theta.
//!
//! V is undefined inside an obstacle disk (some gamma_i <= 0): there the law
//! stops. Empty products are 1.
//!
//! # Derivation of the law
//!
//! Along (1)-(3), with u = v cos(delta) and w = -(v / l) sin(delta),
//!
//!   dV/dt = V_s u + V_theta w = v (a cos(delta) - b sin(delta)) =: v g(delta),
//!
//! where V_s = V_x cos(theta) + V_y sin(theta) is the derivative along the
//! heading, a = V_s and b = V_theta / l. Both come in closed form from (8)-(10)
//! and from d(gamma_i)/ds = -2 rho_i cos(beta_i), d(beta_i)/ds = sin(beta_i) / rho_i,
//! d(beta_i)/dtheta = -1 ([`NavigationFunction::gradient`]). With
//! r = (G + B) / q^kappa, (16) is V = 1/2 (1 + r)^(-1/kappa), a strictly
//! increasing function of Phi = -ln(r) = kappa ln(q) - ln(G + B): a and b are
//! taken from Phi, which has the sign of dV everywhere and a usable scale
//! (V itself is within 1e-30 of 1/2 far from the goal for large kappa).
//!
//! With sign s = +1 (forward) or -1 (reversing):
//!
//! 1. Speed for a steering set-point d: the steering sweeps the interval
//!    between the measured angle and d during the next period. Forward needs
//!    g < 0 on all of it, reversing g > 0; with g_w the worst g there (the
//!    largest forward, the smallest reversing), |v| = v_nom |g_w| / R if the
//!    sign is right, else 0; R = |(a, b)|, v_nom = clamp(k_v1 rho, v_min, v_max)
//!    (reversing at most 0.3 m/s). Then dV/dt = v g <= 0 for every steering
//!    angle the vehicle passes through: an identity, not a tuning outcome.
//! 2. Barrier (3) caps |v|; below the drive's dead band v_min a speed is
//!    raised to v_min (a positive time scaling) where the barrier allows it,
//!    else set to 0.
//! 3. Barrier: (16) alone does not keep the vehicle out of the disks (V = 1/2
//!    on gamma_i = 0 only when also heading at an obstacle, beta_j = 0). With
//!    gamma_i' = -2 rho_i cos(beta_i) u and u = v cos(delta), the cap
//!    s cos(delta) cos(beta_i) |v| <= lambda gamma~_i / (2 rho_i),
//!    gamma~_i = rho_i^2 - (r + r_i + m)^2 (cos(delta) the largest over the
//!    sweep) gives gamma~_i' >= -lambda gamma~_i, so gamma~_i stays positive.
//!    Capping |v| keeps dV/dt <= 0. lambda <= accel_max / v_max keeps the
//!    cap's own rate of decrease (lambda |v|) within the deceleration the
//!    vehicle has; the margin m absorbs the PLC's lag and the pose noise.
//! 4. Target: over (s, d) in {+1, -1} x [-delta_max, delta_max] (27 angles and
//!    the unconstrained steepest descent argmin g), the one with the fastest
//!    guaranteed descent |g_w| |v| as if the wheel were already there:
//!    steepest descent over the admissible (v, delta) set, barrier included
//!    (turning harder lowers cos(delta) and raises the cap). Reversing counts
//!    half, and a reversal once begun lasts REVERSE_MIN_M of wheel travel;
//!    the target is kept while it scores 2/3 of the best. The wheel turns
//!    toward the target at the rate limit and the speed of step 1 is zero
//!    while the sweep still crosses non-descending angles: the vehicle
//!    stands and steers. These are multi-point turns: near a head-on
//!    obstacle, forward motion into it is barred by the barrier, and backing
//!    up while turning away descends V.
//! 5. Sample and hold: the set-point is held for a control period, and near
//!    the goal the gradient of Phi turns within millimetres; a command that
//!    no longer descends at the pose it leads to after one period is replaced
//!    by a stop. (The closed-loop test along the kinematics finds no increase
//!    of V at 1 ms resolution.)
//! 6. Speed reductions are applied at once (a stop in progress is never
//!    rate-limited); increases obey accel_max; a change of sign passes
//!    through a zero command.
//! 7. Stagnation: Phi falling by less than STAGNATION_PHI over STAGNATION_S
//!    is a local minimum of V (or a dither at a saddle under noise): stop and
//!    report blocked; the FSM's timeout replans (paper section 4.7).
//!
//! Reversing is blind (the LRF sees +-120 degrees ahead): the caller feeds
//! the remembered obstacles out of view ([`super::ObstacleMemory`]), and the
//! reversing speed is limited.
//!
//! Limits of (16) that bound what any descent law can do with it: the
//! repulsion of obstacle i, d ln(gamma_i), only beats the attraction
//! kappa d ln(q) within about rho / (2 kappa) of its disk, so a small kappa
//! repels early but lets distant obstacles stall the vehicle far from the
//! goal, a large one lets it close in head-on before turning; and B = prod
//! beta_i^2 keeps obstacle boundaries from being a level set of V (they are
//! not a maximum), which leaves local minima beside obstacles.

use super::nav::{NavVars, RHO_SINGULAR_M};
use super::{Command, ControlParams, Limiter, Pose2, finite, pose_finite};
use serde::Serialize;
use shared::geometry::wrap;
use shared::model::kinematics;

/// Obstacles farther than this (beyond r + r_i) from both the vehicle and
/// the straight line to the goal are left out of (16).
pub const RELEVANT_M: f64 = 1.0;

/// The obstacles the law puts into (16): those near the vehicle or near the
/// straight way to the goal. Every disk enters G and B as a factor, so the
/// walls of an aisle (rows of disks to the laser, metres to the side) flatten
/// V along the aisle into local minima that have nothing to do with the
/// obstacle in the way: with them, a box beside the way of a 7 m aisle
/// stalled the descent in every layout tried; without them it is passed.
/// The set changes as the vehicle moves, as the scan's set always does
/// (obstacles come into range and view); between changes dV/dt <= 0 holds as
/// derived, and the barrier guards every disk near the vehicle.
pub fn relevant_obstacles(
    p: &ControlParams,
    pose: Pose2,
    goal: Pose2,
    obstacles: &[Obstacle],
) -> Vec<Obstacle> {
    let way = [pose.x, pose.y, goal.x, goal.y];
    obstacles
        .iter()
        .filter(|o| {
            let reach = p.radius_m + o.r_m + RELEVANT_M;
            (o.x_m - pose.x).hypot(o.y_m - pose.y) < reach
                || shared::geometry::point_segment(o.x_m, o.y_m, &way) < reach
        })
        .copied()
        .collect()
}

/// An obstacle disk (x_i, y_i, r_i).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Obstacle {
    pub x_m: f64,
    pub y_m: f64,
    pub r_m: f64,
}

/// V and its derivatives along the two motion primitives at a pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VGradient {
    pub v: f64,
    /// dV/ds: O_b moving along the heading at unit speed, theta fixed.
    pub ds: f64,
    /// dV/dtheta at a fixed position.
    pub dtheta: f64,
    /// The same derivatives of Phi = kappa ln(q) - ln(G + B) = -ln(r). V is a
    /// strictly increasing function of Phi, so dV and dPhi have the same sign
    /// everywhere; far from the goal V is within 1e-30 of 1/2 and its own
    /// gradient is useless as a direction, Phi's is well scaled.
    pub log_ds: f64,
    pub log_dtheta: f64,
    /// Phi itself (-infinity at the goal).
    pub log_v: f64,
}

/// Eq. (16) for one goal and one obstacle set.
#[derive(Debug, Clone, Copy)]
pub struct NavigationFunction<'a> {
    pub goal: Pose2,
    pub obstacles: &'a [Obstacle],
    /// r: the vehicle's disk about O_b.
    pub radius_m: f64,
    pub kappa: f64,
}

impl NavigationFunction<'_> {
    /// Eq. (16); None inside an obstacle disk or for non-finite input.
    pub fn value(&self, pose: Pose2) -> Option<f64> {
        self.gradient(pose).map(|g| g.v)
    }

    pub fn gradient(&self, pose: Pose2) -> Option<VGradient> {
        if !pose_finite(&pose) || !pose_finite(&self.goal) {
            return None;
        }
        let n = NavVars::new(pose, self.goal);
        let rho = n.rho.max(RHO_SINGULAR_M);
        let (sa, ca) = n.alpha.sin_cos();
        let q = n.rho * n.rho + n.alpha * n.alpha + n.phi * n.phi;
        let q_s = -2.0 * n.rho * ca + 2.0 * (n.alpha - n.phi) * sa / rho;
        let q_th = -2.0 * n.alpha;
        let mut g = 1.0;
        let mut g_s_over_g = 0.0;
        let k = self.obstacles.len();
        let mut betas = [0.0f64; 64];
        let mut beta_s = [0.0f64; 64];
        let mut heap_b: Vec<f64>;
        let mut heap_bs: Vec<f64>;
        let (betas, beta_s): (&mut [f64], &mut [f64]) = if k <= 64 {
            (&mut betas[..k], &mut beta_s[..k])
        } else {
            heap_b = vec![0.0; k];
            heap_bs = vec![0.0; k];
            (&mut heap_b[..], &mut heap_bs[..])
        };
        for (i, o) in self.obstacles.iter().enumerate() {
            if !finite(&[o.x_m, o.y_m, o.r_m]) {
                return None;
            }
            let (dx, dy) = (o.x_m - pose.x, o.y_m - pose.y);
            let rho_i = dx.hypot(dy);
            let rr = self.radius_m + o.r_m;
            let gamma = rho_i * rho_i - rr * rr;
            if gamma.is_nan() || gamma <= 0.0 {
                return None;
            }
            let beta = wrap(dy.atan2(dx) - pose.theta);
            g *= gamma;
            g_s_over_g += -2.0 * rho_i * beta.cos() / gamma;
            betas[i] = beta;
            beta_s[i] = beta.sin() / rho_i;
        }
        let g_s = g * g_s_over_g;
        // B and its derivatives with products that leave one factor out
        // (a beta may be exactly 0).
        let mut b = 1.0;
        let mut b_s = 0.0;
        let mut b_th = 0.0;
        for i in 0..k {
            b *= betas[i] * betas[i];
            let mut others = 1.0;
            for (j, bj) in betas.iter().enumerate() {
                if j != i {
                    others *= bj * bj;
                }
            }
            b_s += 2.0 * betas[i] * beta_s[i] * others;
            b_th += -2.0 * betas[i] * others;
        }
        // (16) rewritten with r = (G + B) / q^kappa as V = 1/2 (1 + r)^(-1/kappa),
        // evaluated in logarithms: q^kappa under- or overflows for the large
        // kappa that several obstacles need, the value is the same.
        let gb = g + b;
        if !(gb > 0.0 && gb.is_finite()) {
            return None;
        }
        let kappa = self.kappa;
        if q <= 0.0 {
            return Some(VGradient {
                v: 0.0,
                ds: 0.0,
                dtheta: 0.0,
                log_ds: 0.0,
                log_dtheta: 0.0,
                log_v: f64::NEG_INFINITY,
            });
        }
        let lnq = q.ln();
        let ln_r = gb.ln() - kappa * lnq;
        let ln_1p_r = softplus(ln_r);
        let v = 0.5 * (-ln_1p_r / kappa).exp();
        let sigma = logistic(ln_r);
        let v_over_q = 0.5 * (-lnq - ln_1p_r / kappa).exp();
        // dV = -(V / kappa) sigma d(G + B) / (G + B) + sigma (V / q) dq.
        let ds = -(v / kappa) * sigma * (g_s + b_s) / gb + sigma * v_over_q * q_s;
        let dtheta = -(v / kappa) * sigma * b_th / gb + sigma * v_over_q * q_th;
        let log_ds = kappa * q_s / q - (g_s + b_s) / gb;
        let log_dtheta = kappa * q_th / q - b_th / gb;
        let out = VGradient {
            v,
            ds,
            dtheta,
            log_ds,
            log_dtheta,
            log_v: -ln_r,
        };
        finite(&[v, ds, dtheta, log_ds, log_dtheta]).then_some(out)
    }
}

/// What one step of collision avoidance decided.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AvoidOutput {
    pub command: Command,
    /// Eq. (16) at the estimated pose with the obstacles used (None: undefined).
    pub v_value: Option<f64>,
    /// The via point is within via_tolerance_m (VP).
    pub reached: bool,
    /// Stopped with the via point not reached: no admissible descent
    /// (local minimum), or inside an obstacle disk.
    pub blocked: bool,
    /// The barrier capped the speed.
    pub barrier_active: bool,
    pub distance_m: f64,
    pub invalid_input: bool,
}

/// ln(1 + e^x) without overflow.
fn softplus(x: f64) -> f64 {
    if x > 30.0 {
        x + (-x).exp()
    } else {
        x.exp().ln_1p()
    }
}

/// 1 / (1 + e^-x) without overflow.
fn logistic(x: f64) -> f64 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// g(delta) = a cos(delta) - b sin(delta).
fn g_of(a: f64, b: f64, d: f64) -> f64 {
    a * d.cos() - b * d.sin()
}

/// (argmin, max) of g over [lo, hi] (|lo|, |hi| < pi/2).
fn g_extremes(a: f64, b: f64, lo: f64, hi: f64) -> (f64, f64) {
    let psi = b.atan2(a);
    let d_min = wrap(std::f64::consts::PI - psi);
    let d_max = wrap(-psi);
    let arg_min = if (lo..=hi).contains(&d_min) {
        d_min
    } else if g_of(a, b, lo) <= g_of(a, b, hi) {
        lo
    } else {
        hi
    };
    let max = if (lo..=hi).contains(&d_max) {
        a.hypot(b)
    } else {
        g_of(a, b, lo).max(g_of(a, b, hi))
    };
    (arg_min, max)
}

/// Steering targets tried per step over [-delta_max, delta_max].
const TARGETS: usize = 27;
/// Reversing speed limit: the LRF does not see behind the vehicle, so a
/// reversal only backs into space it came through (and the remembered
/// obstacles), slowly.
pub const REVERSE_MAX_MPS: f64 = 0.3;
/// A reversal lasts at least this far (wheel travel; at full lock about 30
/// degrees of rotation) before forward driving resumes: no chattering
/// between the two at a local minimum of the forward motions.
pub const REVERSE_MIN_M: f64 = 0.6;

/// Stagnation: Phi decreasing by less than this over STAGNATION_S seconds of
/// driving is a local minimum of V (or a dither around a saddle under pose
/// noise): the law stops and reports blocked, for the FSM to replan.
pub const STAGNATION_PHI: f64 = 0.05;
pub const STAGNATION_S: f64 = 8.0;

/// One steering candidate: its speed and how fast V descends with it.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    /// Speed magnitude before the dead-band rule, barrier-capped, >= 0.
    speed: f64,
    capped: bool,
    /// A lower bound of -dV/dt (in Phi's scale) over the steering sweep, >= 0.
    descent: f64,
}

#[derive(Debug, Clone)]
pub struct CollisionAvoidance {
    goal: Pose2,
    reached: bool,
    /// +1 forward, -1 reversing.
    sign: f64,
    /// The steering angle the law is turning the wheel to.
    target: f64,
    reversed_m: f64,
    /// Phi at the start of the current stagnation window, and its age.
    window_phi: f64,
    window_s: f64,
    /// Phi when stagnation stopped the vehicle.
    stalled_at: Option<f64>,
    limiter: Limiter,
}

impl CollisionAvoidance {
    /// Speed and descent for driving with sign `s` and steering set-point
    /// `d`: the steering sweeps from `measured` to `d` during the next
    /// period, so the guaranteed descent uses the worst g on that interval
    /// (g+ = max g forward, g- = min g reversing) and the barrier the
    /// largest cos(delta).
    #[allow(clippy::too_many_arguments)]
    fn candidate(
        p: &ControlParams,
        pose: Pose2,
        (a, b, r): (f64, f64, f64),
        v_nom: f64,
        s: f64,
        measured: f64,
        d: f64,
        obstacles: &[Obstacle],
    ) -> Candidate {
        let (lo, hi) = (measured.min(d), measured.max(d));
        let (_, g_max) = g_extremes(a, b, lo, hi);
        let (_, g_min_neg) = g_extremes(-a, -b, lo, hi);
        // dV/dt = v g: forward needs every g < 0, reversing every g > 0.
        let worst = if s > 0.0 { -g_max } else { -g_min_neg };
        let mut speed = if worst > 0.0 { v_nom * worst / r } else { 0.0 };
        let cos_d = if lo <= 0.0 && hi >= 0.0 {
            1.0
        } else {
            lo.abs().min(hi.abs()).cos()
        };
        let mut cap = f64::INFINITY;
        for o in obstacles {
            let (dx, dy) = (o.x_m - pose.x, o.y_m - pose.y);
            let rho_i = dx.hypot(dy);
            // gamma_i' = -2 rho_i cos(beta_i) v cos(delta): closing when > 0 here.
            let c = s * (dy.atan2(dx) - pose.theta).cos() * cos_d;
            if c > 0.0 {
                let rr = p.radius_m + o.r_m + p.avoid_margin_m;
                cap = cap.min(
                    (p.avoid_lambda_per_s * (rho_i * rho_i - rr * rr) / (2.0 * rho_i * c)).max(0.0),
                );
            }
        }
        let capped = cap < speed;
        speed = speed.min(cap);
        // What will be executed: below the dead band the vehicle would not
        // move at all; it is raised to v_min (a positive time scaling) if
        // the barrier allows, else it stops.
        if speed > 0.0 && speed < p.v_min_mps {
            speed = if cap >= p.v_min_mps { p.v_min_mps } else { 0.0 };
        }
        Candidate {
            speed,
            capped,
            descent: worst.max(0.0) * speed,
        }
    }

    pub fn new(goal: Pose2) -> Self {
        Self {
            goal,
            reached: false,
            sign: 1.0,
            target: 0.0,
            reversed_m: 0.0,
            window_phi: f64::INFINITY,
            window_s: 0.0,
            stalled_at: None,
            limiter: Limiter::new(),
        }
    }

    pub fn goal(&self) -> Pose2 {
        self.goal
    }

    pub fn set_goal(&mut self, goal: Pose2) {
        self.goal = goal;
        self.reached = false;
        self.sign = 1.0;
        self.target = 0.0;
        self.reversed_m = 0.0;
        self.window_phi = f64::INFINITY;
        self.window_s = 0.0;
        self.stalled_at = None;
    }

    pub fn limiter_mut(&mut self) -> &mut Limiter {
        &mut self.limiter
    }

    pub fn navigation_function<'a>(
        &self,
        p: &ControlParams,
        obstacles: &'a [Obstacle],
    ) -> NavigationFunction<'a> {
        NavigationFunction {
            goal: self.goal,
            obstacles,
            radius_m: p.radius_m,
            kappa: p.kappa,
        }
    }

    /// One step. `measured_steer`: the PLC's steering angle (resource/vehicle),
    /// else the previous set-point is assumed reached.
    pub fn step(
        &mut self,
        p: &ControlParams,
        pose: Pose2,
        measured_steer: Option<f64>,
        obstacles: &[Obstacle],
        dt: f64,
    ) -> AvoidOutput {
        let relevant = relevant_obstacles(p, pose, self.goal, obstacles);
        let obstacles = relevant.as_slice();
        let dt = if dt.is_finite() && dt > 0.0 {
            dt
        } else {
            p.period_s
        };
        let mut out = AvoidOutput {
            command: Command::ZERO,
            v_value: None,
            reached: self.reached,
            blocked: false,
            barrier_active: false,
            distance_m: f64::NAN,
            invalid_input: false,
        };
        if !pose_finite(&pose) || !pose_finite(&self.goal) {
            out.invalid_input = true;
            out.command = self.limiter.stop(p, dt);
            return out;
        }
        let n = NavVars::new(pose, self.goal);
        out.distance_m = n.rho;
        if n.rho < p.via_tolerance_m {
            self.reached = true;
        }
        out.reached = self.reached;
        let nf = self.navigation_function(p, obstacles);
        let grad = nf.gradient(pose);
        out.v_value = grad.map(|g| g.v);
        if self.reached {
            out.command = self.limiter.stop(p, dt);
            return out;
        }
        let Some(grad) = grad else {
            out.blocked = true;
            out.command = self.limiter.stop(p, dt);
            return out;
        };
        // Stagnation (see STAGNATION_PHI); released when Phi has dropped
        // since (the obstacles changed), or by a new goal.
        let phi = grad.log_v;
        if let Some(at) = self.stalled_at {
            if phi < at - STAGNATION_PHI {
                self.stalled_at = None;
                self.window_phi = phi;
                self.window_s = 0.0;
            } else {
                out.blocked = true;
                out.command = self.limiter.stop(p, dt);
                return out;
            }
        }
        if phi < self.window_phi - STAGNATION_PHI {
            self.window_phi = phi;
            self.window_s = 0.0;
        } else {
            self.window_s += dt;
            if self.window_s > STAGNATION_S {
                self.stalled_at = Some(phi);
                out.blocked = true;
                out.command = self.limiter.stop(p, dt);
                return out;
            }
        }
        // Directions from Phi (same sign as dV, usable scale).
        let a = grad.log_ds;
        let b = grad.log_dtheta / p.wheelbase_m;
        let r = a.hypot(b);
        if r.is_nan() || r <= 1e-12 {
            out.blocked = true;
            out.command = self.limiter.stop(p, dt);
            return out;
        }
        let prev = self.limiter.previous();
        let measured = measured_steer
            .filter(|s| s.is_finite())
            .unwrap_or(prev.steer_rad)
            .clamp(-p.steer_max_rad, p.steer_max_rad);
        let window = self.limiter.steer_window(p, dt);
        let v_fwd = (p.gains.k_v1() * n.rho).clamp(p.v_min_mps, p.v_max_mps);
        let v_rev = v_fwd.min(REVERSE_MAX_MPS);
        let abr = (a, b, r);
        let nominal = |sg: f64| if sg > 0.0 { v_fwd } else { v_rev };
        // 1. Target: the (sign, steering) anywhere in the admissible set with
        // the fastest descent -g v, v capped by the barrier, as if the wheel
        // were already there. Reversing counts half (the LRF looks forward),
        // except to finish a reversal of REVERSE_MIN_M. Hysteresis: the
        // current target is kept while it scores at least 2/3 of the best.
        if self.sign < 0.0 {
            self.reversed_m += prev.v_mps.abs() * dt;
        }
        let finishing = self.sign < 0.0 && self.reversed_m < REVERSE_MIN_M;
        let weight = |sg: f64| if sg < 0.0 && !finishing { 0.5 } else { 1.0 };
        let mut best = (0.0, self.sign, self.target);
        for sg in [1.0, -1.0] {
            let (aa, bb) = if sg > 0.0 { (a, b) } else { (-a, -b) };
            let (d_star, _) = g_extremes(aa, bb, -p.steer_max_rad, p.steer_max_rad);
            for k in 0..=TARGETS {
                let d = if k == TARGETS {
                    d_star
                } else {
                    -p.steer_max_rad + 2.0 * p.steer_max_rad * k as f64 / (TARGETS - 1) as f64
                };
                let c = Self::candidate(p, pose, abr, nominal(sg), sg, d, d, obstacles);
                let score = c.descent * weight(sg);
                if score > best.0 {
                    best = (score, sg, d);
                }
            }
        }
        let current = Self::candidate(
            p,
            pose,
            abr,
            nominal(self.sign),
            self.sign,
            self.target,
            self.target,
            obstacles,
        );
        let current_score = current.descent * weight(self.sign);
        let keep = if finishing {
            current_score > 0.0
        } else {
            current_score > 0.0 && current_score >= 2.0 / 3.0 * best.0
        };
        if !keep {
            if best.1 != self.sign {
                self.reversed_m = 0.0;
            }
            self.sign = best.1;
            self.target = best.2;
        }
        // 2. Steering toward the target at the rate limit; 3. the speed the
        // sweep from the measured angle to the new set-point allows (zero
        // while the wheel is still where the motion would not descend: the
        // vehicle stands and steers).
        let steer = self.target.clamp(window.0, window.1);
        let c = Self::candidate(
            p,
            pose,
            abr,
            nominal(self.sign),
            self.sign,
            measured,
            steer,
            obstacles,
        );
        out.barrier_active = c.capped;
        out.blocked = best.0 <= 0.0;
        let mut speed = if out.blocked { 0.0 } else { c.speed };
        if !speed.is_finite() {
            speed = 0.0;
        }
        // The set-point is held for a period: it must still descend where the
        // vehicle will be at its end (near the goal the gradient of Phi turns
        // within millimetres, and a speed raised to the dead band's floor
        // would otherwise climb V for the rest of the period).
        if speed > 0.0 {
            let v = self.sign * speed;
            let (dx, dy, dth) = kinematics(pose.theta, v, steer, p.wheelbase_m);
            let end = Pose2::new(pose.x + dx * dt, pose.y + dy * dt, pose.theta + dth * dt);
            let descends = nf.gradient(end).is_some_and(|g| {
                let ge = g.log_ds * steer.cos() - g.log_dtheta / p.wheelbase_m * steer.sin();
                v * ge < 0.0
            });
            if !descends {
                speed = 0.0;
            }
        }
        let v = self.sign * speed;
        out.command = if v * prev.v_mps < 0.0 {
            self.limiter.reset(Command {
                v_mps: 0.0,
                steer_rad: steer,
            });
            self.limiter.previous()
        } else if v.abs() <= prev.v_mps.abs() {
            self.limiter.reset(Command {
                v_mps: v,
                steer_rad: steer,
            });
            self.limiter.previous()
        } else {
            self.limiter.apply(
                Command {
                    v_mps: v,
                    steer_rad: steer,
                },
                p,
                dt,
            )
        };
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::testutil::params;
    use shared::model::kinematics;

    fn obstacles() -> Vec<Obstacle> {
        vec![
            Obstacle {
                x_m: 3.0,
                y_m: 0.2,
                r_m: 0.4,
            },
            Obstacle {
                x_m: 5.0,
                y_m: -1.5,
                r_m: 0.3,
            },
            Obstacle {
                x_m: 1.0,
                y_m: 2.5,
                r_m: 0.5,
            },
        ]
    }

    /// The closed-form derivatives agree with finite differences of (16).
    #[test]
    fn gradient_matches_finite_differences() {
        let obs = obstacles();
        let nf = NavigationFunction {
            goal: Pose2::new(8.0, 0.5, 0.3),
            obstacles: &obs,
            radius_m: 0.9,
            kappa: 2.0,
        };
        for &(x, y, th) in &[
            (0.0, 0.0, 0.1),
            (1.5, -0.8, 0.6),
            (4.0, 1.6, -0.4),
            (6.0, 0.0, 2.5),
        ] {
            let pose = Pose2::new(x, y, th);
            let g = nf.gradient(pose).unwrap();
            let h = 1e-6;
            let f = |p: Pose2| nf.value(p).unwrap();
            let ds = (f(Pose2::new(x + h * th.cos(), y + h * th.sin(), th))
                - f(Pose2::new(x - h * th.cos(), y - h * th.sin(), th)))
                / (2.0 * h);
            let dth = (f(Pose2::new(x, y, th + h)) - f(Pose2::new(x, y, th - h))) / (2.0 * h);
            assert!(
                (g.ds - ds).abs() < 1e-6 * (1.0 + ds.abs()),
                "ds {} vs {ds} at {pose:?}",
                g.ds
            );
            assert!(
                (g.dtheta - dth).abs() < 1e-6 * (1.0 + dth.abs()),
                "dth {} vs {dth}",
                g.dtheta
            );
            // dV/dt = v (a cos(delta) - b sin(delta)) against the kinematics.
            for &(v, d) in &[(0.5, 0.3), (0.2, -1.0)] {
                let (vx, vy, w) = kinematics(th, v, d, 1.2);
                let dt = 1e-6;
                let num = (f(Pose2::new(x + vx * dt, y + vy * dt, th + w * dt)) - f(pose)) / dt;
                let ana = v * (g.ds * d.cos() - g.dtheta / 1.2 * d.sin());
                assert!((num - ana).abs() < 1e-5, "{num} vs {ana}");
            }
        }
    }

    /// The logarithmic evaluation is (16) as printed.
    #[test]
    fn value_is_eq_16_as_printed() {
        let obs = obstacles();
        for &kappa in &[1.0, 2.0, 5.0] {
            let goal = Pose2::new(8.0, 0.5, 0.3);
            let nf = NavigationFunction {
                goal,
                obstacles: &obs,
                radius_m: 0.9,
                kappa,
            };
            for &(x, y, th) in &[(0.0, 0.0, 0.1), (1.5, -0.8, 0.6), (7.5, 0.4, 0.2)] {
                let pose = Pose2::new(x, y, th);
                let n = NavVars::new(pose, goal);
                let q = n.rho * n.rho + n.phi * n.phi + n.alpha * n.alpha;
                let mut g = 1.0;
                let mut b = 1.0;
                for o in &obs {
                    let (dx, dy) = (o.x_m - x, o.y_m - y);
                    g *= dx * dx + dy * dy - (0.9 + o.r_m).powi(2);
                    b *= wrap(dy.atan2(dx) - th).powi(2);
                }
                let printed = 0.5 * q / (q.powf(kappa) + g + b).powf(1.0 / kappa);
                let v = nf.value(pose).unwrap();
                assert!(
                    (v - printed).abs() < 1e-12 * (1.0 + printed),
                    "{v} vs {printed}"
                );
            }
        }
    }

    #[test]
    fn large_kappa_stays_finite() {
        let obs = obstacles();
        let nf = NavigationFunction {
            goal: Pose2::new(8.0, 0.5, 0.3),
            obstacles: &obs,
            radius_m: 0.9,
            kappa: 60.0,
        };
        for &(x, y) in &[
            (-20.0, 0.0),
            (7.999_999, 0.5),
            (8.0, 0.500_000_1),
            (4.0, 1.5),
        ] {
            let g = nf.gradient(Pose2::new(x, y, 0.3)).unwrap();
            assert!(
                g.v.is_finite() && g.ds.is_finite() && g.dtheta.is_finite(),
                "{g:?}"
            );
        }
    }

    #[test]
    fn undefined_inside_a_disk_and_at_most_one_half() {
        let obs = obstacles();
        let nf = NavigationFunction {
            goal: Pose2::new(8.0, 0.5, 0.3),
            obstacles: &obs,
            radius_m: 0.9,
            kappa: 2.0,
        };
        assert!(nf.value(Pose2::new(3.0, 0.0, 0.0)).is_none());
        assert!(nf.value(Pose2::new(f64::NAN, 0.0, 0.0)).is_none());
        for i in 0..50 {
            let v = nf
                .value(Pose2::new(-3.0 + 0.2 * i as f64, -3.0, 0.1 * i as f64))
                .unwrap();
            assert!((0.0..=0.5).contains(&v));
        }
        assert!(nf.value(Pose2::new(8.0, 0.5, 0.3)).unwrap() < 1e-12);
    }

    /// The commanded (v, delta) never increases V along the kinematics, for
    /// random poses and obstacle sets: dV/dt <= 0 by construction.
    #[test]
    fn command_never_ascends() {
        use rand::{Rng, SeedableRng, rngs::StdRng};
        let p = params();
        let mut rng = StdRng::seed_from_u64(3);
        let mut moved = 0;
        for _ in 0..3000 {
            let goal = Pose2::new(
                rng.random_range(-5.0..5.0),
                rng.random_range(-5.0..5.0),
                rng.random_range(-3.0..3.0),
            );
            let obs: Vec<Obstacle> = (0..rng.random_range(0..5))
                .map(|_| Obstacle {
                    x_m: rng.random_range(-5.0..5.0),
                    y_m: rng.random_range(-5.0..5.0),
                    r_m: rng.random_range(0.1..0.6),
                })
                .collect();
            let pose = Pose2::new(
                rng.random_range(-5.0..5.0),
                rng.random_range(-5.0..5.0),
                rng.random_range(-3.0..3.0),
            );
            let mut ca = CollisionAvoidance::new(goal);
            let steer0 = rng.random_range(-p.steer_max_rad..p.steer_max_rad);
            ca.limiter_mut().reset(Command {
                v_mps: 0.3,
                steer_rad: steer0,
            });
            let o = ca.step(&p, pose, Some(steer0), &obs, p.period_s);
            assert!(o.command.is_finite() && o.command.v_mps.abs() <= p.v_max_mps);
            assert!(o.command.steer_rad.abs() <= p.steer_max_rad + 1e-12);
            // The law's own V: of the obstacles it takes into account.
            let obs = relevant_obstacles(&p, pose, goal, &obs);
            let nf = ca.navigation_function(&p, &obs);
            if let Some(g) = nf.gradient(pose) {
                let (a, b) = (g.ds, g.dtheta / p.wheelbase_m);
                // Phi's derivatives have the sign of V's.
                assert!(
                    g.ds * g.log_ds >= 0.0 && g.dtheta * g.log_dtheta >= 0.0,
                    "{g:?}"
                );
                // Every steering angle between the measured one and the set-point.
                for k in 0..=10 {
                    let d = steer0 + (o.command.steer_rad - steer0) * k as f64 / 10.0;
                    let vdot = o.command.v_mps * (a * d.cos() - b * d.sin());
                    assert!(vdot <= 1e-15, "dV/dt = {vdot} at {pose:?}");
                }
                moved += (o.command.v_mps > 0.0) as usize;
            } else {
                assert_eq!(o.command.v_mps, 0.0);
            }
        }
        assert!(
            moved > 500,
            "the law should move in most cases, moved {moved}"
        );
    }
}
