//! One mesh per domain, one process of a kind per domain. A second
//! `forkmesh up` (with or without a mission), a second `forkmesh run X` and
//! `forkmesh clean` in the domain of a running mesh are refused with the pid
//! that holds it, and touch nothing of it: not the device links, not the
//! checkpoints, not its shared memory, not the PLC. Two launches at the same
//! moment: exactly one runs. A SIGKILLed supervisor does not block the next.

use harness::{TestMesh, alive, all_ready, pids, wait_until};
use shared::ipc::Sub;
use shared::msg::SupervisorStatus;
use shared::topics;
use std::collections::BTreeMap;
use std::os::unix::fs::MetadataExt;
use std::path::PathBuf;
use std::time::Duration;

fn ready_status(t: &TestMesh, sub: &Sub<SupervisorStatus>) -> SupervisorStatus {
    t.wait_for(Duration::from_secs(30), "mesh not ready", || {
        sub.latest().unwrap().filter(all_ready)
    })
}

/// What a second launch must leave alone: the device links (inode and
/// target), the domain's files in /dev/shm (inode), the checkpoint folder.
#[derive(Debug, PartialEq, Eq)]
struct Footprint {
    links: BTreeMap<String, (u64, PathBuf)>,
    shm: BTreeMap<String, u64>,
    sentinel: bool,
}

fn checkpoint_sentinel(t: &TestMesh) -> PathBuf {
    let state = harness::repo_root().join("target/forkmesh/state");
    shared::checkpoint::dir(&state, &t.domain).join("sentinel.ckpt")
}

fn footprint(t: &TestMesh) -> Footprint {
    let links = ["nav200", "lrf", "plc"]
        .into_iter()
        .map(|d| {
            let p = t.device(d);
            let m = std::fs::symlink_metadata(&p).unwrap();
            (d.to_string(), (m.ino(), std::fs::read_link(&p).unwrap()))
        })
        .collect();
    let shm = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with(&t.domain.prefix)
        })
        .map(|e| {
            (
                e.file_name().to_string_lossy().into_owned(),
                e.metadata().unwrap().ino(),
            )
        })
        .collect();
    Footprint {
        links,
        shm,
        sentinel: checkpoint_sentinel(t).exists(),
    }
}

/// The mesh's own files are still there, unchanged (it may have made more).
fn assert_untouched(before: &Footprint, now: &Footprint, what: &str) {
    assert_eq!(before.links, now.links, "{what}: device links recreated");
    for (name, ino) in &before.shm {
        assert_eq!(
            now.shm.get(name),
            Some(ino),
            "{what}: /dev/shm/{name} removed or replaced"
        );
    }
    assert!(now.sentinel, "{what}: the checkpoints were removed");
}

/// Run a refused command: it must exit non-zero within 20 s, saying what
/// holds the domain with its pid, and start nothing.
fn refused(t: &mut TestMesh, label: &str, args: &[&str], pid: u32) -> String {
    t.spawn_args(label, args);
    let status = t
        .wait_exit(label, Duration::from_secs(20))
        .unwrap_or_else(|| panic!("`{}` was not refused\n{}", args.join(" "), t.log(label)));
    let log = t.log(label);
    assert!(!status.success(), "`{}` exited 0\n{log}", args.join(" "));
    assert!(
        log.contains(&format!("pid {pid}")),
        "`{}`: the refusal does not name pid {pid}\n{log}",
        args.join(" ")
    );
    assert!(!log.contains("started (pid"), "it started a child\n{log}");
    log
}

