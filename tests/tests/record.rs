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
    let mut cmd = Command::new(python());
    cmd.arg(thirdparty_dir().join("mcap_reader.py"))
        .arg(file)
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

/// How far the vehicle drives before the recording ends.
const DRIVEN_M: f64 = 3.0;

#[test]
fn a_recorded_mission_reads_back_with_every_channel_its_rates_scans_and_poses() {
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
}
