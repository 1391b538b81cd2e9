//! Collision avoidance: the navigation function (16) as printed, and a law
//! that goes round obstacles on the way by tracking the descent direction of
//! (16)'s attractive term, measured in free space, as a reference heading.
//! (The printed law (17)-(25) is incomplete: z, k_rho, k_{v,d} and k_alpha
//! are never defined and (23) lacks parentheses.)
//!
//! # The navigation function, eq. (16)
//!
//!   V = 1/2 q / (q^kappa + G + B)^(1/kappa),  q = rho^2 + phi^2 + alpha^2,
//!   G = prod gamma_i,  gamma_i = rho_i^2 - (r + r_i)^2,  B = prod beta_i^2,
//!   beta_i = atan2(y_i - y, x_i - x) - theta.
//!
//! [`NavigationFunction`] evaluates it as printed (in logarithms, so that a
//! large kappa neither under- nor overflows); the law reports it on
//! action/status but no longer descends it.
//!
//! # Why a descent of (16) stalls
//!
//! The previous law descended V over the admissible (v, delta) and never let
//! it rise. A truck moves along its heading only: dV/dt = v (a cos(delta) -
//! b sin(delta)) with a, b from the gradient of V. In front of an obstacle
//! on the way the attraction (through rho) points into the barrier (gamma_i)
//! and turning away raises the heading terms (alpha^2 + phi^2 grow as the
//! truck turns off the bearing to the goal, B as it turns toward another
//! obstacle), so no admissible motion descends and the law stood still 1.5-
//! 2.5 m before a disk on the way. That is Brockett's condition at work (no
//! smooth time-invariant feedback stabilises a nonholonomic vehicle to a
//! point), and overlapping inflated disks add true minima of (16) between
//! them: the world is no longer a sphere world.
//!
//! # The law: tracking the free-space descent direction
//!
//! The attractive terms of (16), rho^2 + alpha^2, are taken in the world the
//! vehicle can drive in ([`super::geodesic`]): rho becomes D, the length of
//! the shortest way to the via point for the vehicle's disk (cost raised
//! near obstacles so that the way keeps clearance), and alpha the angle e
//! from the heading to D's descent direction theta_d (taken as the bearing
//! of the point LOOKAHEAD_M down the way of steepest descent: in a corridor
//! the cost band makes D's gradient flip across the middle from cell to
//! cell, while the way runs along it). In the open they are
//! (16)'s own rho and alpha, and the law takes them exactly there (where
//! the straight way keeps the full clearance band, D = rho and theta_d is
//! the bearing; the grid's gradient is a cell's worth off near the via
//! point). D has no critical point other than the via point, is infinite
//! exactly where no way exists, and overlapping disks or a wall seen as a
//! row of disks are one wall to it. With u = v cos(delta) the speed of O_b
//! along its heading, (1)-(3) give
//!
//!   dD/dt = -u |grad D| cos(e),  |grad D| = 1 / F >= 1 (F the way's speed).
//!
//! 1. Sign of motion s (forward +1, reversing -1): forward while
//!    |e| < REVERSE_ON_RAD; reversing from there until |e| < REVERSE_OFF_RAD
//!    (after REVERSE_MIN_M of wheel travel); also reversing when the via
//!    point lies inside the circle the truck turns on at full lock (no
//!    forward arc reaches it), and, for a back-off, when the barrier bars
//!    forward motion with the wheel at its set-point and does not bar the
//!    reverse one.
//! 2. Steering: delta = -s atan(l c), clamped to the steering limit, with
//!    path curvature c = K_CURV e toward theta_d whichever way the truck
//!    moves (e decays over about 1 / K_CURV = 0.5 m of travel at any
//!    speed), or near the via point the pure-pursuit arc through it,
//!    c = 2 sin(e) / rho, when that turns harder (the via point is reached
//!    along an arc, not orbited; at full lock O_b turns on a 0.34 m radius).
//!    The side kept: from scans, the way round an obstacle is planned
//!    through space not yet seen, and every scan that shows more of the side
//!    the truck turns to lengthens that way, so D's descent flipped from side
//!    to side (the truck stood to swing its wheel at each flip, and the
//!    stall detector ended it in front of a ring whose gap was behind). A
//!    descent that turns more than SIDE_FLIP_RAD from the last reference
//!    heading is taken only when the way on the old side (D's descent from
//!    LOOKAHEAD_M along the last heading) is longer by more than SIDE_TIE_M;
//!    else the reference heading stays on the old side. Only forward: a
//!    reversal or a back-off (1.) follows D's own descent. Progress (the
//!    stall detector's W) is still measured against D's own descent, at the
//!    truck as at the record (had it counted the side kept, a ring without
//!    a way was circled until the run's end instead of reported blocked).
//! 3. Speed: |v| = v_nom max(s cos(e), C_TURN) f_wheel (a back-off at
//!    v_nom), v_nom = min(K_APPROACH rho, v_max) (reversing at most
//!    REVERSE_MAX_MPS), f_wheel falling from 1 to 0 as the wheel is 0.15 to
//!    0.65 rad from its set-point (stand and steer); then capped by the
//!    protective field ([`FieldAhead`]) and by the barrier, and raised to
//!    the drive's dead band v_min where the barrier allows.
//!
//!    The field cap. The barrier keeps the disk (O_b, r) out of r_i + m,
//!    but the truck is longer than its disk: the fork's tips are 1.35 m
//!    ahead of O_b, and the action process's protective field reaches the
//!    stopping distance at the commanded speed beyond them (at least
//!    field_margin_m + field_side_m, 1.6 m from O_b at standstill). Where
//!    the law drives toward an obstacle the barrier lets it near (a via
//!    point 1.55 m inside a ring of disks) the field stopped the truck at
//!    speed and held it, and the law reported blocked 0.15-0.16 m from the
//!    via point. The law now asks for no more than the largest speed whose
//!    field (the same geometry, reaction time and scan points as the
//!    protection's, along the arc of its own command) stays FIELD_BUFFER_M
//!    short of the first point it would take in: it arrives at what the
//!    field lets through at v_min instead of at v = rho. The cap never goes
//!    below v_min: below that the field itself decides, as before.
//!
//! What it guarantees:
//! * No collision. The protective field is applied after the law as
//!   before (the field cap only lowers the speed the law asks for, so the
//!   field sees a shorter sweep, never a longer one, and still stops the
//!   truck for what enters it). The barrier caps |v| so that gamma~_i = rho_i^2 -
//!   (r + r_i + m)^2 obeys gamma~_i' >= -lambda gamma~_i for every obstacle
//!   given: gamma_i' = -2 rho_i cos(beta_i) v cos(delta), so the cap
//!   s cos(delta) cos(beta_i) |v| <= lambda gamma~_i / (2 rho_i), with
//!   cos(delta) the largest over the wheel's sweep in the next period,
//!   keeps gamma~_i positive: O_b stays more than r + r_i + m from every
//!   centre, the disk (O_b, r) outside r_i + m, at every step that starts
//!   so. lambda <= accel_max / v_max keeps the cap followable; m absorbs the
//!   PLC's lag and the pose noise.
//! * D does not rise while the truck goes the way of the descent
//!   (s cos(e) >= 0 gives dD/dt <= 0). While the side is kept the truck
//!   goes the way of the old side's descent: that way's length falls, and
//!   D (the shorter way) may rise, by at most SIDE_TIE_M, since the old way
//!   is kept only while it is at most that much longer; a side is changed
//!   only for a way shorter by SIDE_TIE_M, so the side cannot chatter.
//!   Otherwise D rises in two bounded cases: a
//!   forward turn with pi/2 < |e| < REVERSE_ON_RAD, where the turn is at
//!   full lock and O_b travels R_min |de| (R_min = l / tan(delta_max) =
//!   0.34 m) until e is back under pi/2, so D rises by at most |grad D|
//!   R_min (REVERSE_ON_RAD - pi/2) sin(REVERSE_ON_RAD - pi/2), about 1 cm
//!   in the open; and a back-off or a reversal out of the turning circle, at
//!   most REVERSE_MAX_M of travel. V of (16) itself
//!   is not monotone: its heading terms alpha^2 + phi^2 and B rise while the
//!   truck turns to theta_d (the rise is bounded: V <= 1/2, and at a fixed
//!   position V only moves between its values for alpha^2 + phi^2 = 0 and
//!   2 pi^2).
//! * Convergence. D is finite and decreasing along the way it measures, its
//!   only minimum is the via point, and while the truck descends, D falls at
//!   |u| |grad D| |cos(e)| with e decaying over distance, so the truck
//!   follows a way of decreasing D to the via point wherever one exists.
//!   The starts that do not converge lie on the ridges where two ways round
//!   an obstacle tie, a set of measure zero; there D is not differentiable
//!   and the law takes the lowest neighbouring node, so the truck leaves a
//!   ridge at once rather than creeping along it as along the stable
//!   manifold of a saddle of (16). What the argument does not cover is the
//!   truck's own geometry: a way narrower than the barrier's margin or too
//!   tight for its turning circle is a way on the grid the truck cannot
//!   take; the stall detector reports it.
//! * Dead ends. D infinite at the vehicle (no way in what is known) is
//!   reported blocked at once. Otherwise progress is a new record low of
//!   the way left W = D + W_TURN_M |e| (by STALL_W_M, less near the via
//!   point; the record pose is re-evaluated with the current obstacles,
//!   which change with every scan): turning toward theta_d at full lock
//!   lowers W even while D rises. STALL_S without a record (not counting
//!   the time the truck stands while the wheel swings, at most STALL_S;
//!   STALL_MANOEUVRE_S during a back-off) stops the truck and reports
//!   blocked. A true dead end costs 2 s, and the FSM's TO replans at once.
//!
//! Reversing is blind (the LRF sees +-120 degrees ahead). The law assumes
//! that the obstacles it is given include the remembered ones out of view
//! ([`super::ObstacleMemory`]) and that the disk (O_b, r) covers what backs
//! into them; it limits reversing to REVERSE_MAX_MPS and a back-off to
//! REVERSE_MAX_M of travel. Refusing to reverse into space never seen is
//! the action process's rear protection.

