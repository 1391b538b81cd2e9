//! The recorder against a third-party reader: a short mission recorded by
//! `forkmesh record`, read back by the PyPI `mcap` package
//! (tests/thirdparty/mcap_reader.py, no forkmesh code).

use harness::pyenv::{ChildGuard, python, thirdparty_dir};
use harness::{TestMesh, wait_until};
use serde_json::Value as Json;
use shared::topics;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

/// Run the reader on `file`; its JSON.
fn read_back(t: &TestMesh, file: &Path) -> Json {
    read_with(t, &[file.as_os_str()])
}

/// Run the reader with these arguments; its JSON.
fn read_with(t: &TestMesh, args: &[&std::ffi::OsStr]) -> Json {
    let mut cmd = Command::new(python());
    cmd.arg(thirdparty_dir().join("mcap_reader.py"))
        .args(args)
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let mut child = ChildGuard(Some(cmd.spawn().expect("spawn the MCAP reader")));
    let (out, err) = child.collect_output();
    let status = child
        .wait_timeout(Duration::from_secs(120), || {})
        .expect("the MCAP reader finishes within 120 s");
    let (out, err) = (out.join().unwrap(), err.join().unwrap());
    let json: Json = serde_json::from_str(out.trim())
        .unwrap_or_else(|e| panic!("mcap_reader.py: {e}: {out:?}\n{err}"));
    assert!(
        status.success() && json["ok"] == true,
        "mcap_reader.py: {status}: {}\n{err}\n{}",
        json["error"],
        t.logs()
    );
    json
}

/// The topics a mission publishes on (the others, an operator's or a
/// test's, have a channel and no message).
const PUBLISHED: [&str; 11] = [
    topics::POSE.name,
    topics::SCAN.name,
    topics::VEHICLE.name,
    topics::MOTOR_COMMAND.name,
    topics::ACTION_COMMAND.name,
    topics::ACTION_STATUS.name,
    topics::SIM_TRUTH.name,
    topics::SIM_FRAME.name,
    topics::PLAN.name,
    topics::SEQUENCER_STATE.name,
    topics::SUPERVISOR_STATUS.name,
];

/// The tests of this file run one at a time: each runs a whole mesh, and
/// the rate check (95 % of every topic's samples) is about the recorder,
/// not about two debug meshes sharing two cores.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// How far the vehicle drives before the recording ends.
const DRIVEN_M: f64 = 3.0;

