//! Malformed samples on every topic of a running mesh (`forkmesh up --sim`),
//! from a test publisher that writes raw bytes, as a foreign or broken sender
//! can: bool bytes other than 0 or 1, unknown enum bytes, counts over their
//! array's capacity, NaN and infinite values, names that are not UTF-8; and
//! the poison pill (a well-formed action command whose speed limit is below
//! control.v_min_mps).
//!
//! Before (issue 11, holes 9 and "decode, don't default"): subscribers read
//! any bytes as the payload (a bool of 2 is undefined behaviour; an unknown
//! mode byte was read as Idle; a plan step with via_count 40 made the
//! sequencer index past its 32 via points and panic; the poison pill
//! panicked the action process in a clamp, and the topic's history handed it
//! to every restart). After: every process stays up with the same pid and no
//! restart, each reader logs the samples it refused, the bridge counts the
//! refused motor commands, and the mesh still runs a task afterwards.

use harness::{TestMesh, wait_until};
use shared::ipc::{Mesh, RawPub};
use shared::msg::*;
use shared::topics::{self, Topic};
use std::fmt::Debug;
use std::mem::{offset_of, size_of};
use std::time::{Duration, Instant};

/// An all-zero payload of `T` with `edits` (offset, bytes) written in.
fn bytes<T>(edits: &[(usize, Vec<u8>)]) -> Vec<u8> {
    let mut b = vec![0u8; size_of::<T>()];
    for (off, v) in edits {
        b[*off..*off + v.len()].copy_from_slice(v);
    }
    b
}

fn f64b(v: f64) -> Vec<u8> {
    v.to_ne_bytes().to_vec()
}

fn u64b(v: u64) -> Vec<u8> {
    v.to_ne_bytes().to_vec()
}

/// The malformed samples of one topic, sent again and again.
struct Bad {
    send: Box<dyn Fn()>,
}

fn bad<T: Debug + iceoryx2::prelude::ZeroCopySend + 'static>(
    mesh: &Mesh,
    topic: Topic<T>,
    samples: Vec<Vec<u8>>,
) -> Bad {
    let port: RawPub<T> = mesh.raw_publisher(topic).unwrap();
    Bad {
        send: Box::new(move || {
            for s in &samples {
                port.publish_bytes(s).unwrap();
            }
        }),
    }
}

fn rows(s: &SupervisorStatus) -> Vec<(String, u32, u8, u32)> {
    s.rows()
        .iter()
        .map(|r| (r.name().to_string(), r.pid, r.state, r.restarts))
        .collect()
}

