//! Third-party clients against the simulator's device emulators: Python
//! programs in tests/thirdparty, written from the public protocol documents and
//! sharing no code with our codecs (a SCIP 2.0 client, a NAV200 telegram client,
//! a Modbus RTU master on minimalmodbus), run unchanged on the emulated ports.
//! Each prints one JSON object; the test checks it against the simulator's
//! ground truth (sim/truth, the map).
//!
//! The clients run in the harness's Python environment ([`harness::pyenv`]).
//!
//! Each client also probes corners of its protocol and lists what differs from
//! the public documents under "deviations"; the tests print them, and fail on
//! them only with FORKMESH_THIRDPARTY_STRICT=1.

use harness::pyenv::{ChildGuard, python, thirdparty_dir};
use harness::{TestMesh, repo_root, vehicle_config, wait_until};
use serde_json::Value as Json;
use shared::geometry::{Pose2, ray_disk, ray_segment, wrap};
use shared::map::Map;
use shared::msg::{SimTruth, plc_status};
use shared::topics;
use std::process::{Command, Stdio};
use std::time::Duration;

/// Run `tests/thirdparty/<script> <device> <args>`; its JSON and its stderr.
fn run_client(
    t: &TestMesh,
    script: &str,
    device: &str,
    args: &[&str],
    tick: impl FnMut(),
) -> (Json, String) {
    let python = python();
    let mut cmd = Command::new(python);
    cmd.arg(thirdparty_dir().join(script))
        .arg(t.device(device))
        .args(args)
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let mut child = ChildGuard(Some(cmd.spawn().expect("spawn the Python client")));
    let (out, err) = child.collect_output();
    let status = child.wait_timeout(Duration::from_secs(60), tick);
    let (out, err) = (out.join().unwrap(), err.join().unwrap());
    let status = status.unwrap_or_else(|| {
        panic!(
            "{script} did not finish within 60 s\n{out}\n{err}\n{}",
            t.logs()
        )
    });
    let json: Json = serde_json::from_str(out.trim())
        .unwrap_or_else(|e| panic!("{script}: {e}: stdout {out:?}\nstderr {err}"));
    if !status.success() || json["ok"].as_bool() != Some(true) {
        panic!(
            "{script} on {device}: {status}: {}\n{err}\n{}",
            json["error"].as_str().unwrap_or("?"),
            t.logs()
        );
    }
    report_deviations(script, &json);
    (json, err)
}

fn report_deviations(script: &str, json: &Json) {
    let deviations = json["deviations"]
        .as_array()
        .map(Vec::as_slice)
        .unwrap_or(&[]);
    for d in deviations {
        eprintln!("{script}: deviation: {}", d.as_str().unwrap_or("?"));
    }
    if std::env::var_os("FORKMESH_THIRDPARTY_STRICT").is_some() {
        assert!(
            deviations.is_empty(),
            "{script}: {} deviations from the public protocol (see above)",
            deviations.len()
        );
    }
}

fn truth_now(t: &TestMesh) -> SimTruth {
    let obs = t.observer();
    let truth = obs.subscriber(topics::SIM_TRUTH).unwrap();
    t.wait_for(Duration::from_secs(20), "no sim/truth", || {
        truth.latest().unwrap()
    })
}

// ---------------------------------------------------------------------------
// The tests.

