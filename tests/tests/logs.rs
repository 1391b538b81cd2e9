//! The quiet terminal: `forkmesh up` with `RUST_LOG` unset shows the
//! supervisor's state changes and warnings only, while every process writes
//! its full log to `<log dir>/<process>.log`; a killed process's lines stay
//! in its file and its successor appends.

use harness::{TestMesh, ready_pid_of, wait_until};
use shared::msg::SupervisorStatus;
use shared::topics;
use std::time::Duration;

#[test]
fn a_mesh_logs_to_files_and_its_terminal_shows_state_changes() {
    let mut t = TestMesh::new("logs_quiet");
    let obs = t.observer();
    let sup = obs.subscriber(topics::SUPERVISOR_STATUS).unwrap();
    let mut cmd = t.command(&["up", "--sim"], "up");
    cmd.env_remove("RUST_LOG");
    t.track("up", cmd.spawn().unwrap());
    let ready = |s: &SupervisorStatus| s.count > 0 && s.rows().iter().all(|r| r.ready);
    let status = wait_until(Duration::from_secs(60), || {
        sup.latest().unwrap().filter(ready)
    })
    .unwrap_or_else(|| panic!("mesh not ready\n{}", t.log("up")));
    let names: Vec<String> = status.rows().iter().map(|r| r.name().to_string()).collect();
    let file = |name: &str| {
        std::fs::read_to_string(t.log_dir().join(format!("{name}.log"))).unwrap_or_default()
    };
    // Every process's full log (info) is in its file, the supervisor's too.
    let prefix = t.domain.prefix.clone();
    for name in &names {
        let line = format!("{name} starting in domain {prefix}");
        assert!(file(name).contains(&line), "{name}.log:\n{}", file(name));
    }
    assert!(
        file("supervisor").contains("nav200 ready"),
        "{}",
        file("supervisor")
    );

    // The NAV200 driver's rate line (every 10 s) goes to its file only.
    let rate = "resource/pose: ";
    wait_until(Duration::from_secs(30), || {
        file("nav200")
            .contains("bytes read -> published")
            .then_some(())
    })
    .unwrap_or_else(|| panic!("no rate line in nav200.log:\n{}", file("nav200")));
    let terminal = t.log("up");
    assert!(terminal.contains("nav200 ready"), "{terminal}");
    assert!(
        !terminal.contains(rate),
        "a rate line on the terminal:\n{terminal}"
    );
    assert!(
        !terminal.contains("starting in domain"),
        "a child's info line on the terminal:\n{terminal}"
    );

    // SIGKILL the driver: its lines stay, its successor appends.
    let old = ready_pid_of(&status, "nav200").unwrap();
    // SAFETY: kill(2) on a pid of this test's mesh.
    unsafe {
        libc::kill(old as i32, libc::SIGKILL);
    }
    wait_until(Duration::from_secs(30), || {
        sup.latest()
            .unwrap()
            .and_then(|s| ready_pid_of(&s, "nav200"))
            .filter(|&p| p != old)
    })
    .unwrap_or_else(|| panic!("nav200 did not come back\n{}", t.log("up")));
    let log = file("nav200");
    let starts = log.matches("nav200 starting in domain").count();
    assert_eq!(starts, 2, "nav200.log:\n{log}");
    assert!(log.contains(&format!("(pid {old})")), "{log}");
    let terminal = t.log("up");
    assert!(terminal.contains("nav200 died"), "{terminal}");

    t.signal("up", libc::SIGTERM);
    let exit = t
        .wait_exit("up", Duration::from_secs(30))
        .unwrap_or_else(|| panic!("the mesh did not stop\n{}", t.log("up")));
    assert!(exit.success(), "{exit:?}\n{}", t.log("up"));
    assert!(t.log("up").contains("stopping the mesh"));
}
