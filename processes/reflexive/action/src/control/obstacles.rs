//! Obstacles from a laser scan, and the OB test of the FSM (paper 4.7).
//!
//! Ranges become world points through the LRF's mount pose and the vehicle
//! pose; points adjacent in scan order and closer than `gap_m` form a
//! cluster; a cluster longer than `max_diameter_m` (a wall) is cut into
//! pieces; each piece is enclosed by its smallest disk, grown by `margin_m`
//! (range noise, the unseen back side). The inflation by the vehicle's radius
//! r is not added here: it enters (16) through gamma_i = rho_i^2 - (r + r_i)^2.

use super::Pose2;
use super::avoidance::Obstacle;
use shared::msg::{SCAN_STEPS, Scan};

/// URG-04LX: ranges below 20 mm are error codes; it measures up to 4.095 m.
pub const LRF_MIN_RANGE_MM: u16 = 20;
pub const LRF_MAX_RANGE_M: f64 = 4.095;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleParams {
    /// The LRF's pose in the body frame.
    pub lrf_mount: Pose2,
    pub max_range_m: f64,
    pub gap_m: f64,
    pub max_diameter_m: f64,
    pub margin_m: f64,
    pub max_count: usize,
}

/// A scan return in the world frame, with its index in the scan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanPoint {
    pub index: usize,
    pub x_m: f64,
    pub y_m: f64,
}

/// Valid ranges of `scan` as world points, seen from `pose` (of O_b).
pub fn scan_to_points(scan: &Scan, pose: Pose2, p: &ObstacleParams) -> Vec<ScanPoint> {
    let mut out = Vec::new();
    if !scan.is_valid() || !super::pose_finite(&pose) {
        return out;
    }
    let sensor = pose.compose(p.lrf_mount.x, p.lrf_mount.y, p.lrf_mount.theta);
    let a0 = scan.angle_min_rad as f64;
    let step = scan.angle_step_rad as f64;
    if !(a0.is_finite() && step.is_finite()) {
        return out;
    }
    let count = (scan.count as usize).min(SCAN_STEPS);
    for (i, &mm) in scan.ranges_mm[..count].iter().enumerate() {
        if mm < LRF_MIN_RANGE_MM {
            continue;
        }
        let r = mm as f64 / 1000.0;
        if r > p.max_range_m {
            continue;
        }
        let a = sensor.theta + a0 + step * i as f64;
        out.push(ScanPoint {
            index: i,
            x_m: sensor.x + r * a.cos(),
            y_m: sensor.y + r * a.sin(),
        });
    }
    out
}

/// Cluster, split and enclose; the `max_count` obstacles nearest to `pose`.
pub fn obstacles_from_points(
    points: &[ScanPoint],
    pose: Pose2,
    p: &ObstacleParams,
) -> Vec<Obstacle> {
    let mut out = Vec::new();
    let mut piece: Vec<(f64, f64)> = Vec::new();
    let mut flush = |piece: &mut Vec<(f64, f64)>| {
        if !piece.is_empty() {
            let (x, y, r) = enclosing_circle(piece);
            out.push(Obstacle {
                x_m: x,
                y_m: y,
                r_m: r + p.margin_m,
            });
            piece.clear();
        }
    };
    let mut prev: Option<&ScanPoint> = None;
    for pt in points {
        let new_cluster = match prev {
            None => true,
            Some(q) => pt.index != q.index + 1 || (pt.x_m - q.x_m).hypot(pt.y_m - q.y_m) > p.gap_m,
        };
        let too_long = piece
            .first()
            .is_some_and(|&(x0, y0)| (pt.x_m - x0).hypot(pt.y_m - y0) > p.max_diameter_m);
        if new_cluster || too_long {
            flush(&mut piece);
        }
        piece.push((pt.x_m, pt.y_m));
        prev = Some(pt);
    }
    flush(&mut piece);
    let clearance = |o: &Obstacle| (o.x_m - pose.x).hypot(o.y_m - pose.y) - o.r_m;
    out.sort_by(|a, b| clearance(a).total_cmp(&clearance(b)));
    out.truncate(p.max_count);
    out
}

pub fn obstacles_from_scan(scan: &Scan, pose: Pose2, p: &ObstacleParams) -> Vec<Obstacle> {
    obstacles_from_points(&scan_to_points(scan, pose, p), pose, p)
}

