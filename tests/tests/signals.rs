//! Only SIGINT and SIGTERM stop the mesh. `forkmesh up` stopped and continued
//! (SIGSTOP, SIGCONT), or suspended with Ctrl-Z and resumed with `fg` in a
//! terminal, runs on with the same processes; a termination request sent
//! while it is stopped is not lost to the SIGCONT that follows it.

use harness::{TestMesh, alive, all_ready, kill, pids, proc_state, wait_until};
use shared::clock::now_ns;
use shared::ipc::Sub;
use shared::msg::SupervisorStatus;
use shared::topics;
use std::time::{Duration, Instant};

fn ready_status(t: &TestMesh, sub: &Sub<SupervisorStatus>, log: &str) -> SupervisorStatus {
    wait_until(Duration::from_secs(30), || {
        sub.latest().unwrap().filter(all_ready)
    })
    .unwrap_or_else(|| panic!("mesh not ready\n{log}\n{}", t.logs()))
}

/// Every process of the mesh (the supervisor and its children) in `state`.
fn wait_all_in(pids: &[u32], stopped: bool) -> bool {
    wait_until(Duration::from_secs(10), || {
        pids.iter()
            .all(|&p| (proc_state(p) == Some('T')) == stopped)
            .then_some(())
    })
    .is_some()
}

/// The mesh runs on after a resume at `resumed_ns`: fresh status from the
/// same supervisor, every child ready with the pid it had, no restart.
fn assert_runs_on(
    t: &TestMesh,
    sup: &Sub<SupervisorStatus>,
    before: &SupervisorStatus,
    resumed_ns: u64,
    log: &dyn Fn() -> String,
) {
    let after = wait_until(Duration::from_secs(10), || {
        sup.latest()
            .unwrap()
            .filter(|s| s.stamp_ns > resumed_ns + 2_000_000_000 && all_ready(s))
    })
    .unwrap_or_else(|| {
        panic!(
            "no ready mesh 2 s after the resume\n{}\n{}",
            log(),
            t.logs()
        )
    });
    // The devices and their drivers too: a fresh pose and vehicle state.
    let obs = t.observer();
    let (poses, vehicle) = (
        obs.subscriber(topics::POSE).unwrap(),
        obs.subscriber(topics::VEHICLE).unwrap(),
    );
    let fresh = |stamp: u64| stamp > resumed_ns + 2_000_000_000;
    wait_until(Duration::from_secs(10), || {
        poses
            .latest()
            .unwrap()
            .filter(|p| p.valid && fresh(p.stamp_ns))
    })
    .unwrap_or_else(|| panic!("no pose after the resume\n{}\n{}", log(), t.logs()));
    wait_until(Duration::from_secs(10), || {
        vehicle.latest().unwrap().filter(|v| fresh(v.stamp_ns))
    })
    .unwrap_or_else(|| panic!("no vehicle state after the resume\n{}", log()));
    assert_eq!(after.supervisor_pid, before.supervisor_pid);
    assert_eq!(
        pids(&after),
        pids(before),
        "a process was replaced\n{}",
        log()
    );
    assert_eq!(
        after.total_restarts,
        0,
        "restarts after the resume\n{}",
        log()
    );
    assert!(!log().contains("stopping the mesh"), "{}", log());
    assert!(!log().contains("hung"), "a child taken for hung\n{}", log());
}

/// Hole 11 of issue 11. Before: the supervisor's `Mesh::sleep` took the
/// wait that SIGCONT broke for a termination request: "stopping the mesh"
/// at the resume, every child stopped, the supervisor gone. After: it runs
/// on (same pids, no restart, fresh status), and SIGINT still stops it.
#[test]
fn up_stopped_and_continued_runs_on() {
    let mut t = TestMesh::new("sig_stopcont");
    t.spawn_args("up", &["up", "--sim"]);
    let obs = t.observer();
    let sup = obs.subscriber(topics::SUPERVISOR_STATUS).unwrap();
    let before = ready_status(&t, &sup, "");
    let pid = before.supervisor_pid;
    kill(pid, libc::SIGSTOP);
    assert!(wait_all_in(&[pid], true), "the supervisor did not stop");
    // Longer than every heartbeat deadline of config/mesh.toml (1 s).
    std::thread::sleep(Duration::from_secs(2));
    let resumed_ns = now_ns();
    kill(pid, libc::SIGCONT);
    assert_runs_on(&t, &sup, &before, resumed_ns, &|| t.log("up"));
    t.signal("up", libc::SIGINT);
    let status = t
        .wait_exit("up", Duration::from_secs(15))
        .expect("SIGINT did not stop the mesh");
    assert!(status.success(), "{status:?}\n{}", t.log("up"));
    assert!(t.log("up").contains("stopping the mesh"));
    let last = sup.latest().unwrap().expect("the last status");
    assert!(
        last.rows().iter().all(|r| !r.ready && r.pid == 0),
        "the stopped mesh's last status: {:?}",
        pids(&last)
    );
}

