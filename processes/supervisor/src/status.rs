//! What the supervisor says of the mesh: supervisor/status (a row per
//! child: its pid, state, readiness, restarts, last exit, heartbeat age and
//! last downtime) and the one line `systemctl status` shows. Read from the
//! lifecycle core and the children's pids, at a time the caller gives: no
//! clock and no process of its own, so the rows are unit-tested.

use crate::lifecycle::Lifecycle;
use crate::policy::Exit;
use shared::msg::SupervisorStatus;
use std::time::Instant;

/// The status at `now`: `pids[i]` is child `i`'s running process, if any.
pub fn status(
    core: &Lifecycle,
    pids: &[Option<u32>],
    seq: u64,
    stamp_ns: u64,
    now: Instant,
) -> SupervisorStatus {
    let mut s = SupervisorStatus {
        stamp_ns,
        seq,
        supervisor_pid: std::process::id(),
        count: pids.len() as u32,
        safe_stop: core.safe_stop().is_some(),
        total_restarts: core.children().iter().map(|c| c.restarts).sum(),
        ..Default::default()
    };
    s.set_reason(core.safe_stop().unwrap_or(""));
    for (row, (c, pid)) in s.processes.iter_mut().zip(core.children().iter().zip(pids)) {
        row.set_name(&c.spec.name);
        row.pid = pid.unwrap_or(0);
        row.state = c.state as u8;
        row.ready = c.ready;
        row.restarts = c.restarts;
        row.started_ns = if pid.is_some() { c.started_ns } else { 0 };
        match c.last_exit {
            Some(Exit::Code(code)) => row.last_exit_code = code,
            Some(Exit::Signal(sig)) => {
                row.last_exit_code = -1;
                row.last_signal = sig;
            }
            None => {}
        }
        row.heartbeat_age_ms = c.last_beat.map_or(u32::MAX, |b| {
            now.saturating_duration_since(b)
                .as_millis()
                .min(u32::MAX as u128 - 1) as u32
        });
        row.last_downtime_ms = c.last_downtime.map_or(0, |d| d.as_millis() as u32);
    }
    s
}

/// One line for `systemctl status`.
pub fn summary(core: &Lifecycle) -> String {
    if let Some(reason) = core.safe_stop() {
        return format!("SAFE STOP: {reason}");
    }
    let ready = core.children().iter().filter(|c| c.ready).count();
    let restarts: u32 = core.children().iter().map(|c| c.restarts).sum();
    format!(
        "{ready}/{} ready, {restarts} restarts",
        core.children().len()
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lifecycle::Event;
    use crate::lifecycle::tests::{cfg, spec};
    use shared::config::RestartType;
    use shared::msg::ProcState;
    use std::time::Duration;

    #[test]
    fn rows_say_each_childs_pid_state_beat_age_and_last_exit() {
        let t0 = Instant::now();
        let ms = |m: u64| t0 + Duration::from_millis(m);
        let specs = vec![
            spec("sim", RestartType::Permanent, &[]),
            spec("nav200", RestartType::Permanent, &["sim"]),
        ];
        let mut core = Lifecycle::new(cfg(), specs, t0);
        core.on(
            ms(0),
            Event::Spawned {
                child: 0,
                started_ns: 7,
            },
        );
        core.on(ms(100), Event::Beat(0));
        core.on(
            ms(100),
            Event::Tick {
                child: 0,
                ready: true,
            },
        );
        let s = status(&core, &[Some(41), None], 3, 99, ms(350));
        assert_eq!((s.seq, s.stamp_ns, s.count), (3, 99, 2));
        assert!(!s.safe_stop);
        let [sim, nav] = [&s.processes[0], &s.processes[1]];
        assert_eq!((sim.pid, sim.started_ns, sim.ready), (41, 7, true));
        assert_eq!(sim.state, ProcState::Running as u8);
        assert_eq!(sim.heartbeat_age_ms, 250);
        assert_eq!((nav.pid, nav.started_ns, nav.ready), (0, 0, false));
        assert_eq!(nav.heartbeat_age_ms, u32::MAX, "never beat");
        assert_eq!(summary(&core), "1/2 ready, 0 restarts");
        // Killed: the row keeps the signal, the restart is counted.
        core.on(ms(400), Event::Exited(0, Exit::Signal(9)));
        let s = status(&core, &[None, None], 4, 100, ms(400));
        assert_eq!(
            (s.processes[0].last_exit_code, s.processes[0].last_signal),
            (-1, 9)
        );
        assert_eq!(s.processes[0].pid, 0);
    }
}
