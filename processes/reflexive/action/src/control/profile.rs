//! The route and its speed profile: pure functions of the via points and the
//! vehicle's limits, used by path tracking ([`super::path`]) and, for the
//! distance left, by configuration control and the turn.
//!
//! # The route: corners rounded within a cut
//!
//! The via points make a polyline whose corners a truck cannot follow at any
//! speed (the curvature is infinite there). [`smooth`] replaces each corner
//! by the circular arc tangent to both segments whose radius R is the largest
//! that leaves the polyline by at most `corner_cut_m` (an arc of deflection
//! Delta is at most R (1 - cos(Delta / 2)) from the segments) and whose
//! tangent points lie within half of each segment. An arc tighter than the
//! truck's turning radius at [`LOCK_FRACTION`] of full lock (l / tan(0.95
//! delta_max), 0.42 m for the forklift) is not drawn: that corner stays
//! sharp and is taken at the pivoting speed.
//!
//! # The speed profile
//!
//! Every piece of the route has a speed limit for O_b (u = v cos(delta)):
//! v_max on a straight; on an arc of curvature k the wheel turns at
//! delta = atan(l k) and runs at v = u / cos(delta) <= v_max, so
//! u <= v_max cos(atan(l k)) (0.26 m/s on a 0.42 m arc). A backward pass
//! from the end (which is a stop) lowers each limit to what braking at
//! `profile_decel_mps2` from there allows: u(s) <= sqrt(u_next^2 + 2 a d).
//! [`Profile::speed_at`] is that envelope; acceleration is left to the
//! limiter (accel_max).

use super::ControlError;

/// Arcs are drawn at most this tight: the fraction of full lock that leaves
/// the tracking law room to correct.
pub const LOCK_FRACTION: f64 = 0.95;

/// Arc sampling step (the route is a polyline of chords this long).
pub const ARC_STEP_M: f64 = 0.05;

/// A route vertex.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoutePoint {
    pub x: f64,
    pub y: f64,
}

/// The smoothed route: points, and the curvature of the piece that starts
/// at each point (0 on a straight, 1 / R on an arc, infinite at a sharp
/// corner's vertex: the piece after it starts turning on the spot).
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    pub points: Vec<(f64, f64)>,
    /// Signed curvature (left > 0) of the piece points[i] -> points[i + 1];
    /// `sharp[i]`: a sharp corner at points[i].
    pub kappa: Vec<f64>,
    pub sharp: Vec<bool>,
}

/// The smallest arc radius the route uses for a wheelbase and steering limit.
pub fn min_radius(wheelbase_m: f64, steer_max_rad: f64) -> f64 {
    wheelbase_m / (LOCK_FRACTION * steer_max_rad).tan()
}

