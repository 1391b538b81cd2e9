//! The reflexive layer end to end: simulator + NAV200 + URG-04LX drivers + PLC
//! bridge as real processes over pseudo-terminals and iceoryx2.

use harness::{TestMesh, wait_until};
use shared::clock::now_ns;
use shared::geometry::wrap;
use shared::msg::{CommandMode, MotorCommand, Pose, plc_status};
use shared::topics;
use std::time::{Duration, Instant};

fn start(name: &str) -> TestMesh {
    let mut t = TestMesh::new(name);
    t.start_sim()
        .spawn("plc-bridge")
        .spawn("nav200")
        .spawn("lrf");
    t
}

#[test]
fn a_constant_jog_follows_the_arc_of_the_kinematic_model() {
    let mut t = start("jog_arc");
    let obs = t.observer();
    let poses = obs.subscriber(topics::POSE).unwrap();
    let vehicle = obs.subscriber(topics::VEHICLE).unwrap();
    t.wait_for(Duration::from_secs(20), "no vehicle state", || {
        vehicle.latest().unwrap()
    });
    let p0 = t.wait_for(Duration::from_secs(20), "no pose", || {
        poses.latest().unwrap().filter(|p| p.valid)
    });
    let (v, delta): (f64, f64) = (0.4, -0.25);
    t.spawn_args(
        "drive",
        &["drive", "--v", "0.4", "--steer", "-0.25", "--for", "5"],
    );
    let mut track: Vec<Pose> = Vec::new();
    let mut speeds = Vec::new();
    let started = Instant::now();
    let deadline = started + Duration::from_secs(12);
    while Instant::now() < deadline && t.wait_exit("drive", Duration::ZERO).is_none() {
        if let Some(p) = poses.wait(Duration::from_millis(150)).unwrap()
            && p.valid
        {
            track.push(p);
        }
        if let Some(s) = vehicle.latest().unwrap() {
            // Cruising: after the start-up lag, before the jog ends (5 s).
            if (2.0..4.5).contains(&started.elapsed().as_secs_f64()) {
                speeds.push(s.speed_mps);
            }
        }
    }
    let l: f64 = 1.2;
    let r = l / delta.abs().tan();
    // delta < 0 turns counter-clockwise: the centre is to the vehicle's left.
    let side = -delta.signum();
    let (cx, cy) = (
        p0.x_m - side * r * p0.theta_rad.sin(),
        p0.y_m + side * r * p0.theta_rad.cos(),
    );
    let moving: Vec<&Pose> = track
        .iter()
        .filter(|p| (p.x_m - p0.x_m).hypot(p.y_m - p0.y_m) > 0.2)
        .collect();
    assert!(
        moving.len() > 20,
        "only {} poses while moving\n{}",
        moving.len(),
        t.logs()
    );
    let (mut worst_r, mut worst_th) = (0.0f64, 0.0f64);
    for p in &moving {
        let d = (p.x_m - cx).hypot(p.y_m - cy);
        worst_r = worst_r.max((d - r).abs());
        let tangent = (p.y_m - cy).atan2(p.x_m - cx) + side * std::f64::consts::FRAC_PI_2;
        worst_th = worst_th.max(wrap(p.theta_rad - tangent).abs());
    }
    let last = moving.last().unwrap();
    let arc = r * wrap(last.theta_rad - p0.theta_rad).abs();
    eprintln!(
        "arc: R {r:.3} m, {} poses, worst radial error {worst_r:.3} m, worst heading error {worst_th:.4} rad, arc {arc:.2} m",
        moving.len()
    );
    // Noise 4 mm, the steering lag at the start and the PLC's speed error.
    assert!(worst_r < 0.06, "radial error {worst_r} m");
    assert!(worst_th < 0.03, "heading error {worst_th} rad");
    // About v * 5 s less the start-up lag.
    assert!((1.6..=2.1).contains(&arc), "arc length {arc} m");
    // The PLC's speed within its bounded error (friction against a P gain).
    let cruise = &speeds;
    assert!(cruise.len() > 5, "{cruise:?}");
    let worst_v = cruise.iter().map(|s| (s - v).abs()).fold(0.0f64, f64::max);
    assert!(worst_v < 0.05, "PLC speed off by {worst_v} m/s: {cruise:?}");
}

