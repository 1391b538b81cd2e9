//! A child process's plumbing: how it is started (the forkmesh executable
//! with the process's arguments, its domain, the supervisor's pid, real-time
//! scheduling set between fork and exec), how it dies with the supervisor,
//! how it is signalled and stopped.

use crate::notify;
use anyhow::{Context, Result};
use shared::config::ProcessSpec;
use shared::ipc::{Domain, PREFIX_ENV};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// Set in each child: the supervisor's pid.
pub const PARENT_ENV: &str = "FORKMESH_PARENT_PID";

/// In a child of the supervisor: exit when the supervisor dies.
pub fn die_with_parent() {
    let Some(expected) = std::env::var(PARENT_ENV)
        .ok()
        .and_then(|p| p.parse::<i32>().ok())
    else {
        return;
    };
    // SAFETY: prctl(PR_SET_PDEATHSIG) and getppid have no memory effects.
    unsafe {
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
        if libc::getppid() != expected {
            eprintln!("forkmesh: the supervisor (pid {expected}) is gone; exiting");
            std::process::exit(1);
        }
    }
}

pub fn spawn(spec: &ProcessSpec, domain: &Domain) -> Result<Child> {
    use std::os::unix::process::CommandExt;
    let exe = std::env::current_exe().context("locate the forkmesh executable")?;
    let mut cmd = Command::new(exe);
    cmd.args(spec.argv())
        .env(PARENT_ENV, std::process::id().to_string())
        .env(PREFIX_ENV, &domain.prefix)
        // systemd's notify socket is the supervisor's alone.
        .env_remove(notify::SOCKET_ENV)
        .env_remove(notify::WATCHDOG_USEC_ENV)
        .env_remove(notify::WATCHDOG_PID_ENV);
    if spec.lock_memory {
        cmd.env(shared::rt::LOCK_MEMORY_ENV, "1");
    }
    if let Some(prio) = spec.realtime_priority {
        // SAFETY: between fork and exec only sched_setscheduler runs, which is
        // async-signal-safe; a refusal is seen (and logged) by the caller.
        unsafe {
            cmd.pre_exec(move || {
                let _ = shared::rt::set_fifo(prio, false);
                Ok(())
            });
        }
    }
    cmd.spawn().with_context(|| format!("spawn {}", spec.name))
}

/// Log once per process when its real-time scheduling was refused.
pub fn check_realtime(spec: &ProcessSpec, pid: u32, warned: &mut bool) {
    let Some(prio) = spec.realtime_priority else {
        return;
    };
    let got = i32::try_from(pid).ok().and_then(shared::rt::policy_of);
    if got != Some((libc::SCHED_FIFO, i32::from(prio))) && !*warned {
        *warned = true;
        tracing::warn!(
            "{}: SCHED_FIFO {prio} not permitted (needs root or CAP_SYS_NICE; systemd: \
             CPUSchedulingPolicy=fifo and LimitRTPRIO={prio}); it runs {}",
            spec.name,
            got.map_or("unscheduled".into(), shared::rt::describe)
        );
    }
}

pub fn signal(child: &Child, sig: i32) {
    // SAFETY: kill on the pid of a child we have not reaped yet.
    unsafe {
        libc::kill(child.id() as i32, sig);
    }
}

/// SIGTERM, then SIGKILL once `timeout` has passed; reaped either way.
pub fn stop(mut child: Child, timeout: Duration, name: &str) {
    signal(&child, libc::SIGTERM);
    let deadline = Instant::now() + timeout;
    loop {
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        if Instant::now() >= deadline {
            tracing::warn!(
                "{name} did not stop within {} ms: SIGKILL",
                timeout.as_millis()
            );
            let _ = child.kill();
            let _ = child.wait();
            return;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}