/// Half the URG-04LX's field of view, a little inside its +-120 degrees.
pub const LRF_HALF_FOV_RAD: f64 = 2.0;

/// Obstacles the LRF cannot see right now (behind the vehicle, beyond the
/// field of view), remembered for `keep_s` seconds in the world frame: the
/// collision avoidance may back up, and the laser looks forward only. What is
/// inside the field of view is trusted to the current scan (an obstacle that
/// has left is forgotten at once).
#[derive(Debug, Clone)]
pub struct ObstacleMemory {
    entries: Vec<(Obstacle, f64)>,
    keep_s: f64,
}

impl ObstacleMemory {
    pub fn new(keep_s: f64) -> Self {
        Self {
            entries: Vec::new(),
            keep_s,
        }
    }

    /// A new scan's obstacles `seen` at `now_s`, the vehicle at `pose`:
    /// returns them plus the remembered ones out of view, nearest first.
    pub fn update(
        &mut self,
        seen: &[Obstacle],
        pose: Pose2,
        now_s: f64,
        p: &ObstacleParams,
    ) -> Vec<Obstacle> {
        let sensor = pose.compose(p.lrf_mount.x, p.lrf_mount.y, p.lrf_mount.theta);
        // Wholly inside the field of view and range: the current scan would
        // show it. A disk at the edge of the view is kept: its last complete
        // view is better than the sliver the scan still sees.
        let visible = |o: &Obstacle| {
            let (dx, dy) = (o.x_m - sensor.x, o.y_m - sensor.y);
            let d = dx.hypot(dy);
            if d <= o.r_m {
                return false;
            }
            let bearing = shared::geometry::wrap(dy.atan2(dx) - sensor.theta);
            d + o.r_m < p.max_range_m && bearing.abs() + (o.r_m / d).asin() < LRF_HALF_FOV_RAD
        };
        let keep = self.keep_s;
        self.entries
            .retain(|(o, t)| now_s - *t <= keep && !visible(o));
        // One entry per place: a disk inside another (within 5 cm) is dropped.
        let inside = |a: &Obstacle, b: &Obstacle| {
            (a.x_m - b.x_m).hypot(a.y_m - b.y_m) + a.r_m <= b.r_m + 0.05
        };
        for o in seen {
            self.entries.retain(|(old, _)| !inside(old, o));
            if !self.entries.iter().any(|(old, _)| inside(o, old)) {
                self.entries.push((*o, now_s));
            }
        }
        let clearance = |o: &Obstacle| (o.x_m - pose.x).hypot(o.y_m - pose.y) - o.r_m;
        let mut out: Vec<Obstacle> = self.entries.iter().map(|(o, _)| *o).collect();
        out.sort_by(|a, b| clearance(a).total_cmp(&clearance(b)));
        out.truncate(p.max_count);
        out
    }
}

/// The smallest disk enclosing `pts` (Welzl's algorithm, iterative, on a
/// fixed pseudo-random order so the expected time is linear).
pub fn enclosing_circle(pts: &[(f64, f64)]) -> (f64, f64, f64) {
    let mut p: Vec<(f64, f64)> = pts.to_vec();
    let mut s = 0x9E37_79B9_7F4A_7C15u64 ^ p.len() as u64;
    for i in (1..p.len()).rev() {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        p.swap(i, (s % (i as u64 + 1)) as usize);
    }
    let inside = |c: (f64, f64, f64), q: (f64, f64)| (q.0 - c.0).hypot(q.1 - c.1) <= c.2 + 1e-9;
    let two = |a: (f64, f64), b: (f64, f64)| {
        (
            (a.0 + b.0) / 2.0,
            (a.1 + b.1) / 2.0,
            (a.0 - b.0).hypot(a.1 - b.1) / 2.0,
        )
    };
    let three = |a: (f64, f64), b: (f64, f64), c: (f64, f64)| {
        let (bx, by, cx, cy) = (b.0 - a.0, b.1 - a.1, c.0 - a.0, c.1 - a.1);
        let d = 2.0 * (bx * cy - by * cx);
        if d.abs() < 1e-12 {
            // Collinear: the widest pair.
            let cands = [two(a, b), two(a, c), two(b, c)];
            return cands
                .into_iter()
                .max_by(|x, y| x.2.total_cmp(&y.2))
                .unwrap_or(two(a, b));
        }
        let (b2, c2) = (bx * bx + by * by, cx * cx + cy * cy);
        let ux = (cy * b2 - by * c2) / d;
        let uy = (bx * c2 - cx * b2) / d;
        (a.0 + ux, a.1 + uy, ux.hypot(uy))
    };
    let Some(&first) = p.first() else {
        return (0.0, 0.0, 0.0);
    };
    let mut c = (first.0, first.1, 0.0);
    for i in 1..p.len() {
        if inside(c, p[i]) {
            continue;
        }
        c = (p[i].0, p[i].1, 0.0);
        for j in 0..i {
            if inside(c, p[j]) {
                continue;
            }
            c = two(p[i], p[j]);
            for k in 0..j {
                if !inside(c, p[k]) {
                    c = three(p[i], p[j], p[k]);
                }
            }
        }
    }
    c
}

