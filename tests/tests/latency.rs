//! `forkmesh latency` end to end: a short run of every case produces a
//! complete report, mesh cases included, and leaves nothing behind.

use harness::{forkmesh_exe, repo_root};
use std::process::Command;

#[test]
fn a_short_run_reports_every_case() {
    let json = std::env::temp_dir().join(format!("fm_latency_report_{}.json", std::process::id()));
    let out = Command::new(forkmesh_exe())
        .args([
            "latency",
            "--quick",
            "--samples",
            "300",
            "--kills",
            "1",
            "--json",
        ])
        .arg(&json)
        .current_dir(repo_root())
        .env("RUST_LOG", "warn")
        .output()
        .expect("run forkmesh latency");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        table.contains("goals") && table.contains("mesh: recovery"),
        "{table}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let _ = std::fs::remove_file(&json);
    // 2 groups x 3 payloads x 5 transports.
    let results = report["results"].as_array().unwrap();
    assert_eq!(results.len(), 30);
    assert!(
        results
            .iter()
            .all(|r| r["one_way"]["samples"].as_u64().unwrap() > 0),
        "{results:?}"
    );
    let mesh = &report["mesh"];
    let e2e = &mesh["end_to_end"];
    assert!(e2e["chains"].as_u64().unwrap() >= 10, "{e2e}");
    for hop in [
        "pose_to_setpoints",
        "driver_hop",
        "action_hop",
        "bridge_hop",
    ] {
        assert!(e2e[hop]["p50_ns"].as_u64().unwrap() > 0, "{hop}: {e2e}");
    }
    // The hops add up to the chain (each is a difference of the same stamps).
    let sum: f64 = ["driver_hop", "action_hop", "bridge_hop"]
        .iter()
        .map(|h| e2e[h]["mean_ns"].as_f64().unwrap())
        .sum();
    let total = e2e["pose_to_setpoints"]["mean_ns"].as_f64().unwrap();
    assert!(
        (sum - total).abs() <= 0.01 * total + 1000.0,
        "hops {sum} vs total {total}"
    );
    let recovery = mesh["recovery"].as_array().unwrap();
    let names: Vec<_> = recovery
        .iter()
        .map(|r| r["process"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "plc-bridge",
            "nav200",
            "lrf",
            "sim",
            "sequencer",
            "deliberative"
        ]
    );
    for r in recovery {
        // Back and ready again: after the kill, far less than a minute
        // (the first restart has no back-off).
        let f = &r["supervisor_downtime"];
        assert_eq!(f["samples"], 1, "{r}");
        let ms = f["p50_ns"].as_f64().unwrap() / 1e6;
        assert!((0.5..30_000.0).contains(&ms), "{r}");
        let f = &r["kill_to_publishing"];
        let watched = !r["topic"].as_str().unwrap().is_empty();
        assert_eq!(f["samples"], u64::from(watched), "{r}");
        assert!(r["plc_trips"].as_u64().unwrap() <= 1, "{r}");
    }
    // The action's successor commands again within the second after the kill.
    let action = &mesh["action_kill"];
    assert_eq!(action["kills"], 1, "{action}");
    let f = &action["kill_to_first_command"];
    assert_eq!(f["samples"], 1, "{action}");
    assert!(f["p50_ns"].as_f64().unwrap() / 1e6 < 1000.0, "{action}");
    assert!(action["zero_setpoint"].as_u64().unwrap() <= 1, "{action}");
    assert!(
        action["max_speed_drop_mps"].as_f64().unwrap() >= 0.0,
        "{action}"
    );
    // The protective stop: each input stale once, the truck at a standstill
    // after its deadline and within the ramp (0.8 m/s at 0.6 m/s^2: 1.3 s).
    let protective = mesh["protective"].as_array().unwrap();
    let inputs: Vec<_> = protective
        .iter()
        .map(|c| c["input"].as_str().unwrap())
        .collect();
    assert_eq!(
        inputs,
        ["pose", "scan", "vehicle", "command"],
        "{protective:?}"
    );
    for c in protective {
        let f = &c["last_fresh_to_standstill"];
        assert_eq!(f["samples"], 1, "{c}");
        let ms = f["p50_ns"].as_f64().unwrap() / 1e6;
        let deadline = c["deadline_ms"].as_f64().unwrap();
        // The PLC's own watchdog (200 ms) may stop it sooner than a deadline.
        assert!((150.0..deadline + 2500.0).contains(&ms), "{c}");
        assert!(c["metres_after_stale_max"].as_f64().unwrap() < 1.2, "{c}");
    }
    let left: Vec<_> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.starts_with("fm_lat"))
        .collect();
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
}
