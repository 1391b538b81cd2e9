//! Rendered views for tests, benchmarks and examples: a vehicle somewhere in
//! the world and a pallet at a given range, bearing and relative heading from
//! its camera, rendered with the simulator's renderer.

use crate::{Block, RenderOptions, Renderer, Scene, SimPallet};
use camera::geometry::CameraModel;
use camera::geometry::{PLATE_GAP_M, body_in_world, camera_in_body};
use camera::{CameraConfig, Estimate, Measurer, PalletPose, Tracker};
use shared::geometry::{Pose2, wrap};

#[derive(Debug, Clone, Copy)]
pub struct View {
    pub vehicle: Pose2,
    pub fork_m: f64,
    /// Camera to tag centre, horizontal.
    pub range_m: f64,
    /// Of the tag centre from the camera's optical axis (left positive).
    pub bearing_rad: f64,
    /// Pallet heading relative to the vehicle's.
    pub rel_heading_rad: f64,
    pub tag_id: u32,
    pub noise_dn: f64,
    pub blur_px: f64,
    pub seed: u64,
}

impl View {
    pub fn new(range_m: f64, bearing_deg: f64, rel_heading_deg: f64) -> Self {
        Self {
            vehicle: Pose2::new(10.0, 5.0, 0.7),
            fork_m: 0.0,
            range_m,
            bearing_rad: bearing_deg.to_radians(),
            rel_heading_rad: rel_heading_deg.to_radians(),
            tag_id: CameraConfig::default().tag_id,
            noise_dn: 2.0,
            blur_px: 0.0,
            seed: 1,
        }
    }

    /// T_WC of this view.
    pub fn camera_pose(&self, cam: &CameraConfig) -> nalgebra::Isometry3<f64> {
        let lift = if cam.on_carriage { self.fork_m } else { 0.0 };
        body_in_world(&self.vehicle) * camera_in_body(&cam.mount, lift)
    }

    /// The true pallet configuration of this view.
    pub fn pallet(&self, cam: &CameraConfig) -> PalletPose {
        let lift = if cam.on_carriage { self.fork_m } else { 0.0 };
        let wc = body_in_world(&self.vehicle) * camera_in_body(&cam.mount, lift);
        let tag = cam.tag_placement();
        let dir = self.vehicle.theta + cam.mount.yaw_rad + self.bearing_rad;
        let (tx, ty) = (
            wc.translation.x + self.range_m * dir.cos(),
            wc.translation.y + self.range_m * dir.sin(),
        );
        let th = wrap(self.vehicle.theta + self.rel_heading_rad);
        let (s, c) = th.sin_cos();
        // Tag centre = face reference + R(th) (-gap, offset_y) + offset_z up.
        let x = tx - (-PLATE_GAP_M * c - tag.offset_y_m * s);
        let y = ty - (-PLATE_GAP_M * s + tag.offset_y_m * c);
        // The pallet at the fork's height (as the sequencer lifts the fork to
        // the station's level before it looks), a few cm off, never below the floor.
        let z = (self.fork_m + 0.02 * (self.seed % 5) as f64 - 0.04).max(0.0);
        PalletPose::new(x, y, th, z)
    }

    pub fn scene(&self, cam: &CameraConfig) -> Scene {
        let mut s = Scene::new();
        s.add_pallet(
            &SimPallet {
                pose: self.pallet(cam),
                tag_id: self.tag_id,
            },
            &cam.tag_placement(),
            &Default::default(),
        );
        // A back wall behind, as in an aisle.
        let (c, sn) = self.vehicle.theta.sin_cos();
        let (fx, fy) = (self.vehicle.x + 7.0 * sn, self.vehicle.y + 7.0 * c);
        s.add_wall(
            [fx - 8.0 * c, fy + 8.0 * sn],
            [fx + 8.0 * c, fy - 8.0 * sn],
            2.5,
        );
        s
    }

    pub fn render(&self, cam: &CameraConfig, extra: &[Block]) -> Vec<u8> {
        let mut scene = self.scene(cam);
        for b in extra {
            scene.add_block(*b);
        }
        let mut r = Renderer::new(
            cam,
            scene,
            RenderOptions {
                noise_dn: self.noise_dn,
                seed: self.seed,
                blur_px: self.blur_px,
            },
        );
        let mut img = vec![0u8; cam.intrinsics().width * cam.intrinsics().height];
        r.render(&self.vehicle, self.fork_m, &mut img);
        if let Some(dir) = std::env::var_os("FORKMESH_CAMERA_DUMP") {
            let _ = dump_pgm(
                &std::path::Path::new(&dir).join(format!("view_{}.pgm", self.seed)),
                &img,
                cam,
            );
        }
        img
    }

    /// Measure a rendered image of this view with a fresh tracker.
    pub fn estimate(&self, cam: &CameraConfig, m: &mut Measurer, img: &[u8]) -> Estimate {
        let k = cam.intrinsics();
        let meas = m.measure(1_000_000_000, img, k.width, k.height);
        let lift = if cam.on_carriage { self.fork_m } else { 0.0 };
        Tracker::new(cam).update(&meas, Some(self.vehicle), lift)
    }
}

/// Errors of an estimate: horizontal position, heading, height.
pub fn errors(e: &Estimate, truth: &PalletPose) -> (f64, f64, f64) {
    (
        (e.pallet.x_m - truth.x_m).hypot(e.pallet.y_m - truth.y_m),
        wrap(e.pallet.theta_rad - truth.theta_rad).abs(),
        (e.pallet.z_m - truth.z_m).abs(),
    )
}

/// A deterministic stream of uniform numbers (the tests' own, no dependency).
pub struct Uniform(u64);

impl Uniform {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub fn next(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        lo + (hi - lo) * ((z >> 11) as f64 / (1u64 << 53) as f64)
    }
}

/// Write a frame as a binary PGM (for a person to look at).
pub fn dump_pgm(path: &std::path::Path, pixels: &[u8], cam: &CameraConfig) -> std::io::Result<()> {
    use std::io::Write;
    let mut f = std::fs::File::create(path)?;
    write!(f, "P5\n{} {}\n255\n", cam.width_px, cam.height_px)?;
    f.write_all(pixels)
}
