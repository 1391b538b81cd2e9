//! The action process on a live iceoryx2 mesh (its own domain): this test
//! plays the NAV200 driver and the PLC bridge around the vehicle model, in
//! real time, and a laser that sees nothing in range. A commanded
//! configuration goal is reached; when poses stop arriving, the commands
//! ramp to zero from the pose deadline on, at the protective stop's
//! deceleration.

mod common;

use action::control::Pose2;
use action::core::ActionGoal;
use action::process::run_until;
use model::{ModelParams, PlantState, Setpoints, Vehicle};
use shared::ipc::{Domain, Mesh, remove_domain_files};
use shared::msg::{Pose, SCAN_STEPS, Scan, VehicleState, scan_flags};
use shared::topics;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[test]
fn a_goal_is_reached_on_the_mesh_and_a_stale_pose_stops_the_vehicle() {
    let mut cfg = common::config();
    let prefix = format!("fmtest_action_{}_", std::process::id());
    // The action's checkpoints (seen map, carried inputs) in a folder of
    // the test's own, removed at the end.
    let state = std::env::temp_dir().join(format!("{prefix}state"));
    cfg.mission.state_dir = state.clone();
    let domain = Domain {
        prefix: prefix.clone(),
    };
    let goal = Pose2::new(1.5, 0.3, 0.2);
    let stop = Arc::new(AtomicBool::new(false));
    let action = {
        let (cfg, domain, stop) = (cfg.clone(), domain.clone(), stop.clone());
        std::thread::spawn(move || {
            run_until(
                &cfg,
                &domain,
                &ActionGoal::Configuration {
                    goal,
                    direction: None,
                },
                &stop,
            )
        })
    };
    let mesh = Mesh::open("plant", &domain).expect("mesh");
    let poses = mesh.publisher(topics::POSE).expect("pose publisher");
    let vehicle_pub = mesh.publisher(topics::VEHICLE).expect("vehicle publisher");
    let scans = mesh.publisher(topics::SCAN).expect("scan publisher");
    let commands = mesh
        .subscriber(topics::MOTOR_COMMAND)
        .expect("command subscriber");
    let mut vehicle = Vehicle::new(ModelParams::from_config(&cfg), PlantState::default());
    let mut sp = Setpoints::default();
    let start = Instant::now();
    let mut last_cmd_stamp = 0;
    let mut seq = 0;
    let mut at_rest_since: Option<Instant> = None;
    let mut publish_poses = true;
    let mut stale_since: Option<Instant> = None;
    let mut stopped_after: Option<Duration> = None;
    let mut pushed_at: Option<Instant> = None;
    let mut moving_before_cut = false;
    let mut v_at_cut = 0.0f64;
    let mut reached_error = None;
    let mut step = 0u64;
    let mut next = Instant::now();
    while start.elapsed() < Duration::from_secs(60) {
        // 10 ms of plant per loop, paced to the wall clock.
        for _ in 0..10 {
            vehicle.step(sp, 1e-3);
        }
        step += 1;
        let now = shared::clock::now_ns();
        let s = vehicle.state;
        if step.is_multiple_of(2) {
            seq += 1;
            vehicle_pub
                .publish(VehicleState {
                    stamp_ns: now,
                    seq,
                    speed_mps: s.v_mps,
                    steer_rad: s.steer_rad,
                    fork_m: s.fork_m,
                    ready: true,
                    ..Default::default()
                })
                .expect("publish vehicle");
        }
        if step.is_multiple_of(10) {
            // Nothing in range: every ray returns the URG's 0.
            let mut scan = Scan::zeroed();
            scan.stamp_ns = now;
            scan.flags = scan_flags::VALID;
            scan.count = SCAN_STEPS as u16;
            scan.angle_min_rad = -2.0;
            scan.angle_step_rad = 4.0 / (SCAN_STEPS - 1) as f32;
            scans.publish(scan).expect("publish scan");
        }
        if publish_poses && step.is_multiple_of(10) {
            poses
                .publish(Pose {
                    stamp_ns: now,
                    seq,
                    x_m: s.x_m,
                    y_m: s.y_m,
                    theta_rad: s.theta_rad,
                    quality: 100,
                    reflectors: 5,
                    valid: true,
                    dropped_frames: 0,
                })
                .expect("publish pose");
        }
        if let Some(c) = commands.latest().expect("receive") {
            assert!(c.source_stamp_ns <= c.stamp_ns, "{c:?}");
            // Computed from no input at all (the process's first step at
            // start-up, when it ran before the plant's first samples): it
            // can only be a standstill.
            assert!(c.source_stamp_ns > 0 || c.v_mps == 0.0, "{c:?}");
            last_cmd_stamp = c.stamp_ns;
            sp = Setpoints {
                v_mps: c.v_mps,
                steer_rad: c.steer_rad,
                fork_m: c.fork_m,
            };
        }
        if let Some(t) = pushed_at {
            // Driving back to the goal; cut the poses after one second.
            if publish_poses && t.elapsed() > Duration::from_secs(1) {
                moving_before_cut = sp.v_mps.abs() > 0.01;
                v_at_cut = sp.v_mps;
                publish_poses = false;
            }
            if !publish_poses {
                let cut = *stale_since.get_or_insert_with(Instant::now);
                // It may speed up until the deadline; the ramp starts there.
                v_at_cut = v_at_cut.max(sp.v_mps.abs());
                if sp.v_mps == 0.0 && stopped_after.is_none() {
                    stopped_after = Some(cut.elapsed());
                }
                if cut.elapsed() > Duration::from_secs(2) {
                    break;
                }
            }
        } else {
            let e = (s.x_m - goal.x).hypot(s.y_m - goal.y);
            let resting = sp.v_mps == 0.0 && s.v_mps.abs() < 1e-3 && e < 0.05;
            match (resting, at_rest_since) {
                (true, None) => at_rest_since = Some(Instant::now()),
                (true, Some(t)) if t.elapsed() > Duration::from_secs(1) => {
                    reached_error = Some((e, shared::geometry::wrap(goal.theta - s.theta_rad)));
                    // Second part: push the vehicle 1 m back so that it
                    // drives again, then cut the poses.
                    vehicle.state.x_m -= 1.0;
                    pushed_at = Some(Instant::now());
                }
                (false, _) => at_rest_since = None,
                _ => {}
            }
        }
        next += Duration::from_millis(10);
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    stop.store(true, Ordering::Relaxed);
    let result = action.join().expect("action thread");
    drop((poses, vehicle_pub, scans, commands, mesh));
    remove_domain_files(&prefix);
    let _ = std::fs::remove_dir_all(&state);
    result.expect("action loop");
    assert!(last_cmd_stamp > 0, "no motor command arrived");
    let (e_pos, e_head) = reached_error.expect("the goal was not reached on the mesh within 60 s");
    println!(
        "action process on the mesh: goal reached in {:.1} s wall clock, error {:.1} mm / {:.2} deg; \
         zero command {:?} after the last pose",
        start.elapsed().as_secs_f64(),
        e_pos * 1e3,
        e_head.to_degrees(),
        stopped_after
    );
    assert!(e_pos < cfg.control.goal_tolerance_m && e_head.abs() < cfg.control.goal_tolerance_rad);
    assert!(
        moving_before_cut,
        "the vehicle should have been driving when the poses stopped"
    );
    let stopped = stopped_after.expect("the vehicle was not stopped when the poses stopped");
    let deadline = Duration::from_millis(cfg.control.pose_deadline_ms)
        + Duration::from_secs_f64(2.0 / cfg.control.rate_hz)
        + Duration::from_secs_f64(v_at_cut.abs() / cfg.safety.stop_decel_mps2);
    assert!(
        stopped <= deadline + Duration::from_millis(100),
        "zero command after {stopped:?}"
    );
}
