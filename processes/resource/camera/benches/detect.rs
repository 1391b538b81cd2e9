//! Detection time per frame: `cargo bench -p forkmesh-camera --bench detect`.
//! Renders views with the pallet 1-4 m ahead (the accuracy test's spread), then
//! times the whole measurement of a frame (tag36h11 detection, edge fit, pose)
//! and the detector alone, and the renderer the simulator calls. Percentiles
//! from hdrhistogram, in microseconds. `BENCH_FRAMES` sets the number of
//! timed frames (default 400).

use camera::CameraModel;
use camera::detect::TagDetector;
use camera::{CameraConfig, Measurer};
use hdrhistogram::Histogram;
use render::testkit::{Uniform, View};
use render::{RenderOptions, Renderer};
use std::time::Instant;

fn line(name: &str, h: &Histogram<u64>) {
    println!(
        "{name:<34} n {:>5}  median {:>8.2} ms  p90 {:>8.2} ms  p99 {:>8.2} ms  max {:>8.2} ms",
        h.len(),
        h.value_at_quantile(0.5) as f64 / 1e3,
        h.value_at_quantile(0.9) as f64 / 1e3,
        h.value_at_quantile(0.99) as f64 / 1e3,
        h.max() as f64 / 1e3
    );
}

fn main() {
    let frames: usize = std::env::var("BENCH_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(400);
    let cam = CameraConfig::default();
    let k = cam.intrinsics();
    let mut u = Uniform::new(11);
    let views: Vec<View> = (0..20)
        .map(|i| {
            let range = 1.0 + 3.0 * i as f64 / 19.0;
            let mut v = View::new(range, u.next(-12.0, 12.0), u.next(-30.0, 30.0));
            v.seed = i + 1;
            v
        })
        .collect();
    let mut render = Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).unwrap();
    let images: Vec<Vec<u8>> = views
        .iter()
        .map(|v| {
            let mut r = Renderer::new(&cam, v.scene(&cam), RenderOptions::default());
            let mut img = vec![0u8; k.width * k.height];
            let t = Instant::now();
            r.render(&v.vehicle, v.fork_m, &mut img);
            render.record(t.elapsed().as_micros() as u64).unwrap();
            img
        })
        .collect();
    let mut measurer = Measurer::new(&cam).unwrap();
    let mut detector = TagDetector::new(k.width, k.height).unwrap();
    // Warm up (page faults, caches).
    for img in &images {
        let _ = measurer.measure(1, img, k.width, k.height);
    }
    let mut whole = Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).unwrap();
    let mut detect = Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).unwrap();
    let mut empty = Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).unwrap();
    let mut valid = 0;
    for i in 0..frames {
        let img = &images[i % images.len()];
        let t = Instant::now();
        let m = measurer.measure(i as u64, img, k.width, k.height);
        whole.record(t.elapsed().as_micros() as u64).unwrap();
        valid += m.result.is_ok() as usize;
        let t = Instant::now();
        let d = detector
            .detect_for(img, k.width, k.height, cam.tag_id)
            .unwrap();
        detect.record(t.elapsed().as_micros() as u64).unwrap();
        assert!(!d.is_empty());
    }
    // A frame without a tag: the detector searches at both resolutions.
    let mut blank = View::new(2.0, 0.0, 0.0);
    blank.tag_id = u32::MAX; // no such code: the pallet without a tag
    let mut r = Renderer::new(&cam, blank.scene(&cam), RenderOptions::default());
    let mut img = vec![0u8; k.width * k.height];
    r.render(&blank.vehicle, 0.0, &mut img);
    for i in 0..frames / 4 {
        let t = Instant::now();
        let _ = measurer.measure(i as u64, &img, k.width, k.height);
        empty.record(t.elapsed().as_micros() as u64).unwrap();
    }
    println!(
        "camera detection, {}x{} grey, tag {:.0} mm at 1-4 m, {} cores available",
        k.width,
        k.height,
        cam.tag_size_m * 1e3,
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    line("measure (detect + edges + pose)", &whole);
    line("detector alone (kornia-apriltag)", &detect);
    line("measure, no tag in view", &empty);
    line("render (simulator side)", &render);
    println!("valid measurements: {valid} of {frames}");
}
