//! Restart decisions, pure: which exits are restarted (OTP restart types), the
//! capped exponential back-off that resets after stable running (Kubernetes),
//! and the restart intensity per period after which the supervisor stops
//! restarting and escalates to a safe stop (OTP, systemd's start limits).

use shared::config::{RestartType, SupervisorConfig};
use std::collections::VecDeque;
use std::time::Duration;

/// How a child ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Exit {
    Code(i32),
    Signal(i32),
}

impl Exit {
    pub fn from_status(s: std::process::ExitStatus) -> Self {
        use std::os::unix::process::ExitStatusExt;
        match (s.code(), s.signal()) {
            (Some(c), _) => Exit::Code(c),
            (None, Some(sig)) => Exit::Signal(sig),
            (None, None) => Exit::Code(-1),
        }
    }

    pub fn abnormal(self) -> bool {
        !matches!(self, Exit::Code(0))
    }
}

impl std::fmt::Display for Exit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Exit::Code(c) => write!(f, "exit code {c}"),
            Exit::Signal(s) => write!(f, "signal {s} ({})", signal_name(*s)),
        }
    }
}

pub fn signal_name(s: i32) -> &'static str {
    match s {
        libc::SIGKILL => "SIGKILL",
        libc::SIGTERM => "SIGTERM",
        libc::SIGINT => "SIGINT",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGFPE => "SIGFPE",
        libc::SIGILL => "SIGILL",
        _ => "?",
    }
}

/// Is an exit restarted?
pub fn restarts(kind: RestartType, exit: Exit) -> bool {
    match kind {
        RestartType::Permanent => true,
        RestartType::Transient => exit.abnormal(),
        RestartType::Temporary => false,
    }
}

/// Back-off before restart number `consecutive` since the last stable run
/// (0 = the first): none for the first, so that a process that had been
/// running well is back before the vehicle notices (as an OTP supervisor
/// restarts a child at once); then initial * 2^(n-1), capped, so that a crash
/// loop slows down and the restart intensity decides.
pub fn backoff(cfg: &SupervisorConfig, consecutive: u32) -> Duration {
    let Some(n) = consecutive.checked_sub(1) else {
        return Duration::ZERO;
    };
    let ms = cfg.backoff_initial_ms.saturating_mul(1u64 << n.min(20));
    Duration::from_millis(ms.min(cfg.backoff_max_ms))
}

/// Restarts within the last `period_s`, over all children.
#[derive(Debug, Default)]
pub struct Intensity {
    times_s: VecDeque<f64>,
}

impl Intensity {
    /// Record a restart at `now_s`; true when the intensity is now exceeded.
    pub fn record(&mut self, cfg: &SupervisorConfig, now_s: f64) -> bool {
        self.times_s.push_back(now_s);
        while self
            .times_s
            .front()
            .is_some_and(|t| now_s - t > cfg.period_s)
        {
            self.times_s.pop_front();
        }
        self.times_s.len() as u32 > cfg.intensity
    }

    pub fn recent(&self) -> usize {
        self.times_s.len()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The supervisor settings the unit tests start from (lifecycle.rs's too).
    pub(crate) fn cfg() -> SupervisorConfig {
        SupervisorConfig {
            intensity: 3,
            period_s: 10.0,
            backoff_initial_ms: 100,
            backoff_max_ms: 1000,
            stable_after_s: 5.0,
            ready_timeout_ms: 1000,
            realtime_priority: None,
            log_dir: "logs".into(),
        }
    }

    #[test]
    fn restart_types() {
        use RestartType::*;
        assert!(restarts(Permanent, Exit::Code(0)));
        assert!(restarts(Permanent, Exit::Signal(9)));
        assert!(!restarts(Transient, Exit::Code(0)));
        assert!(restarts(Transient, Exit::Code(2)));
        assert!(restarts(Transient, Exit::Signal(11)));
        assert!(!restarts(Temporary, Exit::Signal(9)));
    }

    #[test]
    fn the_first_restart_is_immediate_then_backoff_doubles_and_caps() {
        let c = cfg();
        let ms: Vec<u128> = (0..7).map(|n| backoff(&c, n).as_millis()).collect();
        assert_eq!(ms, vec![0, 100, 200, 400, 800, 1000, 1000]);
        assert_eq!(backoff(&c, 200).as_millis(), 1000, "no overflow");
    }

    #[test]
    fn intensity_counts_within_the_period_only() {
        let c = cfg();
        let mut i = Intensity::default();
        assert!(!i.record(&c, 0.0));
        assert!(!i.record(&c, 1.0));
        assert!(!i.record(&c, 2.0));
        assert!(i.record(&c, 3.0), "a fourth restart within 10 s exceeds 3");
        let mut j = Intensity::default();
        for t in [0.0, 4.0, 8.0, 12.0, 16.0, 20.0] {
            assert!(!j.record(&c, t), "spread out restarts never exceed");
        }
    }
}