#[test]
fn a_recorded_mission_reads_back_with_every_channel_its_rates_scans_and_poses() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut t = TestMesh::new("record");
    let file = t.dir.join("mission.mcap");
    let mission = t.short_mission();
    t.spawn_args("record", &["record", "-o", file.to_str().unwrap()]);
    assert!(
        wait_until(Duration::from_secs(20), || t
            .log("record")
            .contains("recording")
            .then_some(()))
        .is_some(),
        "the recorder did not start\n{}",
        t.logs()
    );
    // What a subscriber of resource/pose sees during the mission, to
    // compare with the file.
    let observer = t.observer();
    let poses = observer.subscriber(topics::POSE).unwrap();
    let mut seen: BTreeMap<u64, (f64, f64)> = BTreeMap::new();
    let truth = observer.subscriber(topics::SIM_TRUTH).unwrap();
    t.start_mission(&mission);
    // The first metres of the mission: planning, path tracking, every
    // sensor (the whole mission takes 2 minutes in a debug build).
    let mut driven_m = 0.0;
    let deadline = std::time::Instant::now() + Duration::from_secs(120);
    while driven_m < DRIVEN_M {
        for p in poses.drain().unwrap() {
            seen.insert(p.seq, (p.x_m, p.y_m));
        }
        if let Some(v) = truth.latest().unwrap() {
            driven_m = v.odometer_m;
        }
        assert!(
            t.wait_exit("up", Duration::from_millis(20)).is_none(),
            "the mission ended\n{}",
            t.logs()
        );
        assert!(
            std::time::Instant::now() < deadline,
            "not {DRIVEN_M} m in 120 s\n{}",
            t.logs()
        );
    }
    t.signal("up", libc::SIGINT);
    let up = t.wait_exit("up", Duration::from_secs(20));
    assert!(up.is_some(), "the mesh did not stop\n{}", t.logs());
    t.signal("record", libc::SIGTERM);
    let exit = t.wait_exit("record", Duration::from_secs(20));
    assert!(
        exit.is_some_and(|s| s.success()),
        "the recorder: {exit:?}\n{}",
        t.log("record")
    );
    let size = std::fs::metadata(&file).map(|m| m.len()).unwrap_or(0);
    let json = read_back(&t, &file);
    let channels = &json["channels"];

    // Every topic has its raw channel with the payload's type name, and
    // every Foxglove channel is there with its schema.
    for e in recorder::catalog::all() {
        let c = &channels[e.name];
        assert_eq!(c["encoding"], "forkmesh.repr_c", "{}: {c}", e.name);
        assert_eq!(c["type_name"], e.type_name, "{}", e.name);
    }
    for (topic, schema) in recorder::foxglove::CHANNELS {
        let c = &channels[topic];
        assert_eq!(c["schema"], schema, "{topic}: {c}");
        assert_eq!(c["encoding"], "json", "{topic}");
    }
    // Recorded against published: every sample whose seq lies between the
    // first and the last recorded, within 5 %.
    let mut table = String::new();
    for name in PUBLISHED {
        let c = &channels[name];
        let (count, expected) = (
            c["count"].as_u64().unwrap(),
            c["expected"].as_u64().unwrap(),
        );
        table += &format!("{name}: {count} of {expected}\n");
        assert!(count > 0, "{name}: nothing recorded\n{json}");
        assert!(
            count as f64 >= 0.95 * expected as f64,
            "{name}: {count} recorded of {expected} published"
        );
    }
    eprintln!("{table}{size} bytes");
    // Every LaserScan has the scan's 682 ranges.
    assert_eq!(
        json["scan_lengths"],
        serde_json::json!([shared::msg::SCAN_STEPS])
    );
    assert!(channels["/scan"]["count"].as_u64() > Some(0));
    // The pose channel is resource/pose: one Foxglove pose per fix, equal
    // to it, and equal to what a subscriber saw during the mission.
    let pose = &json["pose"];
    assert_eq!(pose["foxglove"], pose["raw"], "{pose:?}");
    assert_eq!(pose["unmatched"], 0);
    assert_eq!(pose["worst_diff_m"].as_f64(), Some(0.0));
    let raw = pose["raw_bits_by_seq"].as_object().unwrap();
    let first = raw
        .keys()
        .filter_map(|k| k.parse::<u64>().ok())
        .min()
        .unwrap();
    let mut compared = 0;
    for (seq, (x, y)) in seen.iter().filter(|(s, _)| **s >= first) {
        let r = &raw
            .get(&seq.to_string())
            .unwrap_or_else(|| panic!("pose {seq} seen by a subscriber is not in the file"));
        assert_eq!(
            (r[0].as_u64(), r[1].as_u64()),
            (Some(x.to_bits()), Some(y.to_bits())),
            "pose {seq}"
        );
        compared += 1;
    }
    assert!(compared > 10, "{compared} poses compared");
    // The FSM's transitions are log lines, the camera a downscaled image.
    let fsm: Vec<&str> = json["fsm"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Json::as_str)
        .collect();
    assert!(
        fsm.iter().any(|m| m.contains("-> path-tracking")),
        "{fsm:?}"
    );
    assert_eq!(json["camera"], serde_json::json!([[160, 120, "mono8"]]));

    replay_drives_the_action_process_as_recorded(&file);
}