/// Hole 10 of issue 11. Before: a second `forkmesh up` in the domain of a
/// running mesh took it over (cleared its checkpoints, recreated the device
/// links with its own simulator, opened the PLC with its own bridge); the
/// first mesh's mission lost its task. `forkmesh run sim` started a second
/// simulator over the first's links; `forkmesh clean` removed the running
/// mesh's shared memory. After: each is refused with the pid that holds the
/// domain (the supervisor's, or the running process's), and the running mesh
/// keeps every file, every pid and no restart.
#[test]
fn a_second_launch_in_a_running_domain_is_refused_and_disturbs_nothing() {
    let mut t = TestMesh::new("launch_second");
    t.spawn_args("up", &["up", "--sim"]);
    let obs = t.observer();
    let sup = obs.subscriber(topics::SUPERVISOR_STATUS).unwrap();
    let status = ready_status(&t, &sup);
    let supervisor = status.supervisor_pid;
    let sim = status
        .rows()
        .iter()
        .find(|r| r.name() == "sim")
        .unwrap()
        .pid;
    let sentinel = checkpoint_sentinel(&t);
    std::fs::create_dir_all(sentinel.parent().unwrap()).unwrap();
    std::fs::write(&sentinel, b"a checkpoint of the running mesh").unwrap();
    let before = footprint(&t);

    let mission = harness::repo_root().join("config/missions/paper.toml");
    let attempts: [(&str, Vec<&str>, u32); 5] = [
        ("up2", vec!["up", "--sim"], supervisor),
        ("up-real", vec!["up"], supervisor),
        (
            "up-mission",
            vec!["up", "--sim", "--mission", mission.to_str().unwrap()],
            supervisor,
        ),
        ("sim2", vec!["run", "sim"], sim),
        ("clean", vec!["clean"], supervisor),
    ];
    for (label, args, pid) in &attempts {
        let log = refused(&mut t, label, args, *pid);
        eprintln!("{}: {}", args.join(" "), log.lines().last().unwrap_or(""));
        assert_untouched(&before, &footprint(&t), &args.join(" "));
    }
    let after = wait_until(Duration::from_secs(5), || {
        sup.latest().unwrap().filter(all_ready)
    })
    .expect("the running mesh is no longer ready");
    assert_eq!(after.supervisor_pid, supervisor);
    assert_eq!(
        pids(&after),
        pids(&status),
        "a process of the mesh was replaced"
    );
    assert_eq!(after.total_restarts, 0);
    assert!(t.wait_exit("up", Duration::ZERO).is_none());
    let _ = std::fs::remove_file(&sentinel);
}

/// Hole 10 of issue 11, the race. Before: both started, each with its own
/// simulator on the same device links. After: of two `forkmesh up` started
/// at the same moment (three rounds), exactly one runs; the other is refused
/// naming the winner's pid.
#[test]
fn two_ups_started_at_the_same_moment_exactly_one_runs() {
    let mut t = TestMesh::new("launch_race");
    let obs = t.observer();
    let sup = obs.subscriber(topics::SUPERVISOR_STATUS).unwrap();
    for round in 0..3 {
        let (a, b) = (format!("a{round}"), format!("b{round}"));
        t.spawn_args(&a, &["up", "--sim"]);
        t.spawn_args(&b, &["up", "--sim"]);
        let (loser, winner) = wait_until(Duration::from_secs(20), || {
            if t.wait_exit(&a, Duration::ZERO).is_some() {
                Some((a.clone(), b.clone()))
            } else if t.wait_exit(&b, Duration::ZERO).is_some() {
                Some((b.clone(), a.clone()))
            } else {
                None
            }
        })
        .unwrap_or_else(|| panic!("round {round}: both run\n{}", t.logs()));
        let pid = t.pid(&winner);
        wait_until(Duration::from_secs(30), || {
            sup.latest()
                .unwrap()
                .filter(|s| s.supervisor_pid == pid && all_ready(s))
        })
        .unwrap_or_else(|| panic!("round {round}: the winner is not ready\n{}", t.logs()));
        assert!(
            t.log(&loser).contains(&format!("pid {pid}")),
            "round {round}: {loser}'s refusal does not name the winner\n{}",
            t.log(&loser)
        );
        assert!(!t.log(&loser).contains("started (pid"), "{}", t.log(&loser));
        t.signal(&winner, libc::SIGINT);
        let s = t
            .wait_exit(&winner, Duration::from_secs(15))
            .expect("the winner did not stop");
        assert!(s.success(), "{}", t.log(&winner));
    }
}