#[test]
fn a_nav200_client_from_the_telegram_format_reads_the_units_true_pose() {
    let mut t = TestMesh::new("tp_nav200");
    t.start_sim();
    let before = truth_now(&t);
    let (out, _) = run_client(&t, "nav200_client.py", "nav200", &["--samples", "5"], || {});
    let after = truth_now(&t);
    // Nothing drives the vehicle here (the PLC starts tripped): it stands still.
    assert!(
        (after.x_m - before.x_m).hypot(after.y_m - before.y_m) < 1e-3,
        "{before:?} -> {after:?}"
    );

    let m = vehicle_config().geometry.nav200_mount;
    let unit = Pose2::new(after.x_m, after.y_m, after.theta_rad).compose(m.x_m, m.y_m, m.theta_rad);
    let positions = out["positions"]
        .as_array()
        .map(Vec::as_slice)
        .unwrap_or(&[]);
    assert_eq!(positions.len(), 5);
    let mut worst: f64 = 0.0;
    for p in positions {
        let (x, y) = (
            p["x_mm"].as_f64().unwrap_or(f64::NAN) / 1000.0,
            p["y_mm"].as_f64().unwrap_or(f64::NAN) / 1000.0,
        );
        worst = worst.max((x - unit.x).hypot(y - unit.y));
        let heading = p["heading_rad"].as_f64().unwrap_or(f64::NAN);
        assert!(
            wrap(heading - unit.theta).abs() < 0.02,
            "heading {heading} rad, the unit's {} rad",
            unit.theta
        );
        let quality = p["quality"].as_f64().unwrap_or(f64::NAN);
        assert!((1.0..=100.0).contains(&quality), "quality {quality}");
        assert!(p["reflectors"].as_f64().unwrap_or(f64::NAN) >= 3.0, "{p:?}");
    }
    let mean = &out["mean"];
    let mean_err = (mean["x_mm"].as_f64().unwrap_or(f64::NAN) / 1000.0 - unit.x)
        .hypot(mean["y_mm"].as_f64().unwrap_or(f64::NAN) / 1000.0 - unit.y);
    // Noise 4 mm per axis: a few cm is generous; the vehicle's own pose would
    // be 0.6 m off (the unit sits at the mount, behind O_b).
    assert!(
        worst < 0.03,
        "worst position error {worst:.4} m from the unit at {unit:?}"
    );
    assert!(mean_err < 0.015, "mean position error {mean_err:.4} m");
    let vehicle_err = (mean["x_mm"].as_f64().unwrap_or(f64::NAN) / 1000.0 - after.x_m)
        .hypot(mean["y_mm"].as_f64().unwrap_or(f64::NAN) / 1000.0 - after.y_m);
    assert!(
        vehicle_err > 0.5,
        "the NAV200 reports the vehicle's pose, not its own ({vehicle_err:.3} m off)"
    );

    // Unknown commands: FUNC 'E', four error bytes (LEN 9).
    for key in ["unknown_command_error", "unknown_mode_error"] {
        let e = &out[key];
        assert_eq!(e["func"].as_str(), Some("E"), "{key}: {e:?}");
        assert_eq!(e["len"].as_f64().unwrap_or(f64::NAN), 9.0, "{key}: {e:?}");
        assert_eq!(
            e["bytes"]
                .as_array()
                .map(Vec::as_slice)
                .unwrap_or(&[])
                .len(),
            4,
            "{key}: {e:?}"
        );
    }
    eprintln!(
        "NAV200: 5 positions, worst error {worst:.4} m, mean {mean_err:.4} m from the unit's true pose; first fix after {:.2} s",
        out["first_fix_s"].as_f64().unwrap_or(f64::NAN)
    );
}