/// Replay the recorded inputs of the action process (pose, scan, vehicle,
/// action command) into a fresh domain that runs only it: its motor
/// commands are the recorded ones. A command is matched by what it was
/// computed on: its source kind and its source stamp (moved by the replay's
/// shift), which is the newest of the fix's and the vehicle state's, so
/// within one vehicle period ([`MATCH_NS`]): in a replay a vehicle sample
/// (40 Hz) may arrive just before or just after the fix it followed or
/// preceded in the recording. The set-points agree within
/// [`V_TOLERANCE_MPS`] and [`STEER_TOLERANCE_RAD`], not exactly, for that
/// reason and because the action process predicts the pose to the instant
/// it computes and steps its rate limits by the time since its last step:
/// wall-clock intervals, which a replay reproduces to within its timing
/// error, not to the nanosecond.
fn replay_drives_the_action_process_as_recorded(file: &Path) {
    use shared::msg::{MotorCommand, source_kind};
    let all = recorder::catalog::all();
    let motor = all
        .iter()
        .find(|e| e.name == topics::MOTOR_COMMAND.name)
        .unwrap();
    let recorded: Vec<MotorCommand> = recorder::replay::read(file, std::slice::from_ref(motor))
        .unwrap()
        .iter()
        .map(|m| shared::validate::from_bytes::<MotorCommand>(&m.bytes).unwrap())
        .collect();
    let recorded_poses: BTreeMap<u64, u64> = recorder::replay::read(
        file,
        &all.iter()
            .filter(|e| e.name == topics::POSE.name)
            .copied()
            .collect::<Vec<_>>(),
    )
    .unwrap()
    .iter()
    .map(|m| shared::validate::from_bytes::<shared::msg::Pose>(&m.bytes).unwrap())
    .map(|p| (p.seq, p.stamp_ns))
    .collect();

    let mut r = TestMesh::new("replay");
    r.spawn("action");
    let observer = r.observer();
    let commands = observer.subscriber(topics::MOTOR_COMMAND).unwrap();
    let poses = observer.subscriber(topics::POSE).unwrap();
    let status = observer.subscriber(topics::ACTION_STATUS).unwrap();
    assert!(
        wait_until(Duration::from_secs(20), || status.latest().unwrap()).is_some(),
        "the action process did not start\n{}",
        r.logs()
    );
    let f = file.to_str().unwrap();
    r.spawn_args(
        "replay",
        &[
            "replay",
            f,
            "--topics",
            "resource/pose",
            "resource/scan",
            "resource/vehicle",
            "sequencer/action_command",
        ],
    );
    let mut replayed = Vec::new();
    let mut shift: Option<i64> = None;
    let exit = loop {
        replayed.extend(commands.drain().unwrap());
        for p in poses.drain().unwrap() {
            if let Some(&s) = recorded_poses.get(&p.seq) {
                shift.get_or_insert(p.stamp_ns as i64 - s as i64);
            }
        }
        if let Some(s) = r.wait_exit("replay", Duration::from_millis(2)) {
            break s;
        }
    };
    replayed.extend(commands.drain().unwrap());
    assert!(exit.success(), "the replay: {exit}\n{}", r.logs());
    let shift = shift.expect("a replayed pose");
    // Commands on an input, from the first the recording holds (the
    // recorded action process started after the pose and the scan did;
    // the replayed one computes on the first replayed fix).
    let first = recorded
        .iter()
        .map(|o| o.source_stamp_ns)
        .filter(|&s| s > 0)
        .min()
        .unwrap();
    let computed: Vec<&MotorCommand> = replayed
        .iter()
        .filter(|c| c.source_kind != source_kind::TICK)
        .filter(|c| (c.source_stamp_ns as i64 - shift) as u64 + MATCH_NS >= first)
        .collect();
    let (mut matched, mut worst_v, mut worst_steer) = (0, 0.0f64, 0.0f64);
    for c in &computed {
        let source = (c.source_stamp_ns as i64 - shift) as u64;
        let nearest = recorded
            .iter()
            .filter(|o| o.source_kind == c.source_kind)
            .min_by_key(|o| o.source_stamp_ns.abs_diff(source))
            .filter(|o| o.source_stamp_ns.abs_diff(source) <= MATCH_NS);
        if let Some(o) = nearest {
            matched += 1;
            assert_eq!(c.mode, o.mode, "mode of the command on {source}");
            worst_v = worst_v.max((c.v_mps - o.v_mps).abs());
            worst_steer = worst_steer.max((c.steer_rad - o.steer_rad).abs());
        }
    }
    let moving = computed.iter().filter(|c| c.v_mps.abs() > 0.05).count();
    eprintln!(
        "replay: {} commands seen, {} computed on an input, {matched} matched, {moving} moving; \
         worst |dv| {worst_v:.4} m/s, |dsteer| {worst_steer:.4} rad",
        replayed.len(),
        computed.len()
    );
    eprintln!(
        "{}",
        r.log("replay")
            .lines()
            .filter(|l| l.contains("replayed"))
            .collect::<String>()
    );
    assert!(moving > 10, "the replayed commands drive: {moving}");
    assert!(
        matched as f64 >= 0.9 * computed.len() as f64,
        "{matched} of {} commands match a recorded one",
        computed.len()
    );
    assert!(worst_v <= V_TOLERANCE_MPS, "|dv| {worst_v}");
    assert!(worst_steer <= STEER_TOLERANCE_RAD, "|dsteer| {worst_steer}");
}

/// See [`replay_drives_the_action_process_as_recorded`]: one vehicle
/// period (25 ms) and a margin for the replay's timing error.
const MATCH_NS: u64 = 30_000_000;
const V_TOLERANCE_MPS: f64 = 0.03;
/// Three runs on a 2-core VM (debug build, under load) gave a worst
/// |dv| of 0.007-0.016 m/s and |dsteer| of 0.027-0.049 rad.
const STEER_TOLERANCE_RAD: f64 = 0.1;

