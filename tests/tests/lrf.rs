//! The URG-04LX driver against the simulator's emulator: real processes, a real
//! pseudo-terminal, real iceoryx2.

use codecs::scip;
use harness::TestMesh;
use shared::geometry::{Pose2, ray_segment};
use shared::map::Map;
use shared::topics;
use std::time::Duration;

#[test]
fn scans_show_the_walls_of_the_map_at_the_right_ranges() {
    let mut t = TestMesh::new("lrf_walls");
    t.start_sim().spawn("lrf");
    let obs = t.observer();
    let scans = obs.subscriber(topics::SCAN).unwrap();
    let truth = obs.subscriber(topics::SIM_TRUTH).unwrap();
    // Skip the first scans: the driver may still be starting.
    let mut seen = 0;
    let scan = t.wait_for(Duration::from_secs(20), "no valid scans", || {
        let s = scans.latest().unwrap().filter(|s| s.is_valid())?;
        seen += 1;
        (seen >= 3).then_some(s)
    });
    let truth = truth.latest().unwrap().expect("truth");
    assert_eq!(scan.count as usize, shared::msg::SCAN_STEPS);
    assert_eq!(scan.first_step, scip::FIRST_STEP);

    let cfg = harness::vehicle_config();
    let map = Map::load(&harness::repo_root().join("config/maps/warehouse.toml")).unwrap();
    let segments = map.segments();
    let m = cfg.geometry.lrf_mount;
    let sensor =
        Pose2::new(truth.x_m, truth.y_m, truth.theta_rad).compose(m.x_m, m.y_m, m.theta_rad);
    let (mut checked, mut worst) = (0, 0.0f64);
    for i in 0..scan.count as usize {
        let a = sensor.theta + f64::from(scan.angle_rad(i));
        let (dy, dx) = a.sin_cos();
        let expected = segments
            .iter()
            .filter_map(|s| ray_segment(sensor.x, sensor.y, dx, dy, s))
            .fold(f64::INFINITY, f64::min);
        let got = scan.ranges_mm[i];
        if expected * 1000.0 < f64::from(scip::MAX_RANGE_MM) - 50.0 {
            assert!(
                got >= scip::MIN_RANGE_MM,
                "step {i}: error code {got}, expected {expected:.3} m"
            );
            let err = (f64::from(got) - expected * 1000.0).abs();
            worst = worst.max(err);
            checked += 1;
        } else if expected * 1000.0 > f64::from(scip::MAX_RANGE_MM) + 50.0 {
            assert!(
                got < scip::MIN_RANGE_MM,
                "step {i}: {got} mm beyond the sensor's range ({expected:.2} m)"
            );
        }
    }
    assert!(checked > 100, "only {checked} steps see a wall");
    // 10 mm noise: 6 sigma.
    assert!(worst < 60.0, "worst range error {worst:.1} mm");
    eprintln!("{checked} steps checked against the map, worst error {worst:.1} mm");
}

/// A restarted driver adopts the stream its killed predecessor started (no
/// quit, no drain, no start-up exchange); a driver that finds the sensor
/// quiet starts it up in full. Before, every start sent QT, waited 120 ms
/// and went through SCIP2.0, VV, PP, BM and MD: about a quarter of a second.
#[test]
fn a_restarted_driver_adopts_the_running_stream() {
    let mut t = TestMesh::new("lrf_adopt");
    t.start_sim().spawn("lrf");
    let obs = t.observer();
    let scans = obs.subscriber(topics::SCAN).unwrap();
    t.wait_for(Duration::from_secs(20), "no valid scans", || {
        scans.latest().unwrap().filter(|s| s.is_valid())
    });
    assert!(
        t.log("lrf").contains("URG: streaming\n"),
        "{}",
        t.log("lrf")
    );
    t.kill("lrf");
    let killed = shared::clock::now_ns();
    t.spawn_args("successor", &["run", "lrf"]);
    let scan = t.wait_for(
        Duration::from_secs(20),
        "no scan from the successor",
        || {
            scans
                .latest()
                .unwrap()
                .filter(|s| s.is_valid() && s.stamp_ns > killed)
        },
    );
    assert_eq!(scan.count as usize, shared::msg::SCAN_STEPS);
    let log = t.log("successor");
    assert!(log.contains("adopted the stream"), "{log}");
    assert!(!log.contains("SOKUIKI"), "went through the start-up: {log}");
}