#[test]
fn a_scip_client_from_hokuyos_specification_sees_the_walls_of_the_map() {
    let mut t = TestMesh::new("tp_scip");
    t.start_sim();
    let (out, _) = run_client(&t, "scip_client.py", "lrf", &[], || {});
    let truth = truth_now(&t);

    let pp = &out["pp"];
    for (k, v) in [
        ("AMIN", "44"),
        ("AMAX", "725"),
        ("AFRT", "384"),
        ("ARES", "1024"),
        ("SCAN", "600"),
    ] {
        assert_eq!(pp[k].as_str(), Some(v), "PP {k}");
    }
    assert!(
        out["model"].as_str().unwrap_or("").starts_with("URG-04LX"),
        "{:?}",
        out["model"]
    );
    assert_eq!(out["vv"]["PROT"].as_str(), Some("SCIP 2.0"));
    assert_eq!(out["md"]["echo"].as_str(), Some("MD0044072501000;md_1"));
    assert_eq!(out["qt_status"].as_str(), Some("00"));
    let dmin: f64 = pp["DMIN"].as_str().unwrap().parse().unwrap();
    let dmax: f64 = pp["DMAX"].as_str().unwrap().parse().unwrap();
    let (amin, ares, afrt) = (44.0, 1024.0, 384.0);

    let m = vehicle_config().geometry.lrf_mount;
    let sensor =
        Pose2::new(truth.x_m, truth.y_m, truth.theta_rad).compose(m.x_m, m.y_m, m.theta_rad);
    let map = Map::load(&repo_root().join("config/maps/warehouse.toml")).unwrap();
    let segments = map.segments();
    let expected_at = |step: f64| {
        let a = sensor.theta + (step - afrt) * 2.0 * std::f64::consts::PI / ares;
        let (dy, dx) = a.sin_cos();
        let walls = segments
            .iter()
            .filter_map(|s| ray_segment(sensor.x, sensor.y, dx, dy, s));
        let disks = map
            .obstacles
            .iter()
            .filter_map(|o| ray_disk(sensor.x, sensor.y, dx, dy, o.x_m, o.y_m, o.r_m));
        walls.chain(disks).fold(f64::INFINITY, f64::min) * 1000.0
    };
    for scan in ["gd", "md"] {
        let ranges: Vec<f64> = out[scan]["ranges"]
            .as_array()
            .map(Vec::as_slice)
            .unwrap_or(&[])
            .iter()
            .map(num)
            .collect();
        assert_eq!(ranges.len(), 682, "{scan}");
        let (mut checked, mut no_return, mut worst) = (0, 0, 0.0f64);
        for (i, got) in ranges.iter().enumerate() {
            let expected = expected_at(amin + i as f64);
            if expected < dmax - 50.0 {
                assert!(
                    *got >= dmin,
                    "{scan} step {}: error code {got}, a wall at {expected:.0} mm",
                    44 + i
                );
                worst = worst.max((got - expected).abs());
                checked += 1;
            } else if expected > dmax + 50.0 {
                assert!(
                    *got < dmin,
                    "{scan} step {}: {got} mm where the nearest wall is {expected:.0} mm away",
                    44 + i
                );
                no_return += 1;
            }
        }
        assert!(
            checked > 100 && no_return > 100,
            "{scan}: {checked} steps on walls, {no_return} without a return"
        );
        // 10 mm noise: 6 sigma.
        assert!(worst < 60.0, "{scan}: worst range error {worst:.1} mm");
        eprintln!(
            "SCIP {scan}: {checked} steps checked against the map, worst error {worst:.1} mm, {no_return} with no return"
        );
        // A few rays by name: right (-90 deg), back right, front, left.
        for (name, step) in [
            ("first (-120 deg)", 44.0),
            ("right (-90 deg)", 128.0),
            ("front", 384.0),
            ("left (+90 deg)", 640.0),
        ] {
            eprintln!(
                "  {scan} {name}: step {step}: {} mm, the map {:.0} mm",
                ranges[(step - amin) as usize],
                expected_at(step)
            );
        }
    }
    let ts = &out["timestamps"];
    eprintln!(
        "SCIP time stamps: GD {} -> MD {}: {:.3} s on the sensor, {:.3} s on the host",
        ts["gd"].as_f64().unwrap_or(f64::NAN),
        ts["md"].as_f64().unwrap_or(f64::NAN),
        ts["device_dt_s"].as_f64().unwrap_or(f64::NAN),
        ts["host_dt_s"].as_f64().unwrap_or(f64::NAN)
    );
}