/// `forkmesh up --sim --record FILE`: the recorder is a process of the mesh,
/// supervised like the others. SIGKILLed, it is restarted and writes the
/// next segment (FILE's stem.1.mcap) instead of overwriting what its
/// predecessor left (whose file, with no summary, a reader that scans from
/// the start still reads up to its torn end); stopped with the mesh, its
/// segment is complete (the third-party reader opens it by its summary) and
/// holds the mesh's topics and its processes' log lines.
#[test]
fn up_record_supervises_the_recorder_and_a_restart_writes_the_next_segment() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut t = TestMesh::new("record_up");
    let file = t.dir.join("run.mcap");
    let next = t.dir.join("run.1.mcap");
    t.spawn_args("up", &["up", "--sim", "--record", file.to_str().unwrap()]);
    let obs = t.observer();
    let sup = obs.subscriber(topics::SUPERVISOR_STATUS).unwrap();
    let recorder_pid = |s: &shared::msg::SupervisorStatus| {
        s.rows()
            .iter()
            .find(|r| r.name() == "recorder" && r.ready)
            .map(|r| r.pid)
    };
    let all_ready =
        |s: &shared::msg::SupervisorStatus| s.count > 0 && s.rows().iter().all(|r| r.ready);
    let first = t.wait_for(
        Duration::from_secs(60),
        "no ready recorder in the mesh",
        || {
            sup.latest()
                .unwrap()
                .filter(all_ready)
                .and_then(|s| recorder_pid(&s))
        },
    );
    assert!(
        file.exists(),
        "{} not created\n{}",
        file.display(),
        t.logs()
    );
    std::thread::sleep(Duration::from_secs(2));
    // SAFETY: kill(2) on a pid the supervisor reported.
    unsafe {
        libc::kill(first as i32, libc::SIGKILL);
    }
    let second = t.wait_for(
        Duration::from_secs(30),
        "the recorder was not restarted",
        || {
            sup.latest()
                .unwrap()
                .and_then(|s| recorder_pid(&s))
                .filter(|&p| p != first)
        },
    );
    assert!(second > 0);
    assert!(
        wait_until(Duration::from_secs(10), || next.exists().then_some(())).is_some(),
        "the restarted recorder did not write {}\n{}",
        next.display(),
        t.logs()
    );
    assert!(file.exists(), "the first segment is gone");
    std::thread::sleep(Duration::from_secs(4));
    t.signal("up", libc::SIGTERM);
    assert!(
        t.wait_exit("up", Duration::from_secs(30)).is_some(),
        "the mesh did not stop\n{}",
        t.logs()
    );
    assert!(
        !t.dir.join("run.2.mcap").exists(),
        "one restart, two segments"
    );
    let killed = read_with(&t, &["--stream".as_ref(), file.as_os_str()]);
    assert!(
        killed["messages"].as_u64() > Some(100),
        "the killed recorder's segment: {killed}"
    );
    let json = read_back(&t, &next);
    let channels = json["channels"].as_object().unwrap();
    for topic in [
        topics::POSE.name,
        topics::SCAN.name,
        topics::VEHICLE.name,
        topics::SIM_TRUTH.name,
    ] {
        let c = &channels[topic];
        assert!(
            c["count"].as_u64().unwrap_or(0) > 10,
            "{topic}: {c:?} in the restarted recorder's segment"
        );
    }
    assert!(
        channels["/pose"]["count"].as_u64() > Some(10),
        "{:?}",
        channels["/pose"]
    );
    // The processes' log lines are in it too (their log files followed),
    // up to the supervisor's last words before it stopped the recorder.
    let log = json["log"].as_array().unwrap();
    let said = |process: &str, text: &str| {
        log.iter()
            .any(|l| l[0] == process && l[2].as_str().is_some_and(|m| m.contains(text)))
    };
    assert!(
        said("supervisor", "stopping the mesh"),
        "{} log lines, none from the supervisor stopping: {log:?}",
        log.len()
    );
    assert!(
        said("sim", "stopping"),
        "no line of the simulator's log as it stopped: {log:?}"
    );
    // The map (its walls, roadmap and stations) in frame map, the outline
    // in base_link.
    let scene = &json["scene"];
    assert_eq!(scene["/map"]["frame_id"], "map", "{scene}");
    assert!(scene["/map"]["lines"].as_u64() > Some(5), "{scene}");
    assert!(scene["/map"]["texts"].as_u64() > Some(2), "{scene}");
    assert_eq!(scene["/vehicle"]["frame_id"], "base_link", "{scene}");
    assert_eq!(scene["/vehicle"]["lines"], 3, "body and two tines: {scene}");
}
