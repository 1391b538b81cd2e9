//! The NAV200 driver against the simulator's emulator.

use harness::TestMesh;
use shared::topics;
use std::time::{Duration, Instant};

#[test]
fn poses_arrive_near_the_truth_at_the_poll_rate() {
    let mut t = TestMesh::new("nav200_pose");
    t.start_sim().spawn("nav200");
    let obs = t.observer();
    let poses = obs.subscriber(topics::POSE).unwrap();
    let truth = obs.subscriber(topics::SIM_TRUTH).unwrap();
    t.wait_for(Duration::from_secs(20), "no valid pose", || {
        poses.latest().unwrap().filter(|p| p.valid)
    });
    let start = Instant::now();
    let mut n = 0;
    let mut worst: f64 = 0.0;
    let mut last_seq = 0;
    while start.elapsed() < Duration::from_secs(3) {
        if let Some(p) = poses.wait(Duration::from_millis(200)).unwrap() {
            let tr = truth.latest().unwrap().expect("truth");
            assert!(p.valid, "{p:?}");
            assert!(p.seq > last_seq);
            last_seq = p.seq;
            worst = worst.max((p.x_m - tr.x_m).hypot(p.y_m - tr.y_m));
            assert!((p.theta_rad - tr.theta_rad).abs() < 0.02, "{p:?} vs {tr:?}");
            assert!(p.reflectors >= 3 && p.quality <= 100);
            n += 1;
        }
    }
    let rate = n as f64 / start.elapsed().as_secs_f64();
    eprintln!("{n} poses, {rate:.1} Hz, worst position error {worst:.4} m");
    // Polled every 100 ms: about 10 Hz (a loaded machine may lose a few).
    assert!((5.0..=11.0).contains(&rate), "pose rate {rate:.1} Hz");
    assert!(worst < 0.03, "worst position error {worst} m");
}

/// A restarted driver finds the unit still positioning and adopts it: no
/// standby and positioning again, which would cost the fix for one
/// revolution (125 ms at 8 Hz). A unit in standby is set up in full.
#[test]
fn a_restarted_driver_adopts_a_unit_still_positioning() {
    let mut t = TestMesh::new("nav200_adopt");
    t.start_sim().spawn("nav200");
    let obs = t.observer();
    let poses = obs.subscriber(topics::POSE).unwrap();
    t.wait_for(Duration::from_secs(20), "no valid pose", || {
        poses.latest().unwrap().filter(|p| p.valid)
    });
    assert!(
        t.log("nav200").contains("NAV200: positioning\n"),
        "{}",
        t.log("nav200")
    );
    t.kill("nav200");
    let killed = shared::clock::now_ns();
    t.spawn_args("successor", &["run", "nav200"]);
    let first = t.wait_for(
        Duration::from_secs(20),
        "no pose from the successor",
        || poses.latest().unwrap().filter(|p| p.stamp_ns > killed),
    );
    // Its very first answer is a fix: the unit never left positioning.
    assert!(first.valid, "{first:?}");
    let log = t.log("successor");
    assert!(log.contains("positioning (the unit was already)"), "{log}");
}