use super::geodesic::Geodesic;
use super::nav::{NavVars, RHO_SINGULAR_M};
use super::{Command, ControlParams, Limiter, Pose2, finite, pose_finite};
use crate::protective::field::FieldParams;
use serde::Serialize;
use shared::geometry::wrap;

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

/// D and its descent heading at `pose`. Where the straight way to the via
/// point keeps the full clearance of the way's cost band, D is rho and its
/// descent the bearing: taken exactly (the grid's gradient is a cell's
/// worth off near the goal).
fn way_left(
    p: &ControlParams,
    g: &Geodesic,
    obstacles: &[Obstacle],
    pose: Pose2,
    goal: Pose2,
) -> (f64, Option<f64>) {
    let seg = [pose.x, pose.y, goal.x, goal.y];
    let open = obstacles.iter().all(|o| {
        !finite(&[o.x_m, o.y_m, o.r_m])
            || shared::geometry::point_segment(o.x_m, o.y_m, &seg)
                > p.radius_m + o.r_m + p.avoid_margin_m + super::geodesic::SOFT_BAND_M
    });
    if open {
        let rho = (goal.x - pose.x).hypot(goal.y - pose.y);
        (rho, Some((goal.y - pose.y).atan2(goal.x - pose.x)))
    } else {
        let h = g
            .lookahead(pose.x, pose.y, LOOKAHEAD_M)
            .map(|(x, y)| (y - pose.y).atan2(x - pose.x));
        (g.distance(pose.x, pose.y), h)
    }
}