#[test]
fn a_modbus_master_on_minimalmodbus_arms_the_plc_and_the_watchdog_trips_it() {
    let mut t = TestMesh::new("tp_modbus");
    t.start_sim();
    let obs = t.observer();
    let truth = obs.subscriber(topics::SIM_TRUTH).unwrap();
    let first = t.wait_for(Duration::from_secs(20), "no sim/truth", || {
        truth.latest().unwrap()
    });
    assert!(
        first.plc_status & plc_status::WATCHDOG_TRIPPED != 0,
        "the PLC starts tripped: {first:?}"
    );

    // While the client beats, the PLC must hold its set-points: 100 mm/s, 2 deg.
    let (mut max_v, mut max_steer, mut saw_ready) = (0.0f64, 0.0f64, false);
    let (out, _) = run_client(
        &t,
        "modbus_client.py",
        "plc",
        &["--v-mm-s", "100", "--steer-cdeg", "200"],
        || {
            if let Ok(Some(s)) = truth.latest() {
                max_v = max_v.max(s.plc_setpoint_v_mps);
                max_steer = max_steer.max(s.plc_setpoint_steer_rad);
                saw_ready |= s.plc_status & plc_status::DRIVE_READY != 0;
            }
        },
    );

    let before = out["status_before"].as_f64().unwrap_or(f64::NAN) as u16;
    let after = out["status_after"].as_f64().unwrap_or(f64::NAN) as u16;
    let silent = out["status_after_silence"].as_f64().unwrap_or(f64::NAN) as u16;
    assert!(
        before & plc_status::WATCHDOG_TRIPPED != 0 && before & plc_status::DRIVE_READY == 0,
        "before: {before:#x}"
    );
    assert!(
        after & plc_status::WATCHDOG_TRIPPED == 0 && after & plc_status::DRIVE_READY != 0,
        "armed: {after:#x}"
    );
    assert!(
        silent & plc_status::WATCHDOG_TRIPPED != 0 && silent & plc_status::DRIVE_READY == 0,
        "after silence: {silent:#x}"
    );
    assert_eq!(out["holdings_read"], out["holdings_written"]);
    assert_eq!(
        out["heartbeat_echo"].as_f64().unwrap_or(f64::NAN),
        out["last_heartbeat"].as_f64().unwrap_or(f64::NAN)
    );
    let crc = &out["crc"];
    assert_eq!(
        crc["corrupted_answer_bytes"].as_f64().unwrap_or(f64::NAN),
        0.0,
        "{crc:?}"
    );
    assert_eq!(crc["answered_after"].as_bool(), Some(true), "{crc:?}");
    assert_eq!(
        out["other_unit_answer_bytes"].as_f64().unwrap_or(f64::NAN),
        0.0
    );
    let probes = &out["probes"];
    assert_eq!(
        probes["illegal_data_address"].as_str(),
        Some("Slave reported illegal data address")
    );

    // The ground truth agrees: the PLC held what the client wrote...
    assert!(saw_ready, "sim/truth never showed drive ready");
    assert!(
        (max_v - 0.1).abs() < 1e-6,
        "PLC velocity set-point {max_v} m/s, written 100 mm/s"
    );
    assert!(
        (max_steer - 2f64.to_radians()).abs() < 1e-4,
        "PLC steering set-point {max_steer} rad, written 2 deg"
    );
    // ... and, the heartbeat still, holds zero.
    let stopped = wait_until(Duration::from_secs(2), || {
        truth.latest().unwrap().filter(|s| {
            s.plc_status & plc_status::WATCHDOG_TRIPPED != 0 && s.plc_setpoint_v_mps == 0.0
        })
    });
    assert!(
        stopped.is_some(),
        "the PLC did not trip after the client stopped beating"
    );
    eprintln!(
        "Modbus: status {before:#06x} -> {after:#06x} (armed) -> {silent:#06x} (heartbeat still); set-points seen {max_v:.3} m/s, {:.2} deg",
        max_steer.to_degrees()
    );
}

// ---------------------------------------------------------------------------
// A small JSON reader (the test package has no serde_json): what the clients print.

fn num(v: &Json) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v:?}"))
}
