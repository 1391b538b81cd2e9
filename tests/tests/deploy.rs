//! docs/deploy/ as a vehicle would use it: the systemd unit passes
//! `systemd-analyze verify` and asks for what config/mesh.toml needs; the
//! supervisor speaks systemd's notify protocol (READY=1, WATCHDOG=1,
//! STATUS=, STOPPING=1) over a real unix datagram socket; the udev rules
//! name the devices after config/vehicle.toml's [serial] keys.

use harness::{TestMesh, forkmesh_exe, repo_root, wait_until};
use std::collections::BTreeMap;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

fn deploy(file: &str) -> PathBuf {
    repo_root().join("docs/deploy").join(file)
}

/// The unit's `Key=Value` lines of one section (the last value of a key).
fn section(unit: &str, name: &str) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let mut current = String::new();
    for line in unit.lines().map(str::trim) {
        if line.starts_with('#') || line.is_empty() {
            continue;
        }
        if let Some(s) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            current = s.to_string();
        } else if current == name
            && let Some((k, v)) = line.split_once('=')
        {
            out.insert(k.trim().to_string(), v.trim().to_string());
        }
    }
    out
}

/// `systemd-analyze verify` on a copy of the unit whose ExecStart runs the
/// forkmesh built for these tests (verify wants an executable there):
/// None where the command does not exist, else everything it said.
fn verify(unit_text: &str, dir: &Path) -> Option<(bool, String)> {
    let file = dir.join("forkmesh.service");
    std::fs::write(&file, unit_text).unwrap();
    let out = Command::new("systemd-analyze")
        .args(["verify", "--man=no"])
        .arg(&file)
        .output()
        .ok()?;
    let said =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    Some((out.status.success(), said))
}

