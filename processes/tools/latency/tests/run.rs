//! The measuring code against real processes: stamps across processes, a
//! short run of every case, and what is left afterwards (nothing).

use latency::{Group, LatencyArgs, PayloadKind, Peer, Transport};
use shared::clock::now_ns;
use shared::stats::Latency;
use std::io::Read;
use std::process::Stdio;
use std::time::{Duration, Instant};

const PEER_EXE: &str = env!("CARGO_BIN_EXE_forkmesh-latency-peer");

fn peer() -> Peer {
    Peer::standalone(PEER_EXE)
}

/// Children of this test process that run the peer as echo or burner.
fn our_peers() -> Vec<(u32, String)> {
    let me = std::process::id();
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // pid (comm) state ppid ...: comm may hold spaces, so split after ')'.
        let Some((_, rest)) = stat.rsplit_once(')') else {
            continue;
        };
        let fields: Vec<&str> = rest.split_whitespace().collect();
        if fields.len() < 2 || fields[1].parse::<u32>().ok() != Some(me) {
            continue;
        }
        let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
        if cmd.contains("forkmesh-latency-peer")
            && (cmd.contains(" echo ") || cmd.contains(" burn"))
        {
            out.push((pid, format!("{} {cmd}", fields[0])));
        }
    }
    out
}

fn shm_files(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(prefix))
        .collect()
}

#[test]
fn a_stamp_from_another_process_subtracts_to_a_small_positive_age() {
    let mut ages = Latency::new();
    for _ in 0..5 {
        let before = now_ns();
        let mut child = peer()
            .command("stamp", &[])
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let mut out = String::new();
        child
            .stdout
            .take()
            .unwrap()
            .read_to_string(&mut out)
            .unwrap();
        let after = now_ns();
        assert!(child.wait().unwrap().success());
        let stamp: u64 = out
            .trim()
            .parse()
            .unwrap_or_else(|_| panic!("not a stamp: {out:?}"));
        // CLOCK_MONOTONIC is one clock for every process of the host.
        assert!(
            before <= stamp && stamp <= after,
            "{before} <= {stamp} <= {after}"
        );
        let age = after - stamp;
        assert!(age < 2_000_000_000, "age {age} ns");
        ages.record_between(stamp, after);
    }
    let p = ages.percentiles();
    assert_eq!(p.samples, 5);
    assert!(p.max_ns < 2_000_000_000 && p.p50_ns > 0, "{p:?}");
}

#[test]
fn a_short_run_of_every_case_gives_a_complete_report_and_leaves_nothing() {
    let json = std::env::temp_dir().join(format!("fm_latency_test_{}.json", std::process::id()));
    let args = LatencyArgs {
        samples: Some(20),
        max_seconds: Some(5.0),
        json: Some(json.clone()),
        ..LatencyArgs::quick()
    };
    let report = latency::run_with_peer(&args, &peer()).unwrap();

    assert!(report.missing().is_empty(), "{:?}", report.missing());
    assert_eq!(
        report.results.len(),
        Group::ALL.len() * PayloadKind::ALL.len() * Transport::ALL.len()
    );
    for r in &report.results {
        assert!(r.one_way.samples > 0 && r.rtt_half.samples > 0, "{r:?}");
        assert!(
            r.one_way.p50_ns > 0 && r.one_way.p50_ns <= r.one_way.max_ns,
            "{r:?}"
        );
        assert_eq!(
            r.wire_bytes.is_some(),
            matches!(r.transport, Transport::Uds | Transport::Tcp),
            "{r:?}"
        );
    }
    let frame_uds = report
        .results
        .iter()
        .find(|r| r.transport == Transport::Uds && r.payload == PayloadKind::Frame)
        .unwrap();
    assert!(frame_uds.wire_bytes.unwrap() > 640 * 480, "{frame_uds:?}");
    assert_eq!(report.goals.len(), 2);
    assert!(
        report.goals.iter().all(|g| g.pass.is_some()),
        "{:?}",
        report.goals
    );
    assert!(report.table().contains("ratios of one-way p50"));

    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    std::fs::remove_file(&json).unwrap();
    assert_eq!(
        written["results"].as_array().unwrap().len(),
        report.results.len()
    );
    assert!(!written["machine"]["kernel"].as_str().unwrap().is_empty());
    assert!(!written["machine"]["cpu_model"].as_str().unwrap().is_empty());
    assert!(written["ratios"].as_array().unwrap().len() >= 15);

    assert_eq!(shm_files(&report.domain_prefix), Vec::<String>::new());
    assert_eq!(our_peers(), Vec::<(u32, String)>::new());
}

#[test]
fn a_burner_dies_with_its_parent() {
    // A shell starts the burner in the background and exits: the burner must
    // not survive it (parent-death signal, parent check).
    let mut sh = std::process::Command::new("sh")
        .arg("-c")
        .arg("FORKMESH_LATENCY_PARENT=$$ \"$0\" burn & echo $!; sleep 0.5")
        .arg(PEER_EXE)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = String::new();
    let mut stdout = sh.stdout.take().unwrap();
    // The first line is the burner's pid; the pipe ends when the shell (and
    // the burner, which shares the pipe only if it still runs) are gone.
    let mut buf = [0u8; 32];
    let n = stdout.read(&mut buf).unwrap();
    out.push_str(&String::from_utf8_lossy(&buf[..n]));
    let pid: u32 = out
        .trim()
        .parse()
        .unwrap_or_else(|_| panic!("no pid: {out:?}"));
    assert!(
        std::path::Path::new(&format!("/proc/{pid}")).exists(),
        "the burner should run while the shell does"
    );
    assert!(sh.wait().unwrap().success());
    let give_up = Instant::now() + Duration::from_secs(5);
    loop {
        let state = std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .ok()
            .and_then(|s| {
                s.rsplit_once(')')
                    .map(|(_, r)| r.split_whitespace().next().unwrap_or("").to_string())
            });
        match state.as_deref() {
            None | Some("Z") | Some("X") => break,
            Some(_) if Instant::now() < give_up => std::thread::sleep(Duration::from_millis(20)),
            Some(s) => panic!("burner {pid} still {s} after its parent died"),
        }
    }
}

#[test]
fn a_peer_with_bad_arguments_fails_without_hanging() {
    for args in [
        &["nonsense"][..],
        &["echo", "iox-busy", "pose"],
        &["echo", "carrier-pigeon", "pose", "x"],
    ] {
        let (role, rest) = args.split_first().unwrap();
        let out = peer()
            .command(role, rest)
            .stderr(Stdio::piped())
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?}");
        assert!(!out.stderr.is_empty(), "{args:?}");
    }
}
