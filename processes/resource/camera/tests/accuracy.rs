//! Issue 4: accuracy over rendered frames. Pallet 1-4 m ahead, bearing within
//! the field of view (the whole tag plate in the image), relative heading
//! +-30 deg; position error <= 2 cm and heading error <= 1.5 deg in at least
//! 95% of the frames. A frame reported not valid counts as a failure: every
//! frame here shows the tag in full.

use camera::CameraModel;
use camera::{CameraConfig, Measurer};
use render::testkit::{Uniform, View, errors};

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * p).round() as usize]
}

#[test]
fn pose_accuracy_over_rendered_frames() {
    accuracy(120, 2.0, 0.0, 4);
}

/// The same with a blurred, noisier camera (a webcam is rarely box-sharp).
#[test]
fn pose_accuracy_with_optical_blur_and_more_noise() {
    accuracy(60, 3.0, 0.7, 5);
}

fn accuracy(frames: usize, noise_dn: f64, blur_px: f64, seed: u64) {
    println!("{frames} frames, noise {noise_dn} DN, blur {blur_px} px");
    let cam = CameraConfig::default();
    let k = cam.intrinsics();
    let mut u = Uniform::new(seed);
    let views: Vec<View> = (0..frames)
        .map(|i| {
            let range = u.next(1.0, 4.0);
            // Keep the whole plate (10 cells) and one pixel in the image.
            let plate_half = (cam.tag_size_m * 10.0 / 8.0 / 2.0 / range).atan();
            let max_bearing = k.hfov_rad() / 2.0 - plate_half - 2.0 / k.fx;
            let mut v = View::new(range, 0.0, 0.0);
            v.bearing_rad = u.next(-max_bearing, max_bearing);
            v.rel_heading_rad = u.next(-30.0, 30.0).to_radians();
            v.vehicle = shared::geometry::Pose2::new(
                u.next(-20.0, 20.0),
                u.next(-20.0, 20.0),
                u.next(-3.1, 3.1),
            );
            v.fork_m = u.next(0.0, 0.5);
            v.seed = i as u64 + 1;
            v.noise_dn = noise_dn;
            v.blur_px = blur_px;
            v
        })
        .collect();
    // Two threads: the machine has two cores.
    let results: Vec<(View, camera::Estimate)> = std::thread::scope(|s| {
        let halves: Vec<_> = views
            .chunks(frames.div_ceil(2))
            .map(|chunk| {
                let cam = cam.clone();
                s.spawn(move || {
                    let mut m = Measurer::new(&cam).unwrap();
                    chunk
                        .iter()
                        .map(|v| (*v, v.estimate(&cam, &mut m, &v.render(&cam, &[]))))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        halves.into_iter().flat_map(|h| h.join().unwrap()).collect()
    });
    let mut pos = Vec::new();
    let mut head = Vec::new();
    let mut height = Vec::new();
    let mut normalised = Vec::new();
    let mut good = 0;
    let mut invalid = 0;
    let mut worst: Option<(f64, View, camera::Estimate)> = None;
    for (v, e) in &results {
        let truth = v.pallet(&cam);
        if !e.valid {
            invalid += 1;
            println!(
                "not valid: range {:.2} m bearing {:+.1} deg rel {:+.1} deg: {:?}",
                v.range_m,
                v.bearing_rad.to_degrees(),
                v.rel_heading_rad.to_degrees(),
                e.rejection
            );
            continue;
        }
        let (dp, dh, dz) = errors(e, &truth);
        pos.push(dp);
        head.push(dh);
        height.push(dz);
        normalised.push((dp / e.sigma_m, dh / e.sigma_rad));
        if dp <= 0.02 && dh <= 1.5f64.to_radians() {
            good += 1;
        }
        // Worst case: the larger error relative to its tolerance.
        let score = (dp / 0.02).max(dh / 1.5f64.to_radians());
        if worst.as_ref().is_none_or(|w| score > w.0) {
            worst = Some((score, *v, *e));
        }
    }
    let share = good as f64 / frames as f64;
    println!(
        "frames {frames}: within tolerance {good} ({:.1}%), not valid {invalid}",
        100.0 * share
    );
    if !pos.is_empty() {
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        println!(
            "position error mm: mean {:.2} p50 {:.2} p95 {:.2} max {:.2}",
            1e3 * mean(&pos),
            1e3 * percentile(&mut pos, 0.5),
            1e3 * percentile(&mut pos, 0.95),
            1e3 * percentile(&mut pos, 1.0)
        );
        println!(
            "heading error deg: mean {:.3} p50 {:.3} p95 {:.3} max {:.3}",
            mean(&head).to_degrees(),
            percentile(&mut head, 0.5).to_degrees(),
            percentile(&mut head, 0.95).to_degrees(),
            percentile(&mut head, 1.0).to_degrees()
        );
        println!(
            "height error mm: p50 {:.2} max {:.2}",
            1e3 * percentile(&mut height, 0.5),
            1e3 * percentile(&mut height, 1.0)
        );
    }
    if !normalised.is_empty() {
        let mut np: Vec<f64> = normalised.iter().map(|n| n.0).collect();
        let mut nh: Vec<f64> = normalised.iter().map(|n| n.1).collect();
        println!(
            "error / estimated sigma: position p50 {:.2} p95 {:.2}; heading p50 {:.2} p95 {:.2}",
            percentile(&mut np, 0.5),
            percentile(&mut np, 0.95),
            percentile(&mut nh, 0.5),
            percentile(&mut nh, 0.95)
        );
    }
    if let Some((_, v, e)) = worst {
        let (dp, dh, dz) = errors(&e, &v.pallet(&cam));
        println!(
            "worst: range {:.2} m bearing {:+.1} deg rel heading {:+.1} deg: position {:.2} mm heading {:.3} deg height {:.2} mm quality {:.2}",
            v.range_m,
            v.bearing_rad.to_degrees(),
            v.rel_heading_rad.to_degrees(),
            1e3 * dp,
            dh.to_degrees(),
            1e3 * dz,
            e.quality
        );
    }
    assert!(
        share >= 0.95,
        "only {:.1}% of the frames within 2 cm and 1.5 deg",
        100.0 * share
    );
}
