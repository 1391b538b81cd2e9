//! Drivers survive what real devices do: a port that is not there yet, corrupt
//! frames, a device that stops answering, an error status. Faults are scheduled
//! in the simulator's emulators (`sim.faults`), the drivers are unchanged.

use harness::TestMesh;
use shared::msg::scan_flags;
use shared::topics;
use std::time::{Duration, Instant};

#[test]
fn drivers_wait_for_ports_that_are_not_there_yet() {
    let mut t = TestMesh::new("late_ports");
    t.spawn("nav200").spawn("lrf").spawn("plc-bridge");
    std::thread::sleep(Duration::from_millis(1500));
    for p in ["nav200", "lrf", "plc-bridge"] {
        assert!(
            t.log(p).contains("cannot open"),
            "{p} did not report the missing port\n{}",
            t.logs()
        );
    }
    t.start_sim();
    let obs = t.observer();
    let poses = obs.subscriber(topics::POSE).unwrap();
    let scans = obs.subscriber(topics::SCAN).unwrap();
    let vehicle = obs.subscriber(topics::VEHICLE).unwrap();
    t.wait_for(Duration::from_secs(20), "no pose", || {
        poses.latest().unwrap().filter(|p| p.valid)
    });
    t.wait_for(Duration::from_secs(20), "no scan", || {
        scans.latest().unwrap().filter(|s| s.is_valid())
    });
    t.wait_for(Duration::from_secs(20), "no vehicle state", || {
        vehicle.latest().unwrap()
    });
    assert!(t.log("lrf").contains("opened after"), "{}", t.log("lrf"));
}

#[test]
fn corrupt_frames_are_counted_and_dropped_and_good_ones_still_flow() {
    let mut t = TestMesh::new("corrupt");
    t.set(r#"sim.faults=[{device="lrf",kind="corrupt",at_s=0.0,for_s=1000.0,ratio=0.3},{device="nav200",kind="corrupt",at_s=0.0,for_s=1000.0,ratio=0.3},{device="plc",kind="corrupt",at_s=0.0,for_s=1000.0,ratio=0.2}]"#);
    t.start_sim()
        .spawn("nav200")
        .spawn("lrf")
        .spawn("plc-bridge");
    let obs = t.observer();
    let poses = obs.subscriber(topics::POSE).unwrap();
    let scans = obs.subscriber(topics::SCAN).unwrap();
    let vehicle = obs.subscriber(topics::VEHICLE).unwrap();
    let start = Instant::now();
    let (mut good_scans, mut good_poses, mut last_scan, mut last_pose, mut last_vehicle) =
        (0, 0, None, None, None);
    while start.elapsed() < Duration::from_secs(8) {
        if let Some(s) = scans.latest().unwrap() {
            if s.is_valid() {
                good_scans += 1;
                // A scan that got through has every value: none was half-parsed.
                assert_eq!(s.count as usize, shared::msg::SCAN_STEPS);
            }
            last_scan = Some(s);
        }
        if let Some(p) = poses.latest().unwrap() {
            if p.valid {
                good_poses += 1;
                assert!(
                    p.x_m.abs() < 100.0 && p.y_m.abs() < 100.0,
                    "garbage accepted: {p:?}"
                );
            }
            last_pose = Some(p);
        }
        last_vehicle = vehicle.latest().unwrap().or(last_vehicle);
        std::thread::sleep(Duration::from_millis(20));
    }
    let (s, p, v) = (
        last_scan.expect("scans"),
        last_pose.expect("poses"),
        last_vehicle.expect("vehicle"),
    );
    eprintln!(
        "with 30% corrupt replies: {good_scans} good scans ({} lines dropped), {good_poses} good poses ({} frames dropped), PLC link errors {}",
        s.dropped_lines, p.dropped_frames, v.link_errors
    );
    assert!(s.dropped_lines > 0 && p.dropped_frames > 0 && v.link_errors > 0);
    assert!(
        good_scans >= 10 && good_poses >= 10,
        "{good_scans} scans, {good_poses} poses\n{}",
        t.logs()
    );
}

#[test]
fn a_silent_laser_is_reinitialised_and_an_error_status_is_reported() {
    let mut t = TestMesh::new("silent_lrf");
    t.set(r#"sim.faults=[{device="lrf",kind="silent",at_s=4.0,for_s=2.0},{device="lrf",kind="error",at_s=9.0,for_s=2.0}]"#);
    t.start_sim().spawn("lrf");
    let obs = t.observer();
    let scans = obs.subscriber(topics::SCAN).unwrap();
    let start = Instant::now();
    let (mut resync, mut device_error, mut valid_after_silence, mut valid_after_error) =
        (false, false, false, false);
    while start.elapsed() < Duration::from_secs(20) && !valid_after_error {
        if let Some(s) = scans.wait(Duration::from_millis(100)).unwrap() {
            let t_s = start.elapsed().as_secs_f64();
            resync |= s.flags & scan_flags::RESYNC != 0;
            device_error |= s.flags & scan_flags::DEVICE_ERROR != 0;
            if s.is_valid() && resync && t_s > 6.0 {
                valid_after_silence = true;
            }
            if s.is_valid() && device_error {
                valid_after_error = true;
            }
        }
    }
    let log = t.log("lrf");
    assert!(
        resync && valid_after_silence,
        "no re-initialisation after silence\n{log}"
    );
    assert!(
        device_error,
        "error status not reported on the topic\n{log}"
    );
    assert!(valid_after_error, "no recovery after the error\n{log}");
}

#[test]
fn a_nav200_error_answer_is_reported_as_no_position_and_recovered() {
    let mut t = TestMesh::new("nav_error");
    t.set(r#"sim.faults=[{device="nav200",kind="error",at_s=4.0,for_s=1.5}]"#);
    t.start_sim().spawn("nav200");
    let obs = t.observer();
    let poses = obs.subscriber(topics::POSE).unwrap();
    let start = Instant::now();
    let (mut invalid, mut recovered) = (false, false);
    while start.elapsed() < Duration::from_secs(15) && !recovered {
        if let Some(p) = poses.wait(Duration::from_millis(100)).unwrap() {
            invalid |= !p.valid && start.elapsed() > Duration::from_secs(3);
            recovered = invalid && p.valid;
        }
    }
    assert!(
        invalid && recovered,
        "invalid {invalid} recovered {recovered}\n{}",
        t.log("nav200")
    );
}