/// The reference heading points at the point LOOKAHEAD_M down the way of
/// steepest descent of D: in a corridor the way's cost band makes D's
/// gradient flip across the corridor's middle from cell to cell, while the
/// way itself runs along it.
pub const LOOKAHEAD_M: f64 = 0.8;

/// Is the via point inside the circle the truck turns on at full lock on
/// its side (by more than the via tolerance)? No forward arc gets there;
/// backing up while turning toward it does.
fn inside_turn(p: &ControlParams, pose: Pose2, goal: Pose2) -> bool {
    let r_min = p.wheelbase_m / p.steer_max_rad.tan().max(1e-6);
    let (gx, gy) = pose.to_local(goal.x, goal.y);
    let side = if gy >= 0.0 { 1.0 } else { -1.0 };
    gx.hypot(gy - side * r_min) < r_min - p.via_tolerance_m
}

/// What one step of collision avoidance decided.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AvoidOutput {
    pub command: Command,
    /// Eq. (16) at the estimated pose with the obstacles used (None: undefined).
    pub v_value: Option<f64>,
    /// The via point is within via_tolerance_m (VP).
    pub reached: bool,
    /// Stopped with the via point not reached: no progress for STALL_S
    /// (a dead end, a minimum of the potential), or inside an obstacle disk.
    pub blocked: bool,
    /// The barrier capped the speed.
    pub barrier_active: bool,
    /// Driving backwards (a reversal toward the reference heading, or a back-off).
    pub reversing: bool,
    pub distance_m: f64,
    pub invalid_input: bool,
    /// The protective field's speed lowered the speed ([`FieldAhead`]).
    pub field_capped: bool,
}

/// The protective field the action process applies to the law's command
/// ([`crate::protective`]) and the scan it checks: the law asks for no more
/// speed than the field at that speed leaves clear (module docs, 3.).
#[derive(Debug, Clone, PartialEq)]
pub struct FieldAhead {
    pub params: FieldParams,
    /// The protection's reaction time now (its laser period, a control
    /// period and a bridge cycle).
    pub reaction_s: f64,
    /// World points of the newest scan, as the field sees them (not the
    /// disks: those enclose what is seen with a margin, and a cap from them
    /// would slow the truck where the field lets it pass).
    pub points: Vec<(f64, f64)>,
}

/// The law's field cap keeps the stopping distance this much short of the
/// first obstacle it would bring into the field: the protection takes the
/// larger of the commanded and the measured speed, and the measured one
/// lags a falling command by the PLC's loop and the bridge's cycle.
pub const FIELD_BUFFER_M: f64 = 0.05;

/// Path curvature per radian of heading error (1/m): e decays over ~0.5 m.
pub const K_CURV: f64 = 2.0;
/// Speed toward the via point: min(K_APPROACH rho, v_max) (1/s). A via point
/// is passed through, not parked at: full speed until 0.8 m before it.
pub const K_APPROACH: f64 = 1.0;
/// Speed factor while turning with the descent direction behind the wheel's
/// direction of travel: enough for the turn to go on (Psi may rise, see the
/// module docs).
pub const C_TURN: f64 = 0.75;
/// A reversal starts when the descent direction is this far from the heading.
pub const REVERSE_ON_RAD: f64 = 1.75; // 100 deg
/// ... and ends once it is within this (and REVERSE_MIN_M was driven).
pub const REVERSE_OFF_RAD: f64 = 1.31; // 75 deg
/// Reversing speed limit: the LRF does not see behind the vehicle, so a
/// reversal only backs into space it came through (and the remembered
/// obstacles), slowly.
pub const REVERSE_MAX_MPS: f64 = 0.3;
/// A reversal lasts at least this far (wheel travel): no chattering between
/// the two directions.
pub const REVERSE_MIN_M: f64 = 0.3;
/// A reversal ends after this far (wheel travel): it is blind.
pub const REVERSE_MAX_M: f64 = 1.5;
/// The wheel this far (rad) from its set-point or more: full speed...
const WHEEL_FREE_RAD: f64 = 0.15;
/// ... down to zero this much farther.
const WHEEL_BAND_RAD: f64 = 0.5;

/// Stall detection (see the module docs): no new record of the way left,
/// W = D + W_TURN_M |e|, for STALL_S (STALL_MANOEUVRE_S during a back-off)
/// is a stall.
pub const STALL_S: f64 = 2.0;
pub const STALL_MANOEUVRE_S: f64 = 8.0;
/// A new record of W must be this much lower.
pub const STALL_W_M: f64 = 0.05;
/// Weight of the heading error in W: twice the travel a turn at full lock
/// needs (R_min = l / tan(delta_max) = 0.34 m per radian), so that turning
/// toward theta_d lowers W even while D rises (dW = -ds (cos(e) + 2) at
/// full lock).
pub const W_TURN_M: f64 = 0.7;
/// The grid of D is rebuilt when an obstacle moved or changed by more than
/// this (scan noise moves a disk by millimetres each scan).
pub const REBUILD_TOL_M: f64 = 0.05;

