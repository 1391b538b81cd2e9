//! The supervisor as a real process: it starts the mesh, restarts what dies or
//! hangs, escalates to a safe stop instead of a restart storm, takes its
//! children with it and leaves nothing behind.

use harness::{TestMesh, alive, all_ready, kill, pid_of, wait_until};
use shared::clock::now_ns;
use shared::msg::{ProcState, SupervisorStatus};
use shared::topics;
use std::time::{Duration, Instant};

fn up(name: &str, mesh_file: Option<&str>) -> TestMesh {
    let mut t = TestMesh::new(name);
    let mut args = vec!["up".to_string(), "--sim".to_string()];
    if let Some(text) = mesh_file {
        let f = t.dir.join("mesh.toml");
        std::fs::write(&f, text).unwrap();
        args.extend(["--mesh".to_string(), f.display().to_string()]);
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    t.spawn_args("up", &args);
    t
}

fn ready_status(t: &TestMesh, sub: &shared::ipc::Sub<SupervisorStatus>) -> SupervisorStatus {
    t.wait_for(Duration::from_secs(30), "mesh not ready", || {
        sub.latest().unwrap().filter(all_ready)
    })
}

#[test]
fn every_killed_process_is_restarted_and_publishes_again() {
    let t = up("sup_kill", None);
    let obs = t.observer();
    let sup = obs.subscriber(topics::SUPERVISOR_STATUS).unwrap();
    let poses = obs.subscriber(topics::POSE).unwrap();
    let scans = obs.subscriber(topics::SCAN).unwrap();
    let vehicle = obs.subscriber(topics::VEHICLE).unwrap();
    let truth = obs.subscriber(topics::SIM_TRUTH).unwrap();
    let mut status = ready_status(&t, &sup);
    for name in ["plc-bridge", "nav200", "lrf", "sim"] {
        let old = pid_of(&status, name).unwrap();
        let killed_ns = now_ns();
        let killed = Instant::now();
        kill(old, libc::SIGKILL);
        // Publishing again: a fresh sample of what the process publishes.
        let fresh = |stamp: u64| stamp > killed_ns;
        let back = wait_until(Duration::from_secs(20), || match name {
            "plc-bridge" => vehicle
                .latest()
                .unwrap()
                .filter(|v| fresh(v.stamp_ns))
                .map(|_| ()),
            "nav200" => poses
                .latest()
                .unwrap()
                .filter(|p| p.valid && fresh(p.stamp_ns))
                .map(|_| ()),
            "lrf" => scans
                .latest()
                .unwrap()
                .filter(|s| s.is_valid() && fresh(s.stamp_ns))
                .map(|_| ()),
            _ => truth
                .latest()
                .unwrap()
                .filter(|s| fresh(s.stamp_ns))
                .map(|_| ()),
        });
        assert!(back.is_some(), "{name} did not come back\n{}", t.log("up"));
        eprintln!(
            "{name}: SIGKILL to publishing again {:.0} ms",
            killed.elapsed().as_secs_f64() * 1000.0
        );
        status = ready_status(&t, &sup);
        let new = pid_of(&status, name).unwrap();
        assert_ne!(new, old, "{name} has the same pid");
        assert!(!alive(old));
        let row = status.rows().iter().find(|r| r.name() == name).unwrap();
        assert_eq!(row.restarts, 1);
        assert_eq!(row.last_signal, libc::SIGKILL);
    }
    // After the simulator's restart, every driver reconnected by itself.
    wait_until(Duration::from_secs(20), || {
        poses.latest().unwrap().filter(|p| p.valid)
    })
    .expect("poses after the sim restart");
    wait_until(Duration::from_secs(20), || {
        scans.latest().unwrap().filter(|s| s.is_valid())
    })
    .expect("scans after the sim restart");
    assert!(!status.safe_stop);
}

#[test]
fn a_frozen_process_is_found_by_its_heartbeat_and_restarted() {
    let t = up("sup_sigstop", None);
    let obs = t.observer();
    let sup = obs.subscriber(topics::SUPERVISOR_STATUS).unwrap();
    let status = ready_status(&t, &sup);
    let old = pid_of(&status, "nav200").unwrap();
    let stopped = Instant::now();
    kill(old, libc::SIGSTOP);
    let status = wait_until(Duration::from_secs(10), || {
        sup.latest()
            .unwrap()
            .filter(|s| pid_of(s, "nav200").is_some_and(|p| p != old) && all_ready(s))
    })
    .unwrap_or_else(|| panic!("the frozen nav200 was not replaced\n{}", t.log("up")));
    eprintln!(
        "SIGSTOP to a ready replacement: {:.0} ms",
        stopped.elapsed().as_secs_f64() * 1000.0
    );
    assert!(t.log("up").contains("nav200: hung"), "{}", t.log("up"));
    assert!(!alive(old), "the frozen process was left behind");
    assert_eq!(
        status
            .rows()
            .iter()
            .find(|r| r.name() == "nav200")
            .unwrap()
            .restarts,
        1
    );
}

const CRASHING: &str = r#"
[supervisor]
intensity = 3
period_s = 60.0
backoff_initial_ms = 50
backoff_max_ms = 400
stable_after_s = 20.0
ready_timeout_ms = 10000

[[process]]
name = "sim"
restart = "permanent"
sim_only = true
ready_topic = "sim/truth"
heartbeat_deadline_ms = 1000
stop_timeout_ms = 3000

[[process]]
name = "plc-bridge"
restart = "permanent"
depends_on = ["sim"]
ready_topic = "resource/vehicle"
heartbeat_deadline_ms = 500
stop_timeout_ms = 2000

[[process]]
name = "broken"
args = ["run", "no-such-process"]
restart = "permanent"
depends_on = ["plc-bridge"]
heartbeat_deadline_ms = 1000
stop_timeout_ms = 1000
"#;

#[test]
fn a_process_that_crashes_at_every_start_ends_in_a_safe_stop_not_a_storm() {
    let mut t = up("sup_storm", Some(CRASHING));
    let obs = t.observer();
    let sup = obs.subscriber(topics::SUPERVISOR_STATUS).unwrap();
    let truth = obs.subscriber(topics::SIM_TRUTH).unwrap();
    let status = wait_until(Duration::from_secs(30), || {
        sup.latest().unwrap().filter(|s| s.safe_stop)
    })
    .unwrap_or_else(|| panic!("no safe stop\n{}", t.log("up")));
    assert!(
        status.reason().contains("broken") && status.reason().contains("intensity"),
        "{}",
        status.reason()
    );
    // The vehicle is held: a jog after the safe stop does not move it.
    t.spawn_args("drive", &["drive", "--v", "0.5", "--for", "2"]);
    let start = Instant::now();
    let mut last = status;
    while start.elapsed() < Duration::from_secs(3) {
        if let Some(s) = truth.latest().unwrap() {
            assert!(
                s.v_mps.abs() < 1e-6 && s.plc_setpoint_v_mps == 0.0,
                "moving during a safe stop: {s:?}"
            );
        }
        last = sup.latest().unwrap().unwrap_or(last);
        std::thread::sleep(Duration::from_millis(20));
    }
    let broken = last.rows().iter().find(|r| r.name() == "broken").unwrap();
    assert_eq!(broken.restarts, 4, "restarts went on after the safe stop");
    assert_eq!(ProcState::try_from(broken.state), Ok(ProcState::BackingOff));
    assert!(last.safe_stop, "the supervisor must keep saying so");
    assert!(
        t.wait_exit("up", Duration::ZERO).is_none(),
        "the supervisor gave up"
    );
    assert!(t.log("up").contains("SAFE STOP"));
}

#[test]
fn rest_for_one_restarts_the_dependents_with_their_dependency() {
    let mesh = CRASHING.replace("sim_only = true", "sim_only = true\nrest_for_one = true").replace(
        "[[process]]\nname = \"broken\"\nargs = [\"run\", \"no-such-process\"]\nrestart = \"permanent\"\ndepends_on = [\"plc-bridge\"]",
        "[[process]]\nname = \"nav200\"\nrestart = \"permanent\"\ndepends_on = [\"sim\"]\nready_topic = \"resource/pose\"",
    );
    let t = up("sup_rest_for_one", Some(&mesh));
    let obs = t.observer();
    let sup = obs.subscriber(topics::SUPERVISOR_STATUS).unwrap();
    let status = ready_status(&t, &sup);
    let (sim, bridge, nav) = (
        pid_of(&status, "sim").unwrap(),
        pid_of(&status, "plc-bridge").unwrap(),
        pid_of(&status, "nav200").unwrap(),
    );
    kill(sim, libc::SIGKILL);
    let after = wait_until(Duration::from_secs(20), || {
        sup.latest()
            .unwrap()
            .filter(|s| all_ready(s) && pid_of(s, "sim").is_some_and(|p| p != sim))
    })
    .unwrap_or_else(|| panic!("no restart\n{}", t.log("up")));
    assert_ne!(pid_of(&after, "plc-bridge").unwrap(), bridge);
    assert_ne!(pid_of(&after, "nav200").unwrap(), nav);
    // Dependents restarted on purpose are not counted as failures.
    assert_eq!(after.total_restarts, 1);
}

#[test]
fn no_child_outlives_a_killed_supervisor() {
    let mut t = up("sup_sigkill", None);
    let obs = t.observer();
    let sup = obs.subscriber(topics::SUPERVISOR_STATUS).unwrap();
    let status = ready_status(&t, &sup);
    let pids: Vec<u32> = status.rows().iter().map(|r| r.pid).collect();
    t.kill("up");
    let killed = Instant::now();
    let gone = wait_until(Duration::from_secs(1), || {
        pids.iter().all(|&p| !alive(p)).then_some(())
    });
    let survivors: Vec<u32> = pids.iter().copied().filter(|&p| alive(p)).collect();
    for &p in &survivors {
        kill(p, libc::SIGKILL);
    }
    assert!(
        gone.is_some(),
        "children alive 1 s after the supervisor's SIGKILL: {survivors:?}"
    );
    eprintln!(
        "all children gone {:.0} ms after the supervisor's SIGKILL",
        killed.elapsed().as_secs_f64() * 1000.0
    );
}

#[test]
fn a_clean_stop_leaves_nothing_in_dev_shm() {
    let mut t = up("sup_clean", None);
    {
        let obs = t.observer();
        let sup = obs.subscriber(topics::SUPERVISOR_STATUS).unwrap();
        ready_status(&t, &sup);
    }
    t.signal("up", libc::SIGINT);
    let status = t
        .wait_exit("up", Duration::from_secs(15))
        .expect("the supervisor did not stop");
    assert!(status.success(), "{status:?}\n{}", t.log("up"));
    let left: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.starts_with(&t.domain.prefix))
        .collect();
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
}
