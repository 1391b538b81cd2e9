//! A URG-04LX scan synthesised by ray-casting obstacle disks and wall
//! segments: 682 steps (44..=725), angle = (step - 384) 2 pi / 1024 in the
//! sensor frame, 4 m range, no echo = error code 0. Used by the offline
//! simulator and the tests; the live mesh gets its scans from the LRF.

use crate::control::{Obstacle, ObstacleParams, Pose2};
use rand::RngCore;
use rand_distr::{Distribution, Normal};
use shared::geometry::{ray_disk, ray_segment};
use shared::msg::{SCAN_STEPS, Scan, scan_flags};

pub const FIRST_STEP: u16 = 44;
pub const FRONT_STEP: i32 = 384;
pub const STEPS_PER_REV: f64 = 1024.0;
/// The synthetic sensor's range limit.
pub const RANGE_M: f64 = 4.0;

/// Bearing of scan index `i` in the sensor frame.
pub fn step_angle(i: usize) -> f64 {
    (FIRST_STEP as i32 + i as i32 - FRONT_STEP) as f64 * 2.0 * std::f64::consts::PI / STEPS_PER_REV
}

/// One scan from the vehicle at `pose` (O_b); Gaussian range noise of
/// `noise_mm` when an rng is given.
pub fn synthesize_scan(
    pose: Pose2,
    p: &ObstacleParams,
    disks: &[Obstacle],
    walls: &[[f64; 4]],
    noise_mm: f64,
    mut rng: Option<&mut dyn RngCore>,
) -> Scan {
    let mut scan = Scan::zeroed();
    scan.first_step = FIRST_STEP;
    scan.count = SCAN_STEPS as u16;
    scan.angle_min_rad = step_angle(0) as f32;
    scan.angle_step_rad = (2.0 * std::f64::consts::PI / STEPS_PER_REV) as f32;
    scan.status = ((b'0' as u16) << 8) | b'0' as u16;
    scan.flags = scan_flags::VALID;
    let sensor = pose.compose(p.lrf_mount.x, p.lrf_mount.y, p.lrf_mount.theta);
    let noise = Normal::new(0.0, noise_mm.max(0.0)).ok();
    for (i, r) in scan.ranges_mm.iter_mut().enumerate() {
        let a = sensor.theta + step_angle(i);
        let (dx, dy) = (a.cos(), a.sin());
        let mut best = f64::INFINITY;
        for o in disks {
            if let Some(t) = ray_disk(sensor.x, sensor.y, dx, dy, o.x_m, o.y_m, o.r_m) {
                best = best.min(t);
            }
        }
        for w in walls {
            if let Some(t) = ray_segment(sensor.x, sensor.y, dx, dy, w) {
                best = best.min(t);
            }
        }
        *r = if best <= RANGE_M {
            let mut mm = best * 1000.0;
            if let (Some(rng), Some(n)) = (rng.as_mut(), noise.as_ref()) {
                mm += n.sample(&mut **rng);
            }
            mm.round().clamp(20.0, 4095.0) as u16
        } else {
            0
        };
    }
    scan
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::testutil::params;
    use rand::{SeedableRng, rngs::StdRng};

    #[test]
    fn geometry_of_the_urg() {
        assert!((step_angle(0) - (-340.0 * 2.0 * std::f64::consts::PI / 1024.0)).abs() < 1e-12);
        assert!(step_angle(340).abs() < 1e-12, "step 384 looks ahead");
        assert!((step_angle(681) - 341.0 * 2.0 * std::f64::consts::PI / 1024.0).abs() < 1e-12);
    }

    #[test]
    fn a_disk_ahead_is_seen_at_its_distance() {
        let p = params();
        let pose = Pose2::new(1.0, 2.0, 0.5);
        let s = pose.compose(p.obstacles.lrf_mount.x, 0.0, 0.0);
        let (cx, cy) = (s.x + 2.0 * 0.5f64.cos(), s.y + 2.0 * 0.5f64.sin());
        let d = [Obstacle {
            x_m: cx,
            y_m: cy,
            r_m: 0.3,
        }];
        let scan = synthesize_scan(pose, &p.obstacles, &d, &[], 0.0, None);
        assert_eq!(scan.ranges_mm[340], 1700);
        assert_eq!(scan.ranges_mm[0], 0, "nothing at -120 degrees");
        let mut rng = StdRng::seed_from_u64(1);
        let noisy = synthesize_scan(pose, &p.obstacles, &d, &[], 10.0, Some(&mut rng));
        assert!((noisy.ranges_mm[340] as i32 - 1700).abs() < 60);
    }
}