#[test]
fn killing_the_bridge_trips_the_plc_and_the_vehicle_stops() {
    let mut t = start("kill_bridge");
    let obs = t.observer();
    let truth = obs.subscriber(topics::SIM_TRUTH).unwrap();
    t.spawn_args("drive", &["drive", "--v", "0.5", "--for", "20"]);
    t.wait_for(Duration::from_secs(20), "never reached speed", || {
        truth.latest().unwrap().filter(|s| s.v_mps > 0.45)
    });
    t.kill("plc-bridge");
    let killed = Instant::now();
    let tripped = wait_until(Duration::from_secs(3), || {
        truth
            .latest()
            .unwrap()
            .filter(|s| s.plc_status & plc_status::WATCHDOG_TRIPPED != 0)
    })
    .expect("the PLC did not trip");
    let trip_ms = killed.elapsed().as_secs_f64() * 1000.0;
    assert_eq!(tripped.plc_setpoint_v_mps, 0.0);
    wait_until(Duration::from_secs(5), || {
        truth.latest().unwrap().filter(|s| s.v_mps.abs() < 1e-6)
    })
    .expect("the vehicle did not stop");
    let stop_ms = killed.elapsed().as_secs_f64() * 1000.0;
    eprintln!(
        "bridge killed: PLC tripped after {trip_ms:.0} ms, vehicle stopped after {stop_ms:.0} ms"
    );
    // The watchdog is 200 ms; the truth topic comes every 10 ms.
    assert!(trip_ms < 400.0, "trip after {trip_ms} ms");
}

#[test]
fn a_stale_motor_command_gives_zero_setpoints_within_the_deadline() {
    let t = start("stale_command");
    let obs = t.observer();
    let truth = obs.subscriber(topics::SIM_TRUTH).unwrap();
    let vehicle = obs.subscriber(topics::VEHICLE).unwrap();
    let commands = obs.publisher(topics::MOTOR_COMMAND).unwrap();
    let mut seq = 0;
    let mut publish = |v: f64| {
        seq += 1;
        commands
            .publish(MotorCommand {
                stamp_ns: now_ns(),
                source_stamp_ns: now_ns(),
                seq,
                v_mps: v,
                mode: CommandMode::Auto as u8,
                fault_reset: seq < 4,
                ..Default::default()
            })
            .unwrap();
    };
    let start = Instant::now();
    let mut reached = false;
    while start.elapsed() < Duration::from_secs(20) && !reached {
        publish(0.3);
        std::thread::sleep(Duration::from_millis(50));
        reached = truth
            .latest()
            .unwrap()
            .is_some_and(|s| s.plc_setpoint_v_mps > 0.29)
            && start.elapsed() > Duration::from_secs(1);
    }
    assert!(reached, "set-point never reached the PLC\n{}", t.logs());
    publish(0.3);
    let last = Instant::now();
    t.wait_for(
        Duration::from_secs(2),
        "set-points never went to zero",
        || {
            truth
                .latest()
                .unwrap()
                .filter(|s| s.plc_setpoint_v_mps == 0.0)
        },
    );
    let zero_ms = last.elapsed().as_secs_f64() * 1000.0;
    let state = vehicle.latest().unwrap().expect("vehicle state");
    eprintln!(
        "stale command: zero set-points at the PLC {zero_ms:.0} ms after the last command (deadline 150 ms)"
    );
    assert!(state.stale_cycles > 0);
    // Deadline 150 ms + one bridge cycle (20 ms) + two transactions + the truth period.
    assert!(
        zero_ms <= 150.0 + 20.0 + 30.0 + 10.0 + 40.0,
        "zero after {zero_ms} ms"
    );
    assert!(
        zero_ms >= 140.0,
        "zero too early ({zero_ms} ms): the deadline is not what was configured"
    );
}