#[derive(Debug, Clone)]
pub struct CollisionAvoidance {
    goal: Pose2,
    reached: bool,
    /// +1 forward, -1 reversing.
    sign: f64,
    /// Wheel travel since the current reversal began.
    reversed_m: f64,
    /// The reversal is a back-off (forward barred), not a turn toward theta_d.
    backing_off: bool,
    /// Time since the start of the episode.
    t_s: f64,
    /// The pose with the lowest W so far, and when it was set.
    record: Option<(Pose2, f64)>,
    /// The wheel was still turning to a set-point far from it at the last
    /// step (the truck stands and steers), and for how long since the record.
    steering: bool,
    steer_pause_s: f64,
    /// D when a stall stopped the vehicle (released when D at the pose
    /// falls below it: the world changed).
    stalled_at: Option<f64>,
    geodesic: Option<Geodesic>,
    limiter: Limiter,
    field: Option<FieldAhead>,
    /// The reference heading of the last step (the side kept).
    heading: Option<f64>,
}

/// The side kept ([`CollisionAvoidance`]'s hysteresis, module docs 2.): a
/// new reference heading this far from the last one is a change of side...
pub const SIDE_FLIP_RAD: f64 = 1.0;
/// ... taken only when the way on the old side, from LOOKAHEAD_M along the
/// last heading, is longer than the new one by more than this.
pub const SIDE_TIE_M: f64 = 1.0;

impl CollisionAvoidance {
    pub fn new(goal: Pose2) -> Self {
        Self {
            goal,
            reached: false,
            sign: 1.0,
            reversed_m: 0.0,
            backing_off: false,
            t_s: 0.0,
            record: None,
            steering: false,
            steer_pause_s: 0.0,
            stalled_at: None,
            geodesic: None,
            limiter: Limiter::new(),
            field: None,
            heading: None,
        }
    }

    pub fn goal(&self) -> Pose2 {
        self.goal
    }

    pub fn set_goal(&mut self, goal: Pose2) {
        let (limiter, field) = (self.limiter.clone(), self.field.take());
        *self = Self::new(goal);
        self.limiter = limiter;
        self.field = field;
    }

    /// The protective field the command will meet (None: the law alone,
    /// no field cap).
    pub fn set_field(&mut self, field: Option<FieldAhead>) {
        self.field = field;
    }

    pub fn limiter_mut(&mut self) -> &mut Limiter {
        &mut self.limiter
    }

    /// Eq. (16) as printed for this goal.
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

    /// The free-space distance the law steers by, as of the last step.
    pub fn geodesic(&self) -> Option<&Geodesic> {
        self.geodesic.as_ref()
    }

    /// Start from a grid built before (benches; it is rebuilt at the next
    /// step if it does not fit the goal, pose and obstacles).
    pub fn set_geodesic(&mut self, g: Option<Geodesic>) {
        self.geodesic = g;
    }

    /// The largest |v| the barrier allows for driving with sign `s` while
    /// cos(delta) is at most `cos_d`, over every obstacle given.
    fn barrier_cap(
        p: &ControlParams,
        pose: Pose2,
        s: f64,
        cos_d: f64,
        obstacles: &[Obstacle],
    ) -> f64 {
        let mut cap = f64::INFINITY;
        for o in obstacles {
            let (dx, dy) = (o.x_m - pose.x, o.y_m - pose.y);
            let d = dx.hypot(dy);
            // gamma_i' = -2 rho_i cos(beta_i) v cos(delta): closing when c > 0.
            let c = s * (dy.atan2(dx) - pose.theta).cos() * cos_d;
            if c > 0.0 {
                let rr = p.radius_m + o.r_m + p.avoid_margin_m;
                cap = cap.min((p.avoid_lambda_per_s * (d * d - rr * rr) / (2.0 * d * c)).max(0.0));
            }
        }
        cap
    }

    /// The largest |v| up to `speed` whose protective field, driving with
    /// sign `s` and steering `steer`, stays clear of the field's scan, with
    /// [`FIELD_BUFFER_M`] to spare.
    fn field_cap(f: &FieldAhead, pose: Pose2, s: f64, steer: f64, speed: f64) -> f64 {
        let fp = &f.params;
        let length = fp.stopping_distance(speed, f.reaction_s) + FIELD_BUFFER_M;
        let sweep = fp.sweep_over(pose, s, steer, length);
        let first = f
            .points
            .iter()
            .filter(|&&(x, y)| finite(&[x, y]))
            .filter_map(|&(x, y)| fp.travel_to_intrusion(&pose, &sweep, x, y, 0.0))
            .fold(f64::INFINITY, f64::min);
        if first.is_finite() {
            fp.speed_within(first - FIELD_BUFFER_M, f.reaction_s)
                .min(speed)
        } else {
            speed
        }
    }

