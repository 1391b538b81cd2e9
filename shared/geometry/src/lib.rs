//! Planar geometry on nalgebra: poses, angle wrapping, frame changes.

use nalgebra::{Isometry2, Point2, Vector2};
use std::f64::consts::PI;

/// `x` within `[lo, hi]`, never a panic: `f64::clamp` panics when `lo > hi`
/// or a bound is NaN, and those bounds come from configuration and commands.
/// Crossed bounds give `hi` (a speed limit is a safety cap, a floor such as
/// v_min only a performance aid); a NaN bound is no bound; a NaN `x` stays
/// NaN (callers refuse non-finite values before they limit them).
pub fn limit(x: f64, lo: f64, hi: f64) -> f64 {
    let x = if lo > x { lo } else { x };
    if x > hi { hi } else { x }
}

/// A planar pose (x, y, theta) in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl Pose2 {
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }

    pub fn iso(&self) -> Isometry2<f64> {
        Isometry2::new(Vector2::new(self.x, self.y), self.theta)
    }

    /// A point given in this pose's frame, expressed in the world frame.
    pub fn to_world(&self, x: f64, y: f64) -> (f64, f64) {
        let p = self.iso() * Point2::new(x, y);
        (p.x, p.y)
    }

    /// A world point expressed in this pose's frame.
    pub fn to_local(&self, x: f64, y: f64) -> (f64, f64) {
        let p = self.iso().inverse() * Point2::new(x, y);
        (p.x, p.y)
    }

    /// The pose of a frame mounted at (x, y, theta) on this one.
    pub fn compose(&self, x: f64, y: f64, theta: f64) -> Pose2 {
        let (wx, wy) = self.to_world(x, y);
        Pose2::new(wx, wy, wrap(self.theta + theta))
    }

    pub fn distance(&self, other: &Pose2) -> f64 {
        (self.x - other.x).hypot(self.y - other.y)
    }
}

/// Wrap an angle into (-pi, pi].
pub fn wrap(a: f64) -> f64 {
    if !a.is_finite() {
        return a;
    }
    let mut r = a.rem_euclid(2.0 * PI);
    if r > PI {
        r -= 2.0 * PI;
    }
    r
}

/// Distance along a ray from (ox, oy) in direction (dx, dy) (unit) to the
/// segment [x0, y0, x1, y1], if it hits.
pub fn ray_segment(ox: f64, oy: f64, dx: f64, dy: f64, s: &[f64; 4]) -> Option<f64> {
    let (ex, ey) = (s[2] - s[0], s[3] - s[1]);
    let denom = dx * ey - dy * ex;
    if denom.abs() < 1e-12 {
        return None;
    }
    let (wx, wy) = (s[0] - ox, s[1] - oy);
    let t = (wx * ey - wy * ex) / denom;
    let u = (wx * dy - wy * dx) / denom;
    (t >= 0.0 && (0.0..=1.0).contains(&u)).then_some(t)
}

/// Distance along a ray to a disk's boundary, if it hits.
pub fn ray_disk(ox: f64, oy: f64, dx: f64, dy: f64, cx: f64, cy: f64, r: f64) -> Option<f64> {
    let (fx, fy) = (ox - cx, oy - cy);
    let b = fx * dx + fy * dy;
    let c = fx * fx + fy * fy - r * r;
    let disc = b * b - c;
    if disc < 0.0 {
        return None;
    }
    let sq = disc.sqrt();
    let t0 = -b - sq;
    let t1 = -b + sq;
    if t0 >= 0.0 {
        Some(t0)
    } else if t1 >= 0.0 {
        Some(0.0)
    } else {
        None
    }
}

/// Distance from a point to a segment.
pub fn point_segment(px: f64, py: f64, s: &[f64; 4]) -> f64 {
    let (ex, ey) = (s[2] - s[0], s[3] - s[1]);
    let len2 = ex * ex + ey * ey;
    let t = if len2 > 0.0 {
        (((px - s[0]) * ex + (py - s[1]) * ey) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (px - (s[0] + t * ex)).hypot(py - (s[1] + t * ey))
}

/// Do two segments intersect?
pub fn segments_intersect(a: &[f64; 4], b: &[f64; 4]) -> bool {
    let d = |p: (f64, f64), q: (f64, f64), r: (f64, f64)| {
        (q.0 - p.0) * (r.1 - p.1) - (q.1 - p.1) * (r.0 - p.0)
    };
    let (p1, p2, p3, p4) = ((a[0], a[1]), (a[2], a[3]), (b[0], b[1]), (b[2], b[3]));
    let d1 = d(p3, p4, p1);
    let d2 = d(p3, p4, p2);
    let d3 = d(p1, p2, p3);
    let d4 = d(p1, p2, p4);
    (d1 * d2 < 0.0) && (d3 * d4 < 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limit_never_panics_and_the_cap_wins() {
        assert_eq!(limit(2.0, -1.0, 1.0), 1.0);
        assert_eq!(limit(-2.0, -1.0, 1.0), -1.0);
        assert_eq!(limit(0.3, -1.0, 1.0), 0.3);
        // Crossed bounds (v_min above a command's v_max): the cap.
        assert_eq!(limit(0.0, 0.05, 0.01), 0.01);
        assert_eq!(limit(0.5, 0.05, 0.01), 0.01);
        // NaN bounds are ignored; NaN stays NaN.
        assert_eq!(limit(0.7, f64::NAN, 0.5), 0.5);
        assert_eq!(limit(0.7, 0.0, f64::NAN), 0.7);
        assert!(limit(f64::NAN, 0.0, 1.0).is_nan());
        assert_eq!(limit(f64::INFINITY, 0.0, 1.0), 1.0);
    }

    #[test]
    fn wrap_range() {
        assert!((wrap(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap(-3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap(0.5) - 0.5).abs() < 1e-12);
        assert!((wrap(-0.5) + 0.5).abs() < 1e-12);
    }

    #[test]
    fn frames_round_trip() {
        let p = Pose2::new(1.0, 2.0, 0.7);
        let (wx, wy) = p.to_world(0.3, -0.2);
        let (lx, ly) = p.to_local(wx, wy);
        assert!((lx - 0.3).abs() < 1e-12 && (ly + 0.2).abs() < 1e-12);
    }

    #[test]
    fn rays() {
        let wall = [5.0, -1.0, 5.0, 1.0];
        assert!((ray_segment(0.0, 0.0, 1.0, 0.0, &wall).unwrap() - 5.0).abs() < 1e-12);
        assert!(ray_segment(0.0, 0.0, -1.0, 0.0, &wall).is_none());
        assert!((ray_disk(0.0, 0.0, 1.0, 0.0, 3.0, 0.0, 1.0).unwrap() - 2.0).abs() < 1e-12);
        assert!(ray_disk(0.0, 0.0, 0.0, 1.0, 3.0, 0.0, 1.0).is_none());
        assert!((point_segment(0.0, 0.0, &wall) - 5.0).abs() < 1e-12);
        assert!(segments_intersect(&[0.0, 0.0, 10.0, 0.0], &wall));
    }
}