/// The lock of a launch dies with its holder. A supervisor SIGKILLed (its
/// children follow it within tens of ms) must not block the next `forkmesh
/// up`: it waits for the children of the dead mesh to go, then runs.
/// (Before the lock existed this passed trivially; it guards the lock.)
#[test]
fn a_sigkilled_supervisor_does_not_block_the_next_up() {
    let mut t = TestMesh::new("launch_stale");
    t.spawn_args("up", &["up", "--sim"]);
    let obs = t.observer();
    let sup = obs.subscriber(topics::SUPERVISOR_STATUS).unwrap();
    let first = ready_status(&t, &sup);
    t.kill("up");
    t.spawn_args("up2", &["up", "--sim"]);
    let next = wait_until(Duration::from_secs(30), || {
        sup.latest()
            .unwrap()
            .filter(|s| s.supervisor_pid != first.supervisor_pid && all_ready(s))
    })
    .unwrap_or_else(|| panic!("no mesh after the SIGKILL\n{}", t.log("up2")));
    for (name, pid) in pids(&first) {
        assert!(!alive(pid), "{name} of the killed mesh is alive");
    }
    assert!(pids(&next).iter().all(|(_, p)| *p > 0));
}

/// Hole 10 of issue 11, without a supervisor. Before: a second `forkmesh
/// run sim` replaced the running simulator's device links (the drivers lost
/// their devices), and `forkmesh up --sim` started a simulator of its own
/// beside it. After: both are refused with the running simulator's pid and
/// the links stay.
#[test]
fn run_refuses_a_process_that_is_already_alive() {
    let mut t = TestMesh::new("launch_run");
    t.start_sim();
    let sim = t.pid("sim");
    let links = |t: &TestMesh| {
        ["nav200", "lrf", "plc"].map(|d| {
            let p = t.device(d);
            (
                std::fs::symlink_metadata(&p).unwrap().ino(),
                std::fs::read_link(&p).unwrap(),
            )
        })
    };
    let before = links(&t);
    refused(&mut t, "sim2", &["run", "sim"], sim);
    refused(&mut t, "up", &["up", "--sim"], sim);
    assert_eq!(links(&t), before, "the device links were replaced");
    assert!(alive(sim));
}

/// The fleet world is each of its trucks' simulator. Before: it took no
/// lock, so a second `forkmesh fleet world` with the same prefix (or a
/// `forkmesh run sim` in a truck's domain) replaced the running world's
/// device links under the trucks' drivers. After: both are refused with the
/// world's pid and the links stay; a truck's own supervisor (`up` without
/// `--sim`) is not refused for the world beside it (tests/fleet_world.rs
/// runs trucks that way).
#[test]
fn a_second_fleet_world_is_refused_and_its_links_stay() {
    let mut t = TestMesh::new("launch_world");
    let map = harness::repo_root().join("config/maps/fleet.toml");
    let devices = t.dir.join("worlds");
    let world: Vec<String> = [
        "fleet",
        "world",
        "--map",
        &map.display().to_string(),
        "--vehicles",
        "fm01",
        "--prefix",
        &t.domain.prefix,
        "--devices",
        &devices.display().to_string(),
    ]
    .map(String::from)
    .to_vec();
    let args: Vec<&str> = world.iter().map(String::as_str).collect();
    t.spawn_args("world", &args);
    let plc = devices.join("fm01").join("plc");
    assert!(
        t.wait_for_paths(std::slice::from_ref(&plc), Duration::from_secs(60)),
        "the world's devices did not appear\n{}",
        t.log("world")
    );
    let link = |p: &PathBuf| {
        (
            std::fs::symlink_metadata(p).unwrap().ino(),
            std::fs::read_link(p).unwrap(),
        )
    };
    let before = link(&plc);
    let pid = t.pid("world");
    refused(&mut t, "world2", &args, pid);
    let truck = shared::ipc::Domain {
        prefix: format!("{}fm01_", t.domain.prefix),
    };
    let sim = t
        .command(&["run", "sim"], "sim2")
        .env("FORKMESH_PREFIX", &truck.prefix)
        .spawn()
        .unwrap();
    t.track("sim2", sim);
    let status = t
        .wait_exit("sim2", Duration::from_secs(20))
        .expect("`run sim` in the truck's domain was not refused");
    assert!(!status.success());
    assert!(
        t.log("sim2").contains(&format!("pid {pid}")),
        "{}",
        t.log("sim2")
    );
    assert_eq!(link(&plc), before, "the world's device link was replaced");
    assert!(alive(pid));
    t.signal("world", libc::SIGINT);
    let s = t.wait_exit("world", Duration::from_secs(15));
    assert!(s.is_some(), "the world did not stop\n{}", t.log("world"));
    shared::lock::remove_domain(&truck);
}