/// Round the corners of `pts` (see the module docs). Points closer than
/// 1 mm are merged first; fewer than two distinct finite points is an error.
pub fn smooth(pts: &[(f64, f64)], r_min: f64, cut_m: f64) -> Result<Route, ControlError> {
    let mut p: Vec<(f64, f64)> = Vec::with_capacity(pts.len());
    for &(x, y) in pts {
        if !(x.is_finite() && y.is_finite()) {
            return Err(ControlError::Path(format!(
                "via point ({x}, {y}) is not finite"
            )));
        }
        if p.last()
            .is_none_or(|&(px, py)| (x - px).hypot(y - py) > 1e-3)
        {
            p.push((x, y));
        }
    }
    if p.len() < 2 {
        return Err(ControlError::Path("needs two distinct via points".into()));
    }
    let mut out = Route {
        points: vec![p[0]],
        kappa: Vec::new(),
        sharp: vec![false],
    };
    let push = |r: &mut Route, pt: (f64, f64), kappa_before: f64, sharp: bool| {
        let last = *r.points.last().unwrap_or(&pt);
        if (pt.0 - last.0).hypot(pt.1 - last.1) > 1e-4 {
            r.kappa.push(kappa_before);
            r.points.push(pt);
            r.sharp.push(sharp);
        }
    };
    for i in 1..p.len() - 1 {
        let (a, b, c) = (p[i - 1], p[i], p[i + 1]);
        let (l_in, l_out) = ((b.0 - a.0).hypot(b.1 - a.1), (c.0 - b.0).hypot(c.1 - b.1));
        let d_in = ((b.0 - a.0) / l_in, (b.1 - a.1) / l_in);
        let d_out = ((c.0 - b.0) / l_out, (c.1 - b.1) / l_out);
        let cross = d_in.0 * d_out.1 - d_in.1 * d_out.0;
        let dot = (d_in.0 * d_out.0 + d_in.1 * d_out.1).clamp(-1.0, 1.0);
        let delta = cross.atan2(dot).abs();
        if delta < 1e-3 {
            push(&mut out, b, 0.0, false);
            continue;
        }
        let half = 0.5 * delta;
        let mut r = if cut_m > 0.0 {
            cut_m / (1.0 - half.cos()).max(1e-12)
        } else {
            0.0
        };
        let t_max = 0.5 * l_in.min(l_out);
        if r * half.tan() > t_max {
            r = t_max / half.tan();
        }
        if !(r >= r_min && r.is_finite()) || delta > std::f64::consts::PI - 1e-3 {
            push(&mut out, b, 0.0, true);
            continue;
        }
        let t = r * half.tan();
        let start = (b.0 - d_in.0 * t, b.1 - d_in.1 * t);
        let side = cross.signum();
        // Centre: left of d_in for a left turn.
        let n = (-d_in.1 * side, d_in.0 * side);
        let centre = (start.0 + n.0 * r, start.1 + n.1 * r);
        let a0 = (start.1 - centre.1).atan2(start.0 - centre.0);
        let steps = ((r * delta) / ARC_STEP_M).ceil().max(1.0) as usize;
        push(&mut out, start, 0.0, false);
        for k in 1..=steps {
            let ang = a0 + side * delta * (k as f64 / steps as f64);
            let q = (centre.0 + r * ang.cos(), centre.1 + r * ang.sin());
            push(&mut out, q, side / r, false);
        }
    }
    push(&mut out, p[p.len() - 1], 0.0, false);
    if out.points.len() < 2 {
        return Err(ControlError::Path("needs two distinct via points".into()));
    }
    Ok(out)
}

/// O_b's speed limit on a piece of curvature `kappa` (see the module docs).
pub fn curve_speed(kappa: f64, wheelbase_m: f64, v_max: f64) -> f64 {
    if !kappa.is_finite() {
        return 0.0;
    }
    v_max * (wheelbase_m * kappa.abs()).atan().cos()
}

/// The speed envelope along a route (O_b's speed, m/s, against arc length).
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    /// Arc length of each route point.
    pub s: Vec<f64>,
    /// Limit on the piece starting at point i.
    pub piece: Vec<f64>,
    /// The envelope at each point (backward pass, 0 at the end).
    pub node: Vec<f64>,
    pub decel: f64,
    /// Signed curvature of each piece and the sharp corners (from the route).
    pub kappa: Vec<f64>,
    pub sharp: Vec<bool>,
}

