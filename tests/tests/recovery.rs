//! Failure recovery during a mission (issue 6): each process of the vehicle
//! is SIGKILLed once, at a moment when it matters; the supervisor restarts
//! it, the mission still completes without a collision, and while the action
//! process or the PLC bridge is down the PLC's drive set-point is zero within
//! the deadline and the truck only brakes.
//!
//! A short mission keeps this affordable: the vehicle starts in the aisle
//! 4 m before the pick-up's approach (the whole pick-and-place, ~2 minutes).
//! The simulator is the world, not part of the vehicle: it is not killed here
//! (its restart is covered by tests/supervisor.rs).

use harness::{MISSION_TIMEOUT_S, TestMesh, ready_pid_of};
use shared::msg::{SeqState, SequencerState, StepKind};
use shared::topics;
use std::time::{Duration, Instant};

/// Run the short mission, SIGKILL `process` when `when` first holds for the
/// sequencer's state and the vehicle's true speed; with `stands`, check that
/// the vehicle comes to rest and stays there until the process is back.
fn kill_during(
    name: &str,
    process: &str,
    stands: bool,
    when: impl Fn(&SequencerState, f64) -> bool,
) {
    let mut t = TestMesh::new(name);
    let mission = t.short_mission();
    t.start_mission(&mission);
    let obs = t.observer();
    let states = obs.subscriber(topics::SEQUENCER_STATE).unwrap();
    let sup = obs.subscriber(topics::SUPERVISOR_STATUS).unwrap();
    let truth = obs.subscriber(topics::SIM_TRUTH).unwrap();
    let deadline = Instant::now() + Duration::from_secs(MISSION_TIMEOUT_S);
    let (mut state, mut status, mut speed) = (None, None, 0.0);
    // Wait for the moment.
    let pid = loop {
        assert!(
            Instant::now() < deadline,
            "the moment never came\n{}",
            t.logs()
        );
        if let Some(s) = states.drain().unwrap().pop() {
            state = Some(s);
        }
        status = sup.latest().unwrap().or(status);
        if let Some(tr) = truth.latest().unwrap() {
            speed = tr.v_mps;
        }
        if let (Some(s), Some(st)) = (&state, &status)
            && when(s, speed)
            && let Some(pid) = ready_pid_of(st, process)
        {
            break pid;
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    // SAFETY: kill(2) on a child of the mesh.
    unsafe {
        libc::kill(pid as i32, libc::SIGKILL);
    }
    let killed = Instant::now();
    let kill_ns = shared::clock::now_ns();
    if stands {
        let vehicle = obs.subscriber(topics::VEHICLE).unwrap();
        let motor = obs.subscriber(topics::MOTOR_COMMAND).unwrap();
        // While it is down (until the restarted process is ready): the PLC's
        // drive set-point goes to zero within the deadline (the bridge's
        // 150 ms command deadline, or the PLC's 200 ms watchdog when the
        // bridge itself is gone, plus a cycle), and from then on the truck
        // only brakes: it never speeds up, and it stands if the process is
        // down long enough. A restart can be quicker than the braking.
        let (mut zero_at, mut speed_at_zero, mut at_rest) = (None, 0.0_f64, None);
        let back_after;
        let mut worst_rise: f64 = 0.0;
        loop {
            assert!(
                killed.elapsed() < Duration::from_secs(30),
                "{process} not back within 30 s\n{}",
                t.logs()
            );
            // The truth first, then whether the process is back: a truth
            // read before a "not back yet" cannot show the successor's
            // first command (read after, it could, and a successor that goes
            // on from the measured speed would look like a rise).
            let tr = truth.latest().unwrap();
            // Back: the restarted process's first output (fresh data flows).
            let back = match process {
                "plc-bridge" => vehicle
                    .latest()
                    .unwrap()
                    .map(|v| v.stamp_ns)
                    .filter(|&s| s > kill_ns),
                _ => motor
                    .latest()
                    .unwrap()
                    .map(|c| c.stamp_ns)
                    .filter(|&s| s > kill_ns),
            };
            // Times are the samples' own stamps after the kill (the
            // simulator's, the successor's), not when this test got to read
            // them: a test starved by the meshes beside it reads late, and
            // the newest sample it then finds is stamped no earlier than the
            // moment it judges.
            let since_kill = |stamp: u64| Duration::from_nanos(stamp.saturating_sub(kill_ns));
            if let Some(stamp) = back {
                back_after = since_kill(stamp);
                break;
            }
            if let Some(tr) = tr {
                let v = tr.v_mps.abs();
                match zero_at {
                    None if tr.plc_setpoint_v_mps == 0.0 => {
                        zero_at = Some(since_kill(tr.stamp_ns));
                        speed_at_zero = v;
                    }
                    Some(_) => {
                        worst_rise = worst_rise.max(v - speed_at_zero);
                        speed_at_zero = speed_at_zero.min(v);
                        if v < 0.01 && at_rest.is_none() {
                            at_rest = Some(since_kill(tr.stamp_ns));
                        }
                    }
                    None => {}
                }
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        println!(
            "{process} killed at {speed:.2} m/s: zero set-point after {zero_at:?}, at rest after {at_rest:?}, back after {back_after:?}"
        );
        // Back before any deadline ran out is as safe: the commands that
        // reach the PLC are fresh again.
        let zero = zero_at.unwrap_or(back_after);
        assert!(
            zero < Duration::from_millis(400),
            "no zero set-point within 400 ms of the kill ({zero:?})"
        );
        assert!(
            worst_rise < 0.02,
            "sped up by {worst_rise} m/s while {process} was down"
        );
    }
    let v = t.finish_mission();
    let text = format!("{v:#}");
    assert_eq!(v["collisions"].as_f64(), Some(0.0), "{text}");
    assert_eq!(v["tasks_completed"].as_f64(), Some(1.0), "{text}");
    assert!(
        v["pallet_position_error_m"].as_f64().unwrap() < 0.05,
        "{text}"
    );
    let restarts = v["restarts"].as_array().unwrap();
    println!("{process}: restarts {}", v["restarts"]);
    assert!(
        restarts.iter().any(|r| r["process"] == process),
        "the summary lists no restart of {process}:\n{text}"
    );
}

fn travelling_loaded(s: &SequencerState, v: f64) -> bool {
    SeqState::try_from(s.state) == Ok(SeqState::PathTracking)
        && StepKind::try_from(s.step_kind) == Ok(StepKind::Travel)
        && s.step_index >= 4
        && v > 0.3
}

#[test]
fn the_action_process_killed_while_carrying_the_pallet() {
    kill_during("rec_action", "action", true, travelling_loaded);
}

#[test]
fn the_plc_bridge_killed_while_carrying_the_pallet() {
    kill_during("rec_bridge", "plc-bridge", true, travelling_loaded);
}

#[test]
fn the_nav200_driver_killed_while_driving_to_the_pallet() {
    kill_during("rec_nav200", "nav200", false, |s, v| {
        SeqState::try_from(s.state) == Ok(SeqState::PathTracking) && s.step_index == 0 && v > 0.2
    });
}

#[test]
fn the_laser_driver_killed_while_travelling() {
    kill_during("rec_lrf", "lrf", false, travelling_loaded);
}

#[test]
fn the_camera_killed_while_it_measures_the_pallet() {
    kill_during("rec_camera", "camera", false, |s, _| {
        SeqState::try_from(s.state) == Ok(SeqState::Measuring)
    });
}

#[test]
fn the_sequencer_killed_while_engaging_resumes_from_its_checkpoint() {
    kill_during("rec_sequencer", "sequencer", false, |s, _| {
        SeqState::try_from(s.state) == Ok(SeqState::Engaging)
    });
}

#[test]
fn the_deliberative_layer_killed_while_the_pallet_travels() {
    kill_during("rec_deliberative", "deliberative", false, travelling_loaded);
}
