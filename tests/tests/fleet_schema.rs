//! Every VDA 5050 message the fleet manager and the vehicle core produce
//! (`forkmesh fleet messages`, a scripted run of the pure step simulation)
//! is valid against the official VDA 5050 2.1 JSON schemas
//! (processes/fleet/schemas/), checked by a third-party validator: the
//! `jsonschema` package from PyPI, in the harness's Python environment.

use harness::forkmesh_exe;
use harness::pyenv::{run_to_end, validate_vda5050 as validate};
use serde_json::Value as Json;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("fm_fleet{}_{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn read(dir: &Path) -> Vec<(String, Json)> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|p| {
            let name = p.file_name().unwrap().to_string_lossy().to_string();
            (
                name,
                serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap(),
            )
        })
        .collect()
}

#[test]
fn every_message_of_the_manager_and_the_vehicles_is_valid_against_the_vda5050_schemas() {
    let out = TempDir::new("messages");
    let printed = run_to_end(
        Command::new(forkmesh_exe())
            .args(["fleet", "messages", "--out"])
            .arg(&out.0),
        Duration::from_secs(120),
    )
    .unwrap();
    assert!(printed.contains("messages in"), "{printed}");
    let files = read(&out.0);
    let kind = |k: &str| -> Vec<&Json> {
        files
            .iter()
            .filter(|(n, _)| n.split('-').nth(1) == Some(k))
            .map(|(_, j)| j)
            .collect()
    };
    // The run has what the schemas are asked about, not only the easy parts.
    let orders = kind("order");
    assert!(orders.iter().any(|o| o["orderUpdateId"] == 0), "new orders");
    assert!(
        orders.iter().any(|o| o["orderUpdateId"].as_u64() > Some(0)),
        "updates"
    );
    assert!(
        orders.iter().any(|o| o["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .any(|n| n["released"] == false)),
        "a horizon"
    );
    let instant: Vec<String> = kind("instantActions")
        .iter()
        .flat_map(|m| m["actions"].as_array().unwrap().iter())
        .map(|a| a["actionType"].as_str().unwrap().to_string())
        .collect();
    for a in ["startPause", "stopPause", "cancelOrder"] {
        assert!(instant.iter().any(|i| i == a), "{a} in {instant:?}");
    }
    let states = kind("state");
    assert!(
        states
            .iter()
            .any(|s| !s["errors"].as_array().unwrap().is_empty()),
        "a rejection"
    );
    assert!(
        states
            .iter()
            .any(|s| !s["loads"].as_array().unwrap().is_empty()),
        "a load"
    );
    assert!(states.iter().any(|s| s["driving"] == true));
    let connections: Vec<&str> = kind("connection")
        .iter()
        .map(|c| c["connectionState"].as_str().unwrap())
        .collect();
    assert!(connections.contains(&"ONLINE") && connections.contains(&"CONNECTIONBROKEN"));
    assert_eq!(kind("factsheet").len(), 2);

    let (ok, verdict) = validate(&out.0);
    assert!(ok, "invalid messages: {verdict:#}");
    assert_eq!(verdict["files"].as_u64(), Some(files.len() as u64));
    for k in [
        "order",
        "instantActions",
        "state",
        "connection",
        "factsheet",
    ] {
        assert!(verdict["counts"][k].as_u64() > Some(0), "{k}: {verdict}");
    }

    // The validator does fail: the same messages, three of them broken.
    let bad = TempDir::new("broken");
    let pick = |k: &str| {
        files
            .iter()
            .find(|(n, _)| n.split('-').nth(1) == Some(k))
            .unwrap()
    };
    let (name, state) = pick("state");
    let mut state = state.clone();
    state.as_object_mut().unwrap().remove("driving");
    std::fs::write(bad.0.join(name), state.to_string()).unwrap();
    let (name, order) = pick("order");
    let mut order = order.clone();
    order["orderUpdateId"] = (-1).into();
    std::fs::write(bad.0.join(name), order.to_string()).unwrap();
    let (name, conn) = pick("connection");
    let mut conn = conn.clone();
    conn["timestamp"] = "yesterday".into();
    std::fs::write(bad.0.join(name), conn.to_string()).unwrap();
    let (ok, verdict) = validate(&bad.0);
    assert!(!ok, "{verdict}");
    let errors = verdict["errors"].to_string();
    for why in [
        "'driving' is a required property",
        "-1 is less than the minimum of 0",
        "is not a 'date-time'",
    ] {
        assert!(errors.contains(why), "{why} in {errors}");
    }
}