    /// Hysteresis on the way round (module docs, 2.): when D's descent
    /// turns more than SIDE_FLIP_RAD from the last reference heading, the
    /// way on the old side (D's descent from LOOKAHEAD_M along the last
    /// heading) is kept while it is at most SIDE_TIE_M longer.
    fn keep_side(&mut self, g: &Geodesic, pose: Pose2, h: f64) -> f64 {
        let Some(prev) = self.heading else {
            self.heading = Some(h);
            return h;
        };
        // Reversing (a turn toward theta_d or a back-off) follows D's own
        // descent: the side is the forward motion's (module docs, 1.).
        let out = if wrap(h - prev).abs() > SIDE_FLIP_RAD && self.sign > 0.0 {
            let ahead = |a: f64| {
                (
                    pose.x + LOOKAHEAD_M * a.cos(),
                    pose.y + LOOKAHEAD_M * a.sin(),
                )
            };
            let (ox, oy) = ahead(prev);
            let (nx, ny) = ahead(h);
            if g.distance(ox, oy) <= g.distance(nx, ny) + SIDE_TIE_M {
                g.lookahead(ox, oy, LOOKAHEAD_M)
                    .map(|(x, y)| (y - pose.y).atan2(x - pose.x))
                    .unwrap_or(h)
            } else {
                h
            }
        } else {
            h
        };
        self.heading = Some(out);
        out
    }

    /// Stall bookkeeping; true when the truck has not got on (module docs).
    fn stalled(
        &mut self,
        p: &ControlParams,
        g: &Geodesic,
        obstacles: &[Obstacle],
        pose: Pose2,
        (d, e): (f64, f64),
        dt: f64,
    ) -> bool {
        self.t_s += dt;
        let t = self.t_s;
        let goal = self.goal;
        let w_of = |d: f64, e: f64| d + W_TURN_M * e.abs();
        let record_w = self.record.map_or(f64::INFINITY, |(r, _)| {
            let (dr, hr) = way_left(p, g, obstacles, r, goal);
            w_of(dr, hr.map_or(0.0, |h| wrap(h - r.theta)))
        });
        // Near the via point the truck is slow: a record is relative to D.
        let step = STALL_W_M * d.clamp(0.1, 1.0);
        if w_of(d, e) < record_w - step || self.record.is_none() {
            self.record = Some((pose, t));
            self.steer_pause_s = 0.0;
        }
        // Standing while the wheel swings (at most ~1.7 s lock to lock) is
        // not a stall; a wheel that never gets there is, STALL_S later.
        if self.steering {
            self.steer_pause_s = (self.steer_pause_s + dt).min(STALL_S);
        }
        let since = self.record.map_or(0.0, |(_, t0)| t - t0) - self.steer_pause_s;
        let allowed = if self.backing_off && self.sign < 0.0 {
            STALL_MANOEUVRE_S
        } else {
            STALL_S
        };
        since > allowed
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
            reversing: false,
            distance_m: f64::NAN,
            invalid_input: false,
            field_capped: false,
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
        out.v_value = self.navigation_function(p, obstacles).value(pose);
        if self.reached {
            out.command = self.limiter.stop(p, dt);
            return out;
        }
        let (at, to) = ((pose.x, pose.y), (self.goal.x, self.goal.y));
        if !self
            .geodesic
            .as_ref()
            .is_some_and(|g| g.fits(to, at, obstacles, REBUILD_TOL_M))
        {
            self.geodesic = Some(Geodesic::build(
                to,
                at,
                obstacles,
                p.radius_m,
                p.avoid_margin_m,
            ));
        }
        let Some(g) = self.geodesic.take() else {
            out.command = self.limiter.stop(p, dt);
            return out;
        };
        out = self.steer(p, pose, measured_steer, obstacles, dt, &g, out);
        self.geodesic = Some(g);
        out
    }