#[test]
fn malformed_samples_on_every_topic_leave_the_mesh_up() {
    let mut t = TestMesh::new("malformed");
    t.spawn_args("up", &["up", "--sim"]);
    let obs = t.observer();
    let sup = obs.subscriber(topics::SUPERVISOR_STATUS).unwrap();
    let vehicle = obs.subscriber(topics::VEHICLE).unwrap();
    let states = obs.subscriber(topics::SEQUENCER_STATE).unwrap();
    let ready = |s: &SupervisorStatus| {
        s.count >= 8
            && s.rows()
                .iter()
                .all(|r| r.ready && r.state == ProcState::Running as u8)
    };
    let before = t.wait_for(Duration::from_secs(60), "mesh not ready", || {
        sup.latest().unwrap().filter(ready)
    });
    // The mesh's own traffic is valid: nothing refused so far.
    std::thread::sleep(Duration::from_secs(2));
    let log = t.log("up");
    assert!(
        !log.contains("sample refused") && !log.contains("subscribers will refuse"),
        "the mesh refused its own samples\n{log}"
    );

    let now = shared::clock::now_ns();
    let byte = |off: usize, v: u8| (off, vec![v]);
    let cases = vec![
        bad(
            &obs,
            topics::POSE,
            vec![
                bytes::<Pose>(&[byte(offset_of!(Pose, valid), 2)]),
                bytes::<Pose>(&[
                    byte(offset_of!(Pose, valid), 1),
                    (offset_of!(Pose, x_m), f64b(f64::NAN)),
                    (offset_of!(Pose, stamp_ns), u64b(now)),
                ]),
            ],
        ),
        bad(
            &obs,
            topics::SCAN,
            vec![
                bytes::<Scan>(&[(offset_of!(Scan, count), 683u16.to_ne_bytes().to_vec())]),
                bytes::<Scan>(&[(offset_of!(Scan, flags), 0x80u16.to_ne_bytes().to_vec())]),
            ],
        ),
        bad(
            &obs,
            topics::VEHICLE,
            vec![
                bytes::<VehicleState>(&[byte(offset_of!(VehicleState, estop), 7)]),
                bytes::<VehicleState>(&[(offset_of!(VehicleState, fork_m), f64b(f64::NAN))]),
                bytes::<VehicleState>(&[byte(offset_of!(VehicleState, bumpers), 0x80)]),
            ],
        ),
        bad(
            &obs,
            topics::MOTOR_COMMAND,
            vec![
                bytes::<MotorCommand>(&[byte(offset_of!(MotorCommand, mode), 9)]),
                bytes::<MotorCommand>(&[
                    byte(offset_of!(MotorCommand, mode), CommandMode::Auto as u8),
                    (offset_of!(MotorCommand, stamp_ns), u64b(now)),
                    (offset_of!(MotorCommand, v_mps), f64b(f64::NAN)),
                ]),
                bytes::<MotorCommand>(&[byte(offset_of!(MotorCommand, fault_reset), 5)]),
            ],
        ),
        bad(
            &obs,
            topics::ACTION_COMMAND,
            vec![
                bytes::<ActionCommand>(&[
                    (offset_of!(ActionCommand, seq), u64b(1 << 50)),
                    byte(offset_of!(ActionCommand, mode), 9),
                ]),
                bytes::<ActionCommand>(&[
                    (offset_of!(ActionCommand, seq), u64b((1 << 50) + 1)),
                    byte(offset_of!(ActionCommand, mode), ActionMode::Path as u8),
                    (
                        offset_of!(ActionCommand, via_count),
                        40u16.to_ne_bytes().to_vec(),
                    ),
                ]),
                bytes::<ActionCommand>(&[
                    (offset_of!(ActionCommand, seq), u64b((1 << 50) + 2)),
                    (offset_of!(ActionCommand, goal_x_m), f64b(f64::INFINITY)),
                ]),
            ],
        ),
        bad(
            &obs,
            topics::ACTION_STATUS,
            vec![
                bytes::<ActionStatus>(&[byte(offset_of!(ActionStatus, mode), 77)]),
                bytes::<ActionStatus>(&[byte(offset_of!(ActionStatus, reached), 3)]),
            ],
        ),
        bad(
            &obs,
            topics::PALLET,
            vec![
                bytes::<Pallet>(&[byte(offset_of!(Pallet, valid), 9)]),
                bytes::<Pallet>(&[(offset_of!(Pallet, quality), 2.0f32.to_ne_bytes().to_vec())]),
            ],
        ),
        bad(
            &obs,
            topics::SIM_TRUTH,
            vec![bytes::<SimTruth>(&[byte(offset_of!(SimTruth, contact), 4)])],
        ),
        bad(
            &obs,
            topics::SIM_FRAME,
            vec![bytes::<Frame>(&[(
                offset_of!(Frame, width),
                1u32.to_ne_bytes().to_vec(),
            )])],
        ),
        bad(
            &obs,
            topics::TASK_REQUEST,
            vec![
                bytes::<TaskRequest>(&[
                    (offset_of!(TaskRequest, seq), u64b(now)),
                    byte(offset_of!(TaskRequest, cancel), 2),
                ]),
                bytes::<TaskRequest>(&[
                    (offset_of!(TaskRequest, seq), u64b(now + 1)),
                    byte(offset_of!(TaskRequest, pallet), 0xff),
                ]),
            ],
        ),
        bad(
            &obs,
            topics::PLAN,
            vec![
                bytes::<Plan>(&[byte(offset_of!(Plan, status), 9)]),
                bytes::<Plan>(&[
                    (offset_of!(Plan, revision), 1000u32.to_ne_bytes().to_vec()),
                    byte(offset_of!(Plan, status), PlanStatus::Active as u8),
                    byte(offset_of!(Plan, step_count), 1),
                    byte(offset_of!(Plan, steps) + offset_of!(PlanStep, kind), 1),
                    (
                        offset_of!(Plan, steps) + offset_of!(PlanStep, via_count),
                        40u16.to_ne_bytes().to_vec(),
                    ),
                ]),
                bytes::<Plan>(&[byte(
                    offset_of!(Plan, steps)
                        + 5 * size_of::<PlanStep>()
                        + offset_of!(PlanStep, loaded_after),
                    3,
                )]),
            ],
        ),
        bad(
            &obs,
            topics::SEQUENCER_STATE,
            vec![
                bytes::<SequencerState>(&[byte(offset_of!(SequencerState, state), 200)]),
                bytes::<SequencerState>(&[byte(offset_of!(SequencerState, fvp), 2)]),
            ],
        ),
        bad(
            &obs,
            topics::OPERATOR,
            vec![bytes::<OperatorCommand>(&[
                (offset_of!(OperatorCommand, seq), u64b(now)),
                byte(offset_of!(OperatorCommand, reset), 2),
            ])],
        ),
        bad(
            &obs,
            topics::SUPERVISOR_STATUS,
            vec![
                bytes::<SupervisorStatus>(&[byte(offset_of!(SupervisorStatus, safe_stop), 2)]),
                bytes::<SupervisorStatus>(&[(
                    offset_of!(SupervisorStatus, count),
                    17u32.to_ne_bytes().to_vec(),
                )]),
            ],
        ),
        bad(
            &obs,
            topics::SIM_CONTROL,
            vec![
                // An unknown kind, and a disk of NaN radius.
                bytes::<SimControl>(&[
                    (offset_of!(SimControl, seq), u64b(now)),
                    byte(offset_of!(SimControl, kind), 9),
                ]),
                bytes::<SimControl>(&[
                    (offset_of!(SimControl, seq), u64b(now + 1)),
                    byte(offset_of!(SimControl, kind), shared::msg::sim_control::DISK),
                    (offset_of!(SimControl, r_m), f64b(f64::NAN)),
                ]),
            ],
        ),
    ];
    // The poison pill: well-formed, but no law can run it.
    let commands = obs.publisher(topics::ACTION_COMMAND).unwrap();
    let poison = ActionCommand {
        stamp_ns: now,
        seq: 1 << 52,
        mode: ActionMode::Turn as u8,
        goal_theta_rad: 3.0,
        v_max_mps: 0.01,
        ..Default::default()
    };
    // For 2 s, every 20 ms: each reader's loop meets some of them.
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(2) {
        for c in &cases {
            (c.send)();
        }
        commands.publish(poison).unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }
    drop(cases);
    drop(commands);
    std::thread::sleep(Duration::from_millis(500));

    // Everyone is still up: the same pids, no restart.
    let after = t.wait_for(
        Duration::from_secs(5),
        "the mesh is not all running",
        || sup.latest().unwrap().filter(ready),
    );
    assert_eq!(rows(&before), rows(&after), "a process died\n{}", t.logs());
    let log = t.log("up");
    // Each reader refused what it read (the first refusal is always logged).
    for (node, topic) in [
        ("action", "resource/pose"),
        ("action", "resource/scan"),
        ("action", "resource/vehicle"),
        ("action", "sequencer/action_command"),
        ("plc-bridge", "reflexive/motor_command"),
        ("plc-bridge", "supervisor/status"),
        ("sequencer", "deliberative/plan"),
        ("sequencer", "action/status"),
        ("sequencer", "resource/pallet"),
        ("sequencer", "sequencer/operator"),
        ("sequencer", "supervisor/status"),
        ("sequencer", "resource/pose"),
        ("sequencer", "resource/vehicle"),
        ("deliberative", "deliberative/task"),
        ("deliberative", "sequencer/state"),
        ("deliberative", "resource/pose"),
        ("camera-poses", "resource/pose"),
        ("camera-poses", "resource/vehicle"),
        ("camera", "sim/frame"),
        ("sim", "sim/control"),
    ] {
        let line = format!("{node}: forkmesh/{topic}: sample refused");
        assert!(log.contains(&line), "no `{line}`\n{log}");
    }
    assert!(
        log.contains(&format!(
            "action command {} refused (1 so far): speed limit 0.01 m/s is below control.v_min_mps",
            poison.seq
        )),
        "the poison pill was not refused\n{log}"
    );
    let v =
        wait_until(Duration::from_secs(5), || vehicle.latest().unwrap()).expect("resource/vehicle");
    assert!(v.refused_commands > 0, "{v:?}");

    // And the mesh still works: a task is taken and run.
    let tasks = obs.publisher(topics::TASK_REQUEST).unwrap();
    tasks
        .publish(TaskRequest {
            stamp_ns: shared::clock::now_ns(),
            seq: shared::clock::now_ns(),
            pallet: name("P1"),
            from: name("pickup"),
            to: name("drop"),
            ..Default::default()
        })
        .unwrap();
    let moving = wait_until(Duration::from_secs(30), || {
        states
            .drain()
            .unwrap()
            .into_iter()
            .find(|s| SeqState::try_from(s.state) == Ok(SeqState::PathTracking))
    });
    assert!(moving.is_some(), "the task never ran\n{}", t.logs());
}
