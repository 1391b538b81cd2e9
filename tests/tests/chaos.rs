//! `forkmesh chaos` end to end: the schedule a seed names, and a short
//! seeded chaos mission (the campaign's CI-sized version; the campaign
//! itself is the command in README).

use harness::{MISSION_TIMEOUT_S, TestMesh};
use serde_json::Value;
use std::time::Duration;

fn schedule(t: &TestMesh, seed: &str) -> String {
    let out = t
        .command(
            &[
                "chaos",
                "--seed",
                seed,
                "--runs",
                "3",
                "--faults",
                "12",
                "--schedule-only",
            ],
            &format!("schedule-{seed}"),
        )
        .stdout(std::process::Stdio::piped())
        .output()
        .expect("run forkmesh chaos --schedule-only");
    assert!(out.status.success(), "{}", t.logs());
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn a_seed_names_the_same_fault_schedule_every_time() {
    let t = TestMesh::new("chaos_schedule");
    let (a, b, c) = (schedule(&t, "7"), schedule(&t, "7"), schedule(&t, "8"));
    assert_eq!(a, b, "seed 7 twice gave two schedules");
    assert_ne!(a, c, "seeds 7 and 8 gave the same schedule");
    let runs: Vec<Vec<Value>> = serde_json::from_str(&a).unwrap();
    assert_eq!(runs.len(), 3);
    assert!(runs.iter().all(|r| r.len() == 12));
    assert_ne!(runs[0], runs[1], "every run has faults of its own");
}

/// The short mission (one pick and place) with a frozen supervisor while
/// the deliberative process dies, the PLC bridge SIGSTOPped, the camera
/// SIGKILLed (what seed 11 draws: `forkmesh chaos --seed 11 --faults 3
/// --kinds kill,stop,freeze --start-s 4 --window-s 30 --schedule-only`): it completes, no collision, no metre on a
/// stale command, every fault carried out and every process back.
#[test]
fn a_short_seeded_chaos_mission_completes_with_no_metre_on_a_stale_command() {
    let mut t = TestMesh::new("chaos_short");
    t.set("sim.render_camera=true");
    let mission = t.short_mission();
    let out = t.dir.join("chaos");
    let timeout = MISSION_TIMEOUT_S.to_string();
    let args = [
        "chaos",
        "--mission",
        mission.to_str().unwrap(),
        "--seed",
        "11",
        "--faults",
        "3",
        "--kinds",
        "kill,stop,freeze",
        "--start-s",
        "4",
        "--window-s",
        "30",
        "--timeout-s",
        &timeout,
        "--out",
        out.to_str().unwrap(),
    ];
    t.spawn_args("chaos", &args);
    let status = t
        .wait_exit("chaos", Duration::from_secs(MISSION_TIMEOUT_S + 120))
        .unwrap_or_else(|| panic!("chaos did not end\n{}", t.logs()));
    let text = std::fs::read_to_string(out.join("chaos.json"))
        .unwrap_or_else(|e| panic!("no chaos.json ({e}); exit {status}\n{}", t.logs()));
    let run_log = std::fs::read_to_string(out.join("run-1.log")).unwrap_or_default();
    let v: Value = serde_json::from_str(&text).unwrap();
    let run = &v["runs"][0];
    assert!(
        status.success() && run["completed"] == true,
        "exit {status}\n{text}\n{}\n{run_log}",
        t.logs()
    );
    assert_eq!(run["collisions"], 0, "{text}");
    assert_eq!(run["stale_m"].as_f64(), Some(0.0), "{text}");
    let faults = run["faults"].as_array().unwrap();
    assert_eq!(faults.len(), 3, "{text}");
    for f in faults {
        assert_eq!(f["done"], true, "{f}\n{text}");
        let back = f["recovery_ms"]
            .as_f64()
            .unwrap_or_else(|| panic!("not back: {f}\n{text}\n{run_log}"));
        assert!(back > 0.0, "{f}");
        assert!(!f["fsm"].as_str().unwrap().is_empty(), "{f}");
    }
    let pallet = run["pallet_error_m"].as_f64().unwrap();
    assert!(pallet < 0.05, "pallet {pallet} m off\n{text}");
}