/// The OB test: is any point inside the corridor from `pose` to `target`,
/// `half_width_m` to each side (vehicle width / 2 + margin)?
pub fn obstacle_on_the_way(
    pose: Pose2,
    target: (f64, f64),
    points: impl IntoIterator<Item = (f64, f64)>,
    half_width_m: f64,
) -> bool {
    let (ex, ey) = (target.0 - pose.x, target.1 - pose.y);
    let len = ex.hypot(ey);
    if !(len.is_finite() && half_width_m.is_finite()) {
        return false;
    }
    if len < 1e-9 {
        return false;
    }
    let (ux, uy) = (ex / len, ey / len);
    points.into_iter().any(|(x, y)| {
        let (dx, dy) = (x - pose.x, y - pose.y);
        let along = dx * ux + dy * uy;
        let across = (dy * ux - dx * uy).abs();
        (0.0..=len).contains(&along) && across <= half_width_m
    })
}

/// The OB test against obstacle disks: a disk reaching into the corridor.
pub fn disk_on_the_way(
    pose: Pose2,
    target: (f64, f64),
    obstacles: &[Obstacle],
    half_width_m: f64,
) -> bool {
    let seg = [pose.x, pose.y, target.0, target.1];
    obstacles
        .iter()
        .any(|o| shared::geometry::point_segment(o.x_m, o.y_m, &seg) <= half_width_m + o.r_m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::testutil::params;
    use crate::scan_synth::synthesize_scan;

    #[test]
    fn enclosing_circle_is_minimal_and_encloses() {
        let (x, y, r) = enclosing_circle(&[(0.0, 0.0), (2.0, 0.0), (1.0, 0.1)]);
        assert!((x - 1.0).abs() < 1e-9 && y.abs() < 1e-9 && (r - 1.0).abs() < 1e-9);
        let pts: Vec<(f64, f64)> = (0..100)
            .map(|i| {
                let a = i as f64 * 0.05;
                (3.0 + 0.5 * a.cos(), -1.0 + 0.5 * a.sin())
            })
            .collect();
        let (x, y, r) = enclosing_circle(&pts);
        assert!((r - 0.5).abs() < 1e-6 && (x - 3.0).abs() < 1e-6 && (y + 1.0).abs() < 1e-6);
        assert_eq!(enclosing_circle(&[(1.0, 2.0)]), (1.0, 2.0, 0.0));
    }

    #[test]
    fn a_scanned_disk_comes_back_as_one_obstacle_near_the_truth() {
        let p = params();
        let truth = [Obstacle {
            x_m: 2.5,
            y_m: 0.4,
            r_m: 0.35,
        }];
        let pose = Pose2::new(0.0, 0.0, 0.1);
        let scan = synthesize_scan(pose, &p.obstacles, &truth, &[], 0.0, None);
        let obs = obstacles_from_scan(&scan, pose, &p.obstacles);
        assert_eq!(obs.len(), 1, "{obs:?}");
        let o = obs[0];
        let d = (o.x_m - 2.5).hypot(o.y_m - 0.4);
        // The visible arc is enclosed: the near side is covered, the centre
        // sits toward the sensor (the arc is cut where rays graze the disk),
        // the radius is a little smaller.
        assert!(
            d < 0.15 && o.r_m > 0.3 && o.r_m < 0.35 + p.obstacles.margin_m + 1e-9,
            "{o:?}"
        );
        // The disk covers the nearest true boundary point.
        let (nx, ny) = (
            2.5 - 0.35 * 2.5 / 2.5f64.hypot(0.4),
            0.4 - 0.35 * 0.4 / 2.5f64.hypot(0.4),
        );
        assert!((nx - o.x_m).hypot(ny - o.y_m) <= o.r_m);
    }

    #[test]
    fn a_wall_becomes_a_chain_of_small_disks() {
        let p = params();
        let pose = Pose2::new(0.0, 0.0, 0.0);
        let wall = [[2.0, -2.0, 2.0, 2.0]];
        let scan = synthesize_scan(pose, &p.obstacles, &[], &wall, 0.0, None);
        let pts = scan_to_points(&scan, pose, &p.obstacles);
        let mut cfg = p.obstacles;
        cfg.max_count = 64;
        let obs = obstacles_from_points(&pts, pose, &cfg);
        assert!(obs.len() >= 5, "{}", obs.len());
        for o in &obs {
            assert!(o.r_m <= cfg.max_diameter_m / 2.0 + cfg.margin_m + 1e-9);
            // No disk reaches back to the vehicle.
            assert!(o.x_m - o.r_m > 1.0);
        }
        assert!(obs.len() <= 64);
    }

    #[test]
    fn memory_keeps_what_is_out_of_view_and_forgets_what_left() {
        let p = params().obstacles;
        let mut m = ObstacleMemory::new(10.0);
        let ahead = Obstacle {
            x_m: 2.0,
            y_m: 0.0,
            r_m: 0.3,
        };
        let out = m.update(&[ahead], Pose2::new(0.0, 0.0, 0.0), 0.0, &p);
        assert_eq!(out.len(), 1);
        // Turned around: the obstacle is behind, not in the scan, remembered.
        let out = m.update(&[], Pose2::new(0.0, 0.0, std::f64::consts::PI), 1.0, &p);
        assert_eq!(out, vec![ahead]);
        // Too old.
        assert!(
            m.update(&[], Pose2::new(0.0, 0.0, std::f64::consts::PI), 12.0, &p)
                .is_empty()
        );
        // In view but not in the scan: it left.
        let mut m = ObstacleMemory::new(10.0);
        m.update(&[ahead], Pose2::new(0.0, 0.0, 0.0), 0.0, &p);
        assert!(m.update(&[], Pose2::new(0.0, 0.0, 0.1), 0.5, &p).is_empty());
    }

    #[test]
    fn ob_test_sees_the_corridor_only() {
        let pose = Pose2::new(0.0, 0.0, 0.0);
        let hw = 0.7;
        assert!(obstacle_on_the_way(pose, (5.0, 0.0), [(2.0, 0.5)], hw));
        assert!(!obstacle_on_the_way(pose, (5.0, 0.0), [(2.0, 0.9)], hw));
        assert!(
            !obstacle_on_the_way(pose, (5.0, 0.0), [(-1.0, 0.0)], hw),
            "behind"
        );
        assert!(
            !obstacle_on_the_way(pose, (5.0, 0.0), [(6.0, 0.0)], hw),
            "beyond the via point"
        );
        assert!(!obstacle_on_the_way(
            pose,
            (5.0, 0.0),
            [(f64::NAN, 0.0)],
            hw
        ));
        let d = [Obstacle {
            x_m: 2.0,
            y_m: 1.0,
            r_m: 0.4,
        }];
        assert!(disk_on_the_way(pose, (5.0, 0.0), &d, hw));
        assert!(!disk_on_the_way(pose, (5.0, 0.0), &d, 0.5));
    }

    #[test]
    fn invalid_scans_and_error_codes_give_no_points() {
        let p = params();
        let mut scan = synthesize_scan(
            Pose2::default(),
            &p.obstacles,
            &[],
            &[[1.0, -1.0, 1.0, 1.0]],
            0.0,
            None,
        );
        assert!(!scan_to_points(&scan, Pose2::default(), &p.obstacles).is_empty());
        assert!(scan_to_points(&scan, Pose2::new(f64::NAN, 0.0, 0.0), &p.obstacles).is_empty());
        scan.ranges_mm.iter_mut().for_each(|r| *r = 5);
        assert!(scan_to_points(&scan, Pose2::default(), &p.obstacles).is_empty());
        scan.flags = 0;
        assert!(scan_to_points(&scan, Pose2::default(), &p.obstacles).is_empty());
    }
}