    #[allow(clippy::too_many_arguments)]
    fn steer(
        &mut self,
        p: &ControlParams,
        pose: Pose2,
        measured_steer: Option<f64>,
        obstacles: &[Obstacle],
        dt: f64,
        g: &Geodesic,
        mut out: AvoidOutput,
    ) -> AvoidOutput {
        let inside = obstacles.iter().any(|o| {
            finite(&[o.x_m, o.y_m, o.r_m])
                && (o.x_m - pose.x).hypot(o.y_m - pose.y) <= p.radius_m + o.r_m
        });
        let (d, theta_d) = way_left(p, g, obstacles, pose, self.goal);
        let rho = out.distance_m;
        let (false, Some(descent)) = (inside || !d.is_finite(), theta_d) else {
            // Inside an obstacle disk, or no way to the via point in what is
            // known: a dead end now.
            self.heading = None;
            out.blocked = true;
            out.command = self.limiter.stop(p, dt);
            return out;
        };
        // Progress is measured against D's own descent; the truck steers by
        // the side it keeps.
        let e_descent = wrap(descent - pose.theta);
        let theta_d = self.keep_side(g, pose, descent);
        let e = wrap(theta_d - pose.theta);
        // A stall stays reported until the world changes under it.
        if let Some(at) = self.stalled_at {
            if d < at - STALL_W_M {
                self.stalled_at = None;
                self.record = None;
            } else {
                out.blocked = true;
                out.command = self.limiter.stop(p, dt);
                return out;
            }
        }
        if self.stalled(p, g, obstacles, pose, (d, e_descent), dt) {
            self.stalled_at = Some(d);
            out.blocked = true;
            out.command = self.limiter.stop(p, dt);
            return out;
        }
        let prev = self.limiter.previous();
        let measured = measured_steer
            .filter(|s| s.is_finite())
            .unwrap_or(prev.steer_rad)
            .clamp(-p.steer_max_rad, p.steer_max_rad);
        // A speed limit below the dead band (a slow action) must not panic a
        // clamp: the limit wins.
        let v_top = p.v_max_mps.max(0.0);
        let v_nom = (K_APPROACH * rho).max(p.v_min_mps).min(v_top);
        // K_CURV e, or near the via point the arc through it (pure pursuit:
        // curvature 2 sin(e) / rho), whichever turns harder.
        let pursuit = 2.0 * e.sin() / rho.max(RHO_SINGULAR_M);
        let curv = if pursuit.abs() > (K_CURV * e).abs() {
            pursuit
        } else {
            K_CURV * e
        };
        let steer_for =
            |s: f64| (-s * (p.wheelbase_m * curv).atan()).clamp(-p.steer_max_rad, p.steer_max_rad);
        let cap_for = |s: f64| Self::barrier_cap(p, pose, s, steer_for(s).cos(), obstacles);
        // 1. Direction.
        if self.sign < 0.0 {
            self.reversed_m += prev.v_mps.abs() * dt;
            let turned =
                !self.backing_off && e.abs() < REVERSE_OFF_RAD && !inside_turn(p, pose, self.goal);
            let backed = self.backing_off && cap_for(1.0) >= 2.0 * p.v_min_mps;
            if (self.reversed_m >= REVERSE_MIN_M && (turned || backed))
                || self.reversed_m >= REVERSE_MAX_M
                || cap_for(-1.0) < p.v_min_mps
            {
                self.sign = 1.0;
            }
        } else {
            let wheel_there = (measured - steer_for(1.0)).abs() <= WHEEL_FREE_RAD;
            let barred = cap_for(1.0) < p.v_min_mps && wheel_there;
            if cap_for(-1.0) >= p.v_min_mps
                && (e.abs() > REVERSE_ON_RAD || barred || inside_turn(p, pose, self.goal))
            {
                self.sign = -1.0;
                self.reversed_m = 0.0;
                self.backing_off = e.abs() <= REVERSE_ON_RAD;
            }
        }
        let s = self.sign;
        out.reversing = s < 0.0;
        // 2. Steering toward the reference heading, at the rate limit.
        let target = steer_for(s);
        let window = self.limiter.steer_window(p, dt);
        let steer = target.clamp(window.0, window.1.max(window.0));
        // 3. Speed.
        let nominal = if s > 0.0 {
            v_nom
        } else {
            v_nom.min(REVERSE_MAX_MPS)
        };
        let align = if self.backing_off && s < 0.0 {
            1.0
        } else {
            (s * e.cos()).max(C_TURN)
        };
        let wheel = (1.0 - ((measured - target).abs() - WHEEL_FREE_RAD).max(0.0) / WHEEL_BAND_RAD)
            .clamp(0.0, 1.0);
        self.steering = (measured - target).abs() > WHEEL_FREE_RAD;
        let mut speed = nominal * align * wheel;
        // The protective field at this speed: slow so that it stays clear of
        // what the law knows, down to the dead band, where the field decides.
        if let Some(f) = &self.field {
            let cap = Self::field_cap(f, pose, s, steer, speed);
            if cap < speed {
                speed = cap.max(p.v_min_mps.min(speed));
                out.field_capped = true;
            }
        }
        let (lo, hi) = (measured.min(steer), measured.max(steer));
        let cos_d = if lo <= 0.0 && hi >= 0.0 {
            1.0
        } else {
            lo.abs().min(hi.abs()).cos()
        };
        let cap = Self::barrier_cap(p, pose, s, cos_d, obstacles);
        out.barrier_active = cap < speed;
        speed = speed.min(cap);
        if speed > 0.0 && speed < p.v_min_mps {
            speed = if cap >= p.v_min_mps && p.v_min_mps <= v_top {
                p.v_min_mps
            } else {
                0.0
            };
        }
        if !speed.is_finite() {
            speed = 0.0;
        }
        let v = s * speed.min(v_top);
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
    use model::kinematics;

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

    fn random_case(rng: &mut rand::rngs::StdRng) -> (Pose2, Vec<Obstacle>, Pose2) {
        use rand::Rng;
        let goal = Pose2::new(
            rng.random_range(-5.0..5.0),
            rng.random_range(-5.0..5.0),
            rng.random_range(-3.0..3.0),
        );
        let obs: Vec<Obstacle> = (0..rng.random_range(0..6))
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
        (goal, obs, pose)
    }

    /// Any input gives a finite command inside the limits, also a speed
    /// limit below the drive's dead band (a clamp with min > max panicked).
    #[test]
    fn any_input_gives_a_bounded_command() {
        use rand::{Rng, SeedableRng, rngs::StdRng};
        let mut rng = StdRng::seed_from_u64(11);
        for k in 0..600 {
            let mut p = params();
            if k % 3 == 0 {
                p.v_max_mps = rng.random_range(0.0..0.1);
            }
            let (goal, mut obs, pose) = random_case(&mut rng);
            if k % 7 == 0 {
                obs.push(Obstacle {
                    x_m: f64::NAN,
                    y_m: 0.0,
                    r_m: 0.3,
                });
            }
            let mut ca = CollisionAvoidance::new(goal);
            let steer0 = rng.random_range(-p.steer_max_rad..p.steer_max_rad);
            ca.limiter_mut().reset(Command {
                v_mps: rng.random_range(-0.3..0.8),
                steer_rad: steer0,
            });
            let dt = [p.period_s, f64::NAN, 0.0, 1e-4][k % 4];
            for _ in 0..5 {
                let o = ca.step(&p, pose, Some(steer0), &obs, dt);
                assert!(o.command.is_finite());
                assert!(o.command.v_mps.abs() <= p.v_max_mps.max(0.0) + 1e-12);
                assert!(o.command.steer_rad.abs() <= p.steer_max_rad + 1e-12);
            }
        }
        let p = params();
        let mut ca = CollisionAvoidance::new(Pose2::new(f64::NAN, 0.0, 0.0));
        let o = ca.step(&p, Pose2::default(), None, &[], p.period_s);
        assert!(o.invalid_input && o.command.v_mps == 0.0);
    }

    /// Along the commanded motion D does not rise while the truck goes the
    /// way of the descent (s cos(e) >= 0), and the barrier holds for every
    /// obstacle: gamma~_i' >= -lambda gamma~_i over the wheel's sweep.
    #[test]
    fn the_command_descends_d_and_respects_the_barrier() {
        use rand::{Rng, SeedableRng, rngs::StdRng};
        let p = params();
        let mut rng = StdRng::seed_from_u64(3);
        let (mut moved, mut checked) = (0, 0);
        for _ in 0..1500 {
            let (goal, obs, pose) = random_case(&mut rng);
            let mut ca = CollisionAvoidance::new(goal);
            let steer0 = rng.random_range(-p.steer_max_rad..p.steer_max_rad);
            ca.limiter_mut().reset(Command {
                v_mps: 0.3,
                steer_rad: steer0,
            });
            let o = ca.step(&p, pose, Some(steer0), &obs, p.period_s);
            let v = o.command.v_mps;
            if v == 0.0 {
                continue;
            }
            moved += 1;
            let h = ca.geodesic().unwrap().descent(pose.x, pose.y).unwrap();
            let e = wrap(h - pose.theta);
            for k in 0..=10 {
                let d = steer0 + (o.command.steer_rad - steer0) * k as f64 / 10.0;
                let (vx, vy, _) = kinematics(pose.theta, v, d, p.wheelbase_m);
                if v.signum() * e.cos() >= 0.0 {
                    checked += 1;
                    assert!(vx * h.cos() + vy * h.sin() >= -1e-12, "D rises at {pose:?}");
                }
                for ob in &obs {
                    let (dx, dy) = (pose.x - ob.x_m, pose.y - ob.y_m);
                    let rr = p.radius_m + ob.r_m + p.avoid_margin_m;
                    let g = dx * dx + dy * dy - rr * rr;
                    let g_dot = 2.0 * (dx * vx + dy * vy);
                    assert!(
                        g_dot >= -p.avoid_lambda_per_s * g.max(0.0) - 1e-9,
                        "barrier at {pose:?}"
                    );
                }
            }
        }
        // Most first steps stand and steer (the wheel starts far from its
        // set-point) or have no way; enough move to check the claim.
        assert!(
            moved > 200 && checked > 1500,
            "moved {moved}, checked {checked}"
        );
    }

    /// A disk straight ahead on the line to the goal: the law goes round it
    /// along the kinematics (exact pose, set-points applied at once).
    #[test]
    fn a_disk_on_the_line_is_passed() {
        let p = params();
        let obs = [Obstacle {
            x_m: 4.0,
            y_m: 0.0,
            r_m: 0.5,
        }];
        let goal = Pose2::new(8.0, 0.0, 0.0);
        let mut ca = CollisionAvoidance::new(goal);
        let mut s = Pose2::new(0.0, 0.001, 0.0);
        let mut steer = 0.0;
        let mut min_clear = f64::INFINITY;
        for _ in 0..(60.0 / p.period_s) as usize {
            let o = ca.step(&p, s, Some(steer), &obs, p.period_s);
            assert!(!o.blocked, "blocked at {s:?}");
            if o.reached {
                assert!(min_clear > 0.0);
                return;
            }
            steer = o.command.steer_rad;
            for _ in 0..50 {
                let (dx, dy, dth) = kinematics(s.theta, o.command.v_mps, steer, p.wheelbase_m);
                s = Pose2::new(s.x + dx * 1e-3, s.y + dy * 1e-3, wrap(s.theta + dth * 1e-3));
                min_clear = min_clear.min((s.x - 4.0).hypot(s.y) - p.radius_m - 0.5);
            }
        }
        panic!("not reached, at {s:?}");
    }

    /// The protective field of the process's defaults (vehicle.toml).
    fn field(points: Vec<(f64, f64)>) -> FieldAhead {
        use crate::protective::field::Outline;
        FieldAhead {
            params: FieldParams {
                outline: Outline {
                    front_m: 1.35,
                    rear_m: 1.55,
                    half_width_m: 0.5,
                },
                wheelbase_m: 1.2,
                side_m: 0.1,
                margin_m: 0.15,
                stop_decel_mps2: 0.6,
            },
            reaction_s: 0.17,
            points,
        }
    }

    /// A via point 1.5 m before a wall the laser sees (the inside of a
    /// ring): the law slows so that the field at its speed stays clear of
    /// the wall, never below v_min, and gets there.
    #[test]
    fn the_field_cap_slows_to_what_the_field_lets_through() {
        let p = params();
        let wall: Vec<(f64, f64)> = (-20..=20).map(|i| (3.5, i as f64 * 0.05)).collect();
        let f = field(wall.clone());
        let goal = Pose2::new(2.0, 0.0, 0.0);
        let mut ca = CollisionAvoidance::new(goal);
        ca.set_field(Some(f.clone()));
        let mut s = Pose2::new(-3.0, 0.0, 0.0);
        let (mut steer, mut capped) = (0.0, 0);
        for _ in 0..(60.0 / p.period_s) as usize {
            let o = ca.step(&p, s, Some(steer), &[], p.period_s);
            assert!(!o.blocked, "blocked at {s:?}");
            if o.reached {
                assert!(capped > 0, "never capped");
                return;
            }
            let v = o.command.v_mps;
            if o.field_capped {
                capped += 1;
                assert!(v >= p.v_min_mps.min(p.v_max_mps) - 1e-12, "{v}");
            }
            if v > p.v_min_mps + 1e-9 {
                let sweep = f.params.sweep(s, v, o.command.steer_rad, f.reaction_s);
                assert!(
                    !wall
                        .iter()
                        .any(|&(x, y)| f.params.intrudes(&s, &sweep, x, y, 0.0)),
                    "{v} m/s at {s:?} trips the field"
                );
            }
            steer = o.command.steer_rad;
            for _ in 0..50 {
                let (dx, dy, dth) = kinematics(s.theta, v, steer, p.wheelbase_m);
                s = Pose2::new(s.x + dx * 1e-3, s.y + dy * 1e-3, wrap(s.theta + dth * 1e-3));
            }
        }
        panic!("not reached, at {s:?}");
    }

    /// On the ridge behind a disk on the line: the side taken first is kept
    /// when the pose crosses the ridge (D's descent turns to the other side,
    /// whose way is no shorter by SIDE_TIE_M).
    #[test]
    fn the_side_taken_is_kept_across_the_ridge() {
        let p = params();
        let obs = [Obstacle {
            x_m: 4.0,
            y_m: 0.0,
            r_m: 0.5,
        }];
        let goal = Pose2::new(8.0, 0.0, 0.0);
        let side = |ca: &CollisionAvoidance| ca.heading.expect("a heading").signum();
        let mut fresh = CollisionAvoidance::new(goal);
        fresh.step(&p, Pose2::new(1.5, -0.25, 0.0), Some(0.0), &obs, p.period_s);
        assert_eq!(side(&fresh), -1.0, "below the ridge: round below");
        let mut ca = CollisionAvoidance::new(goal);
        ca.step(&p, Pose2::new(1.5, 0.25, 0.0), Some(0.0), &obs, p.period_s);
        assert_eq!(side(&ca), 1.0, "above the ridge: round above");
        ca.step(&p, Pose2::new(1.5, -0.25, 0.0), Some(0.0), &obs, p.period_s);
        assert_eq!(side(&ca), 1.0, "the side is kept");
    }

    /// Nose to a disk, so close that the barrier bars every forward motion:
    /// the law backs off (slowly), then goes round, without touching it.
    #[test]
    fn nose_to_an_obstacle_it_backs_off_and_goes_round() {
        let p = params();
        let obs = [Obstacle {
            x_m: 1.6,
            y_m: 0.0,
            r_m: 0.5,
        }];
        let goal = Pose2::new(5.0, 0.0, 0.0);
        let mut ca = CollisionAvoidance::new(goal);
        let mut s = Pose2::new(0.0, 0.0, 0.0);
        let mut steer = 0.0;
        let (mut backed, mut min_clear) = (false, f64::INFINITY);
        for _ in 0..(90.0 / p.period_s) as usize {
            let o = ca.step(&p, s, Some(steer), &obs, p.period_s);
            eprintln!(
                "DBG {:.3} {:.3} {:.3} v {:.3} st {:.3} rev {} h {:?} g {:?}",
                s.x,
                s.y,
                s.theta,
                o.command.v_mps,
                o.command.steer_rad,
                o.reversing,
                ca.heading,
                ca.geodesic().and_then(|g| g.descent(s.x, s.y))
            );
            assert!(!o.blocked, "blocked at {s:?}");
            if o.reached {
                assert!(backed, "reached without backing off");
                assert!(min_clear > 0.0, "clearance {min_clear}");
                return;
            }
            if o.reversing {
                backed = true;
                assert!(o.command.v_mps >= -REVERSE_MAX_MPS - 1e-12);
            }
            steer = o.command.steer_rad;
            for _ in 0..50 {
                let (dx, dy, dth) = kinematics(s.theta, o.command.v_mps, steer, p.wheelbase_m);
                s = Pose2::new(s.x + dx * 1e-3, s.y + dy * 1e-3, wrap(s.theta + dth * 1e-3));
                min_clear = min_clear.min((s.x - 1.6).hypot(s.y) - p.radius_m - 0.5);
            }
        }
        panic!("not reached, at {s:?}");
    }

    /// Standing in front of a wall across the way with no way round: blocked
    /// within STALL_S of stopping.
    #[test]
    fn a_dead_end_is_reported_within_the_stall_time() {
        let p = params();
        // A wall of disks across the way, far wider than the sensors' view.
        let obs: Vec<Obstacle> = (-20..=20)
            .map(|i| Obstacle {
                x_m: 3.0,
                y_m: i as f64 * 0.5,
                r_m: 0.3,
            })
            .collect();
        let goal = Pose2::new(8.0, 0.0, 0.0);
        let mut ca = CollisionAvoidance::new(goal);
        let mut s = Pose2::new(0.0, 0.0, 0.0);
        let mut steer = 0.0;
        let mut last_move = 0.0;
        for k in 0..(60.0 / p.period_s) as usize {
            let t = k as f64 * p.period_s;
            let o = ca.step(&p, s, Some(steer), &obs, p.period_s);
            if o.blocked {
                assert!(
                    t - last_move <= STALL_S + 2.0 * p.period_s,
                    "blocked {:.2} s after the last motion",
                    t - last_move
                );
                return;
            }
            if o.command.v_mps.abs() > 1e-3 {
                last_move = t;
            }
            steer = o.command.steer_rad;
            let (dx, dy, dth) = kinematics(s.theta, o.command.v_mps, steer, p.wheelbase_m);
            s = Pose2::new(
                s.x + dx * p.period_s,
                s.y + dy * p.period_s,
                wrap(s.theta + dth * p.period_s),
            );
        }
        panic!("never blocked, at {s:?}");
    }
}
