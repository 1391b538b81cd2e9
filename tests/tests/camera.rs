//! The camera process end to end: the simulator renders what the webcam sees
//! onto sim/frame, the camera process detects the pallet's AprilTag and
//! publishes resource/pallet; the simulator's truth is the reference.

use harness::{TestMesh, wait_until, warehouse_with_start};
use shared::geometry::wrap;
use shared::topics;
use std::time::{Duration, Instant};

#[test]
fn the_pallet_seen_on_simulated_frames_matches_the_truth() {
    let mut t = TestMesh::new("camera_e2e");
    // The warehouse, with the vehicle 3.5 m in front of the pick-up pallet.
    let file = t.write_map(&warehouse_with_start(
        r#"start = { name = "before_pickup", x_m = 24.0, y_m = 12.1, theta_rad = 0.05 }"#,
    ));
    t.set(&format!("site.map=\"{}\"", file.display()))
        .set("sim.render_camera=true");
    // The camera rides on the fork carriage: it needs the fork height (the bridge).
    t.start_sim()
        .spawn("plc-bridge")
        .spawn("nav200")
        .spawn("camera");
    let obs = t.observer();
    let pallets = obs.subscriber(topics::PALLET).unwrap();
    let truth = obs.subscriber(topics::SIM_TRUTH).unwrap();
    let tr = wait_until(Duration::from_secs(20), || truth.latest().unwrap()).expect("truth");
    let start = Instant::now();
    let mut seen = Vec::new();
    while start.elapsed() < Duration::from_secs(60) && seen.len() < 4 {
        if let Some(p) = pallets.wait(Duration::from_millis(200)).unwrap()
            && p.valid
        {
            seen.push(p);
        }
    }
    assert!(
        seen.len() >= 4,
        "{} valid pallet estimates\n{}",
        seen.len(),
        t.logs()
    );
    let (mut worst_pos, mut worst_th, mut ages) = (0.0f64, 0.0f64, Vec::new());
    let tr = tr.pallets()[0];
    for p in &seen {
        assert_eq!(p.tag_id, 1);
        assert!(p.frame_stamp_ns > 0 && p.frame_stamp_ns < p.stamp_ns);
        worst_pos = worst_pos.max((p.x_m - tr.x_m).hypot(p.y_m - tr.y_m));
        worst_th = worst_th.max(wrap(p.theta_rad - tr.theta_rad).abs());
        assert!((p.z_m - tr.z_m).abs() < 0.02, "{p:?}");
        ages.push((p.stamp_ns - p.frame_stamp_ns) as f64 * 1e-6);
    }
    ages.sort_by(f64::total_cmp);
    eprintln!(
        "camera e2e: {} valid estimates, worst {:.1} mm / {:.2} deg, frame stamp -> published median {:.0} ms",
        seen.len(),
        worst_pos * 1000.0,
        worst_th.to_degrees(),
        ages[ages.len() / 2]
    );
    // The camera alone meets 2 cm and 1.5 degrees on rendered frames (its own
    // tests); here the NAV200's pose noise (4 mm, 0.002 rad at 3.5 m) is in the
    // chain too.
    assert!(worst_pos < 0.03, "position error {worst_pos} m");
    assert!(
        worst_th < 1.5f64.to_radians(),
        "heading error {} deg",
        worst_th.to_degrees()
    );
}