impl Profile {
    /// `v_max` the wheel's limit, `pivot_mps` the speed at a sharp corner's
    /// vertex (where the truck turns nearly on the spot), `decel` the
    /// braking the envelope plans with.
    pub fn new(route: &Route, wheelbase_m: f64, v_max: f64, pivot_mps: f64, decel: f64) -> Self {
        let n = route.points.len();
        let mut s = vec![0.0; n];
        for i in 1..n {
            let (a, b) = (route.points[i - 1], route.points[i]);
            s[i] = s[i - 1] + (b.0 - a.0).hypot(b.1 - a.1);
        }
        let piece: Vec<f64> = route
            .kappa
            .iter()
            .map(|&k| curve_speed(k, wheelbase_m, v_max))
            .collect();
        let mut node = vec![0.0; n];
        for i in (0..n - 1).rev() {
            let mut lim = piece[i];
            if i > 0 {
                lim = lim.min(piece[i - 1]);
            }
            if route.sharp[i] {
                lim = lim.min(pivot_mps);
            }
            let from_next = (node[i + 1] * node[i + 1] + 2.0 * decel * (s[i + 1] - s[i])).sqrt();
            node[i] = lim.min(from_next);
        }
        Self {
            s,
            piece,
            node,
            decel,
            kappa: route.kappa.clone(),
            sharp: route.sharp.clone(),
        }
    }

    pub fn length(&self) -> f64 {
        self.s.last().copied().unwrap_or(0.0)
    }

    fn piece_of(&self, s: f64) -> usize {
        let n = self.s.len();
        self.s.partition_point(|&x| x <= s).clamp(1, n - 1) - 1
    }

    /// Signed curvature at arc length `s` (0 off the route or at a NaN).
    pub fn kappa_at(&self, s: f64) -> f64 {
        if self.s.len() < 2 || !s.is_finite() || s < 0.0 || s >= self.length() {
            return 0.0;
        }
        let k = self.kappa[self.piece_of(s)];
        if k.is_finite() { k } else { 0.0 }
    }

    /// A sharp corner strictly inside (s0, s1].
    pub fn sharp_within(&self, s0: f64, s1: f64) -> bool {
        self.s
            .iter()
            .zip(&self.sharp)
            .any(|(&s, &sharp)| sharp && s > s0 && s <= s1)
    }

    /// The envelope at arc length `s` (clamped to the route).
    pub fn speed_at(&self, s: f64) -> f64 {
        let n = self.s.len();
        if n < 2 || !s.is_finite() {
            return 0.0;
        }
        let s = s.clamp(0.0, self.length());
        let i = self.piece_of(s);
        let brake = (self.node[i + 1].powi(2) + 2.0 * self.decel * (self.s[i + 1] - s)).sqrt();
        self.piece[i].min(brake)
    }
}

/// Speed to stop in `distance` braking at `decel`, at least `floor` while
/// any distance is left (the drive's dead band), at most `cap`.
pub fn stopping_speed(distance: f64, decel: f64, floor: f64, cap: f64) -> f64 {
    if !(distance.is_finite() && distance > 0.0) {
        return 0.0;
    }
    (2.0 * decel * distance).sqrt().max(floor).min(cap)
}

#[cfg(test)]
mod tests {
    use super::*;

    const L: f64 = 1.2;

    fn r_min() -> f64 {
        min_radius(L, 1.3)
    }

    fn max_cut(route: &Route, poly: &[(f64, f64)]) -> f64 {
        let path = super::super::Path::new(poly).unwrap();
        route
            .points
            .iter()
            .map(|&(x, y)| path.project(x, y).1)
            .fold(0.0, f64::max)
    }

    #[test]
    fn a_right_angle_is_rounded_within_the_cut() {
        let poly = [(0.0, 0.0), (6.0, 0.0), (6.0, 4.0)];
        let r = smooth(&poly, r_min(), 0.13).unwrap();
        let cut = max_cut(&r, &poly);
        assert!(cut <= 0.13 + 1e-9 && cut > 0.11, "{cut}");
        let k = r.kappa.iter().copied().fold(0.0, f64::max);
        assert!(r.kappa.iter().all(|&k| k >= 0.0), "a left turn");
        // R = 0.13 / (1 - cos 45 deg) = 0.44 m, not below the turning radius
        // (0.42 m); a cut of 0.12 m would need 0.41 m and keeps the corner sharp.
        assert!((1.0 / k - 0.13 / (1.0 - std::f64::consts::FRAC_PI_4.cos())).abs() < 1e-9);
        assert!(smooth(&poly, r_min(), 0.12).unwrap().sharp[1]);
        assert!(1.0 / k >= r_min());
        assert_eq!(r.points.first(), Some(&(0.0, 0.0)));
        assert_eq!(r.points.last(), Some(&(6.0, 4.0)));
        assert!(!r.sharp.iter().any(|&s| s));
    }