#[test]
fn the_unit_passes_systemd_analyze_verify() {
    let t = TestMesh::new("deploy_verify");
    let unit = std::fs::read_to_string(deploy("forkmesh.service")).unwrap();
    let exe = forkmesh_exe();
    let ours = unit.replace("/usr/local/bin/forkmesh", exe.to_str().unwrap());
    let Some((ok, said)) = verify(&ours, &t.dir) else {
        println!("SKIPPED: systemd-analyze is not installed (Debian: apt-get install systemd)");
        return;
    };
    // verify exits 0 on an unknown key or a bad value and only says so:
    // what it says must be nothing.
    assert!(
        ok && said.trim().is_empty(),
        "systemd-analyze verify:\n{said}"
    );
    // The check can fail: a misspelt setting is reported.
    let bad = ours.replace("Restart=always", "Restart=allways");
    let (_, said) = verify(&bad, &t.dir).unwrap();
    assert!(
        said.contains("allways"),
        "a bad value went unseen: {said:?}"
    );

    // The command line of ExecStart is one the executable takes.
    let exec = section(&unit, "Service")["ExecStart"].clone();
    let mut args: Vec<&str> = exec.split_whitespace().skip(1).collect();
    args.push("--help");
    let out = Command::new(&exe).args(&args).output().unwrap();
    assert!(
        out.status.success(),
        "`forkmesh {}`: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_unit_gives_what_mesh_toml_asks_for() {
    let unit = std::fs::read_to_string(deploy("forkmesh.service")).unwrap();
    let s = section(&unit, "Service");
    assert_eq!(s["Type"], "notify");
    assert_eq!(s["Restart"], "always");
    assert!(s.contains_key("WatchdogSec"));
    assert!(
        s.get("User").is_some_and(|u| u != "root" && u != "0"),
        "{s:?}"
    );
    assert_eq!(s.get("KillMode").map(String::as_str), Some("mixed"));
    assert!(s["ExecStart"].contains("--log-dir /var/log/forkmesh"));
    assert!(
        !s.contains_key("PrivateTmp"),
        "iceoryx2 needs the host's /tmp"
    );

    let mesh: toml::Value =
        toml::from_str(&std::fs::read_to_string(repo_root().join("config/mesh.toml")).unwrap())
            .unwrap();
    let processes = mesh["process"].as_array().unwrap();
    let highest = processes
        .iter()
        .filter_map(|p| p.get("realtime_priority")?.as_integer())
        .chain(
            mesh["supervisor"]
                .get("realtime_priority")
                .and_then(|p| p.as_integer()),
        )
        .max()
        .unwrap();
    let rtprio: i64 = s["LimitRTPRIO"].parse().unwrap();
    assert!(
        rtprio >= highest,
        "LimitRTPRIO={rtprio} below mesh.toml's priority {highest}"
    );
    let locks = processes
        .iter()
        .any(|p| p.get("lock_memory").and_then(|l| l.as_bool()) == Some(true));
    assert!(!locks || s["LimitMEMLOCK"] == "infinity", "{s:?}");
}

#[test]
fn the_udev_rules_name_vehicle_toml_serial_keys() {
    let rules = std::fs::read_to_string(deploy("99-forkmesh.rules")).unwrap();
    let vehicle: toml::Value =
        toml::from_str(&std::fs::read_to_string(repo_root().join("config/vehicle.toml")).unwrap())
            .unwrap();
    let keys: Vec<&String> = vehicle["serial"].as_table().unwrap().keys().collect();
    assert!(!keys.is_empty());
    let mut named = Vec::new();
    for line in rules.lines().map(str::trim) {
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        // Every rule is `KEY=="v"` / `KEY+="v"` / `KEY="v"` pairs.
        for pair in line.split(", ") {
            let (key, value) = pair
                .split_once("==")
                .or_else(|| pair.split_once("+="))
                .or_else(|| pair.split_once('='))
                .unwrap_or_else(|| panic!("not a udev pair: {pair:?} in {line}"));
            assert!(
                key.chars()
                    .all(|c| c.is_ascii_uppercase() || "{}_".contains(c) || c.is_ascii_lowercase()),
                "{key:?} in {line}"
            );
            assert!(
                value.len() >= 2 && value.starts_with('"') && value.ends_with('"'),
                "{value:?} in {line}"
            );
            if key == "SYMLINK" {
                named.push(value.trim_matches('"').to_string());
                assert!(line.contains("GROUP=\"dialout\""), "{line}");
            }
        }
    }
    let want: Vec<String> = keys.iter().map(|k| format!("forkmesh/{k}")).collect();
    named.sort();
    let mut want_sorted = want.clone();
    want_sorted.sort();
    assert_eq!(named, want_sorted, "one stable name per [serial] key");
    for placeholder in ["NAV200-ADAPTER-SERIAL", "PLC-ADAPTER-SERIAL"] {
        assert!(rules.contains(placeholder));
    }
}

/// The supervisor under a notify socket as systemd would give it: STATUS=
/// and WATCHDOG=1 from the start, READY=1 once every process is ready (and
/// only then: the supervisor's own status says all ready), STOPPING=1 on
/// SIGTERM.
#[test]
fn the_supervisor_notifies_systemd() {
    let mut t = TestMesh::new("deploy_notify");
    let path = t.dir.join("notify");
    let manager = UnixDatagram::bind(&path).unwrap();
    manager
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let obs = t.observer();
    let sup = obs.subscriber(shared::topics::SUPERVISOR_STATUS).unwrap();
    let mut cmd = t.command(&["up", "--sim"], "up");
    cmd.env("NOTIFY_SOCKET", &path)
        .env("WATCHDOG_USEC", "400000");
    t.track("up", cmd.spawn().unwrap());
    let mut got: Vec<String> = Vec::new();
    let mut buf = [0u8; 4096];
    let mut recv = |got: &mut Vec<String>| {
        if let Ok(n) = manager.recv(&mut buf) {
            got.push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
    };
    let ready = wait_until(Duration::from_secs(60), || {
        recv(&mut got);
        got.iter().position(|m| m.contains("READY=1"))
    });
    let ready = ready.unwrap_or_else(|| panic!("no READY=1: {got:?}\n{}", t.log("up")));
    // READY=1 came with every process ready: its STATUS= says n/n, n the
    // count of the supervisor's own table, which shows them all ready.
    let status = wait_until(Duration::from_secs(2), || {
        sup.latest()
            .unwrap()
            .filter(|s| s.count > 0 && s.rows().iter().all(|r| r.ready))
    })
    .unwrap_or_else(|| panic!("the table never showed all ready\n{}", t.log("up")));
    let n = status.count;
    assert!(
        got[ready].contains(&format!("STATUS={n}/{n} ready")),
        "READY=1 before the mesh was ready: {:?}\n{}",
        got[ready],
        t.log("up")
    );
    assert!(
        got[..ready].iter().all(|m| !m.contains("READY=1")),
        "{got:?}"
    );
    // The watchdog beats at half its 400 ms period from the supervisor's loop.
    let before = got.iter().filter(|m| m.contains("WATCHDOG=1")).count();
    for _ in 0..10 {
        recv(&mut got);
    }
    let beats = got.iter().filter(|m| m.contains("WATCHDOG=1")).count();
    assert!(
        beats >= before + 3,
        "watchdog beats {before} -> {beats}: {got:?}"
    );
    assert!(got.iter().all(|m| m.ends_with('\n')), "{got:?}");
    // SIGTERM: STOPPING=1, then the mesh stops.
    t.signal("up", libc::SIGTERM);
    let stopping = wait_until(Duration::from_secs(10), || {
        recv(&mut got);
        got.iter().any(|m| m.contains("STOPPING=1")).then_some(())
    });
    assert!(
        stopping.is_some(),
        "no STOPPING=1: {got:?}\n{}",
        t.log("up")
    );
    let status = t
        .wait_exit("up", Duration::from_secs(30))
        .unwrap_or_else(|| panic!("the mesh did not stop\n{}", t.log("up")));
    assert!(status.success(), "{status:?}\n{}", t.log("up"));
    assert_eq!(
        got.iter().filter(|m| m.contains("READY=1")).count(),
        1,
        "{got:?}"
    );
}
