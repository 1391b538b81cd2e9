//! Real-time scheduling and locked memory for the time-critical processes
//! (the PLC bridge, the action process, the drivers, the simulator's device
//! loop): on a 2-core vehicle PC that also builds, logs or plans, a bridge
//! that does not run for 200 ms trips the PLC. Where the kernel allows it
//! (root, CAP_SYS_NICE, systemd's `CPUSchedulingPolicy=fifo` with
//! `LimitRTPRIO`), the supervisor starts them under SCHED_FIFO at the
//! priority mesh.toml gives; where it does not, they run at normal priority
//! and the supervisor says so once per process. The supervisor's own thread
//! uses SCHED_RESET_ON_FORK, so that what it starts is real-time only when
//! mesh.toml says so; a thread of a real-time process that does bulk work
//! (the simulator's renderer, the action's checkpoint writer) leaves it.
//!
//! These processes sleep on their devices and on iceoryx2 events and use
//! about 1 % of a core each, so FIFO does not starve the rest; the kernel's
//! real-time throttling (sched_rt_runtime_us) bounds a runaway anyway.

use std::io;

pub use crate::config::MAX_PRIORITY;

/// Set by the supervisor in a child whose memory is to be locked (mlockall
/// does not survive exec, so the child does it itself).
pub const LOCK_MEMORY_ENV: &str = "FORKMESH_LOCK_MEMORY";

/// SCHED_FIFO at `priority` for the calling thread: between fork and exec
/// the only one, so the whole process, whose threads inherit it. With
/// `reset_on_fork`, the threads and processes it starts run at normal
/// priority instead (the supervisor's thread, whose children get their own
/// policy). Async-signal-safe: meant for `CommandExt::pre_exec`.
pub fn set_fifo(priority: u8, reset_on_fork: bool) -> io::Result<()> {
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    let policy = if reset_on_fork {
        libc::SCHED_FIFO | libc::SCHED_RESET_ON_FORK
    } else {
        libc::SCHED_FIFO
    };
    // SAFETY: sched_setscheduler on the calling thread with a valid param.
    let r = unsafe { libc::sched_setscheduler(0, policy, &param) };
    if r == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Back to normal scheduling for the calling thread: a thread of a real-time
/// process that does bulk work (the simulator's renderer) must not compete
/// with the device loops at their priority.
pub fn leave_realtime() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: as in set_fifo. Lowering one's own priority is always allowed.
    unsafe {
        libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
    }
}

/// The scheduling policy and priority of `pid` (0: the calling thread).
pub fn policy_of(pid: i32) -> Option<(i32, i32)> {
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: reads into a valid param.
    let (policy, r) = unsafe {
        (
            libc::sched_getscheduler(pid),
            libc::sched_getparam(pid, &mut param),
        )
    };
    (policy >= 0 && r == 0).then_some((policy & !libc::SCHED_RESET_ON_FORK, param.sched_priority))
}

/// `SCHED_FIFO 50`, `SCHED_OTHER`.
pub fn describe(policy: (i32, i32)) -> String {
    match policy {
        (libc::SCHED_FIFO, p) => format!("SCHED_FIFO {p}"),
        (libc::SCHED_RR, p) => format!("SCHED_RR {p}"),
        (libc::SCHED_OTHER, _) => "SCHED_OTHER".into(),
        (other, p) => format!("policy {other} priority {p}"),
    }
}

/// In a process the supervisor started: lock its memory if asked
/// ([`LOCK_MEMORY_ENV`]), and log how it is scheduled.
pub fn apply_from_env(process: &str) {
    let lock = std::env::var_os(LOCK_MEMORY_ENV).is_some_and(|v| v == "1");
    let mut locked = String::new();
    if lock {
        // SAFETY: mlockall has no memory effects on the program's data.
        let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if r == 0 {
            locked = ", memory locked".into();
        } else {
            tracing::warn!(
                "{process}: its memory cannot be locked ({}; raise RLIMIT_MEMLOCK, \
                 systemd: LimitMEMLOCK=infinity): page faults may delay its cycle",
                io::Error::last_os_error()
            );
        }
    }
    if let Some(p) = policy_of(0)
        && (p.0 != libc::SCHED_OTHER || lock)
    {
        tracing::info!("{process}: scheduled {}{locked}", describe(p));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_thread_that_leaves_realtime_is_normal() {
        std::thread::spawn(|| {
            // Where permitted (root), FIFO first; then back.
            let fifo = set_fifo(10, false).is_ok();
            if fifo {
                assert_eq!(policy_of(0), Some((libc::SCHED_FIFO, 10)));
            }
            leave_realtime();
            assert_eq!(policy_of(0).map(|p| p.0), Some(libc::SCHED_OTHER));
        })
        .join()
        .unwrap();
    }

    #[test]
    fn policies_read_as_people_write_them() {
        assert_eq!(describe((libc::SCHED_FIFO, 50)), "SCHED_FIFO 50");
        assert_eq!(describe((libc::SCHED_OTHER, 0)), "SCHED_OTHER");
    }
}