    #[test]
    fn a_short_segment_or_a_hairpin_keeps_its_corner_sharp() {
        // The tangent points must lie within half of each segment: a 0.3 m
        // leg leaves room for an arc of 0.15 m radius only, below r_min.
        let poly = [(0.0, 0.0), (5.0, 0.0), (5.0, 0.3), (0.0, 0.3)];
        let r = smooth(&poly, r_min(), 0.12).unwrap();
        assert_eq!(r.sharp.iter().filter(|&&s| s).count(), 2);
        let back = [(0.0, 0.0), (5.0, 0.0), (0.0, 0.0)];
        let r = smooth(&back, r_min(), 0.12).unwrap();
        assert!(r.sharp[1]);
        // A straight line through a via point is no corner.
        let r = smooth(&[(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)], r_min(), 0.12).unwrap();
        assert!(r.kappa.iter().all(|&k| k == 0.0));
        assert!(smooth(&[(0.0, 0.0), (0.0, 0.0)], r_min(), 0.1).is_err());
        assert!(smooth(&[(0.0, 0.0), (f64::NAN, 1.0)], r_min(), 0.1).is_err());
    }

    #[test]
    fn the_profile_brakes_for_the_corner_and_the_end_within_decel() {
        let poly = [(0.0, 0.0), (6.0, 0.0), (6.0, 4.0)];
        let route = smooth(&poly, r_min(), 0.13).unwrap();
        let (v_max, decel) = (0.8, 0.3);
        let prof = Profile::new(&route, L, v_max, 0.1, decel);
        assert!(prof.speed_at(0.0) == v_max, "straight and clear: v_max");
        let k = route.kappa.iter().copied().fold(0.0, f64::max);
        let corner = curve_speed(k, L, v_max);
        assert!(corner > 0.2 && corner < 0.3, "{corner}");
        // Sampled every centimetre: never above a piece's limit, the end a
        // stop, and no step down steeper than braking at `decel` allows.
        let n = (prof.length() / 0.01) as usize;
        let mut prev = prof.speed_at(0.0);
        for j in 1..=n {
            let s = j as f64 * 0.01;
            let u = prof.speed_at(s);
            assert!(u <= v_max + 1e-12 && u >= 0.0);
            assert!(
                prev * prev - u * u <= 2.0 * decel * 0.01 + 1e-9,
                "at {s}: {prev} -> {u}"
            );
            prev = u;
        }
        assert!(prof.speed_at(prof.length()) == 0.0);
        let mid_arc = 6.0 - 0.44;
        assert!(prof.speed_at(mid_arc + 0.2) <= corner + 1e-9);
        // Back at v_max half-way along the second leg (it is 4 m long).
        assert!((prof.speed_at(prof.length() - 2.0) - v_max).abs() < 1e-9);
        assert_eq!(prof.speed_at(f64::NAN), 0.0);
    }

    #[test]
    fn stopping_speed_is_the_trapezoid_tail() {
        assert_eq!(stopping_speed(0.0, 0.3, 0.05, 0.4), 0.0);
        assert_eq!(stopping_speed(f64::NAN, 0.3, 0.05, 0.4), 0.0);
        assert!((stopping_speed(0.1, 0.3, 0.05, 0.4) - 0.06f64.sqrt()).abs() < 1e-12);
        assert_eq!(stopping_speed(0.001, 0.3, 0.05, 0.4), 0.05);
        assert_eq!(stopping_speed(5.0, 0.3, 0.05, 0.4), 0.4);
    }
}
