//! The action process on the live mesh: simulator, drivers, PLC bridge and
//! action as real processes; the test plays the sequencer (its command,
//! refreshed as the sequencer does, by [`Commander`]).

use harness::{TestMesh, wait_until};
use shared::clock::now_ns;
use shared::commander::Commander;
use shared::geometry::wrap;
use shared::msg::{ActionCommand, ActionMode};
use shared::topics;
use std::time::{Duration, Instant};

fn start(name: &str) -> TestMesh {
    let mut t = TestMesh::new(name);
    t.start_sim()
        .spawn("plc-bridge")
        .spawn("nav200")
        .spawn("lrf")
        .spawn("action");
    t
}

fn configuration(seq: u64, x: f64, y: f64, theta: f64) -> ActionCommand {
    ActionCommand {
        stamp_ns: now_ns(),
        seq,
        step_id: 1,
        mode: ActionMode::Configuration as u8,
        goal_x_m: x,
        goal_y_m: y,
        goal_theta_rad: theta,
        v_max_mps: 0.8,
        ..Default::default()
    }
}

#[test]
fn a_configuration_goal_is_reached_on_the_live_mesh() {
    let t = start("action_goal");
    let obs = t.observer();
    let truth = obs.subscriber(topics::SIM_TRUTH).unwrap();
    let poses = obs.subscriber(topics::POSE).unwrap();
    let status = obs.subscriber(topics::ACTION_STATUS).unwrap();
    let commands = Commander::with_defaults(&t.domain).unwrap();
    t.wait_for(Duration::from_secs(30), "no pose", || {
        poses.latest().unwrap().filter(|p| p.valid)
    });
    // The warehouse's home is (3, 3, 0): a goal ahead, offset and turned.
    let (gx, gy, gth) = (6.0, 3.6, 0.15);
    commands.send(configuration(1, gx, gy, gth));
    let started = Instant::now();
    let done = t.wait_for(Duration::from_secs(90), "goal not reached", || {
        status
            .latest()
            .unwrap()
            .filter(|s| s.command_seq == 1 && s.reached)
    });
    let secs = started.elapsed().as_secs_f64();
    // Let it come to rest, then look at the truth.
    let rest = wait_until(Duration::from_secs(5), || {
        truth.latest().unwrap().filter(|s| s.v_mps.abs() < 1e-3)
    })
    .expect("the vehicle did not come to rest");
    let pos_err = (rest.x_m - gx).hypot(rest.y_m - gy);
    let th_err = wrap(rest.theta_rad - gth).abs();
    eprintln!(
        "live configuration control: reached in {secs:.1} s, true error {:.1} mm / {:.2} deg (action's own estimate {:.1} mm), collisions {}",
        pos_err * 1000.0,
        th_err.to_degrees(),
        done.distance_m * 1000.0,
        rest.collisions
    );
    assert_eq!(rest.collisions, 0);
    // The NAV200's noise (4 mm) and 8 Hz rate are in this loop.
    assert!(pos_err < 0.03, "position error {pos_err} m");
    assert!(
        th_err < 1.5f64.to_radians(),
        "heading error {} deg",
        th_err.to_degrees()
    );
}

#[test]
fn a_stale_pose_stops_the_vehicle() {
    let mut t = start("action_stale");
    let obs = t.observer();
    let truth = obs.subscriber(topics::SIM_TRUTH).unwrap();
    let poses = obs.subscriber(topics::POSE).unwrap();
    let commands = Commander::with_defaults(&t.domain).unwrap();
    t.wait_for(Duration::from_secs(30), "no pose", || {
        poses.latest().unwrap().filter(|p| p.valid)
    });
    commands.send(configuration(1, 14.0, 3.0, 0.0));
    t.wait_for(Duration::from_secs(30), "never moved", || {
        truth.latest().unwrap().filter(|s| s.v_mps > 0.2)
    });
    let v0 = truth.latest().unwrap().map_or(0.8, |s| s.v_mps);
    t.kill("nav200");
    let killed = Instant::now();
    let zero = t.wait_for(Duration::from_secs(3), "set-point not zeroed", || {
        truth
            .latest()
            .unwrap()
            .filter(|s| s.plc_setpoint_v_mps == 0.0)
    });
    let zero_ms = killed.elapsed().as_secs_f64() * 1000.0;
    wait_until(Duration::from_secs(5), || {
        truth.latest().unwrap().filter(|s| s.v_mps.abs() < 1e-6)
    })
    .expect("the vehicle did not stop");
    let stop_ms = killed.elapsed().as_secs_f64() * 1000.0;
    eprintln!(
        "NAV200 killed at {v0:.2} m/s: zero set-point after {zero_ms:.0} ms (pose deadline 300 ms, then the protective stop's ramp), at rest after {stop_ms:.0} ms"
    );
    assert!(zero.collisions == 0);
    // The deadline (300 ms) runs from the last fix, up to 100 ms before the
    // kill; the action checks it every step (50 ms) and ramps down at the
    // stop deceleration (it may still speed up until the deadline); 150 ms
    // of slack for a loaded machine.
    let cfg = harness::vehicle_config();
    let ramp_ms = (v0 + 0.3 * cfg.limits.accel_max_mps2) / cfg.safety.stop_decel_mps2 * 1000.0;
    assert!(
        zero_ms < 300.0 + 50.0 + ramp_ms + 150.0,
        "zero after {zero_ms} ms"
    );
}