/// What a shell's `kill %1` and systemd do to a stopped job: SIGTERM, then
/// SIGCONT. iceoryx2 keeps only the last signal it caught; before the
/// termination flag of `shared::ipc` the SIGCONT would have overwritten the
/// SIGTERM for a loop that goes on after an interrupt. After: it stops.
#[test]
fn a_sigterm_sent_while_stopped_is_not_lost_to_the_sigcont() {
    let mut t = TestMesh::new("sig_termcont");
    t.spawn_args("up", &["up", "--sim"]);
    let obs = t.observer();
    let sup = obs.subscriber(topics::SUPERVISOR_STATUS).unwrap();
    let before = ready_status(&t, &sup, "");
    let pid = before.supervisor_pid;
    kill(pid, libc::SIGSTOP);
    assert!(wait_all_in(&[pid], true), "the supervisor did not stop");
    kill(pid, libc::SIGTERM);
    kill(pid, libc::SIGCONT);
    let status = t
        .wait_exit("up", Duration::from_secs(15))
        .unwrap_or_else(|| panic!("the SIGTERM was lost\n{}", t.log("up")));
    assert!(status.success(), "{status:?}\n{}", t.log("up"));
    for (name, p) in pids(&before) {
        assert!(!alive(p), "{name} (pid {p}) outlived the supervisor");
    }
}

/// Hole 11 of issue 11, in a real terminal. Before: iceoryx2 caught Ctrl-Z's
/// SIGTSTP, so nothing was suspended, and the interrupted sleep was taken
/// for a termination request: the mesh stopped at the Ctrl-Z. After: Ctrl-Z
/// suspends the whole job (the supervisor and its children, as the shell's
/// process group), `fg` resumes it and it runs on with the same processes;
/// Ctrl-C then stops it cleanly.
#[test]
fn ctrl_z_and_fg_in_a_terminal_suspend_and_resume_the_mesh() {
    let t = TestMesh::new("sig_ctrl_z");
    let obs = t.observer();
    let sup = obs.subscriber(topics::SUPERVISOR_STATUS).unwrap();
    let mut term = t.terminal("terminal");
    term.type_keys("\"$FORKMESH\" up --sim\n");
    let before = ready_status(&t, &sup, &term.screen());
    let pid = before.supervisor_pid;
    let mut mesh: Vec<u32> = before.rows().iter().map(|r| r.pid).collect();
    mesh.push(pid);
    term.type_keys("\x1a");
    assert!(
        wait_all_in(&mesh, true),
        "Ctrl-Z did not suspend the mesh (alive: {})\n{}",
        alive(pid),
        term.screen()
    );
    let stopped = Instant::now();
    std::thread::sleep(Duration::from_secs(2));
    assert!(mesh.iter().all(|&p| proc_state(p) == Some('T')));
    let resumed_ns = now_ns();
    term.type_keys("fg\n");
    assert!(wait_all_in(&mesh, false), "fg did not resume the mesh");
    eprintln!("suspended {:.1} s", stopped.elapsed().as_secs_f64());
    assert_runs_on(&t, &sup, &before, resumed_ns, &|| term.screen());
    term.type_keys("\x03");
    let gone = wait_until(Duration::from_secs(15), || {
        mesh.iter().all(|&p| !alive(p)).then_some(())
    });
    assert!(
        gone.is_some(),
        "Ctrl-C did not stop the mesh\n{}",
        term.screen()
    );
    assert!(term.screen().contains("stopping the mesh"));
}
