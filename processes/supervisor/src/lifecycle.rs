//! The children's lifecycle, pure: what the supervisor decides, fed
//! [`Event`]s (a beat seen, an exit reaped, a spawn done or failed, a tick
//! with the readiness probe's answer, time it did not run, the stop) at a
//! time the caller gives, returning [`Action`]s (spawn, SIGKILL, SIGTERM,
//! stop, log lines) that the shell (lib.rs) carries out with the system
//! calls. It owns every child's state, the restart intensity, the safe stop
//! and the death history; the shell owns the processes, their pidfds, the
//! heartbeat listeners and the probes.
//!
//! A child goes Waiting -> Starting (spawned) -> Running (its probe saw a
//! fresh sample, or a beat) and, when it dies, BackingOff -> Starting
//! again, or Stopped when its restart type says so. Starting too long, or
//! Running without a beat for its deadline, is a hang: SIGKILL, and its
//! exit is then a death like any other, with that cause. An exit the
//! supervisor asked for (rest_for_one) is no failure: back to Waiting.

use crate::Death;
use crate::policy::{self, Exit, Intensity};
use shared::config::{ProcessSpec, SupervisorConfig};
use shared::msg::ProcState;
use std::path::Path;
use std::time::{Duration, Instant};

/// The processes of the mesh file that this run starts, in its order:
/// `sim_only` ones only with the simulator, `record_only` ones (the
/// recorder) only with a recording, and then with `-o FILE`; `fleet_only`
/// ones (the fleet link) only on a vehicle of a fleet.
pub fn selected(
    processes: &[ProcessSpec],
    sim: bool,
    record: Option<&Path>,
    fleet: bool,
) -> Vec<ProcessSpec> {
    processes
        .iter()
        .filter(|p| {
            (sim || !p.sim_only) && (record.is_some() || !p.record_only) && (fleet || !p.fleet_only)
        })
        .map(|p| {
            let mut spec = p.clone();
            if let (true, Some(file)) = (spec.record_only, record) {
                spec.args
                    .extend(["-o".to_string(), file.display().to_string()]);
            }
            spec
        })
        .collect()
}

/// What happened, as the shell saw it.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// Child `i` beat.
    Beat(usize),
    /// Child `i`'s process ended.
    Exited(usize, Exit),
    /// [`Action::Spawn`] started child `i`; `started_ns` was taken just before.
    Spawned { child: usize, started_ns: u64 },
    /// [`Action::Spawn`] could not start child `i`.
    SpawnFailed(usize),
    /// Child `i`'s turn in a tick; `ready`: its probe (asked only when
    /// [`Lifecycle::awaits_ready`] says so) saw it ready.
    Tick { child: usize, ready: bool },
    /// The supervisor did not run for this long (stopped, starved).
    Unwatched(Duration),
    /// Stop the mesh.
    Stop,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    Info,
    Warn,
    Error,
}

/// What the shell is to do, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Start child `i`'s process, then report [`Event::Spawned`] or
    /// [`Event::SpawnFailed`].
    Spawn(usize),
    /// SIGKILL child `i`'s process, if it has one.
    Kill(usize),
    /// SIGTERM child `i`'s process, if it has one.
    Term(usize),
    /// Shutdown: SIGTERM child `i`, SIGKILL after `timeout`, wait for it;
    /// one after the other, in the order given.
    Stop {
        child: usize,
        timeout: Duration,
    },
    Log(Level, String),
}

/// One child as the supervisor sees it (read by the shell for the status).
#[derive(Debug, Clone)]
pub struct Child {
    pub spec: ProcessSpec,
    pub state: ProcState,
    /// A process of it is running (spawned, not reaped yet).
    pub alive: bool,
    pub ready: bool,
    pub started: Option<Instant>,
    pub started_ns: u64,
    pub last_beat: Option<Instant>,
    pub restart_at: Option<Instant>,
    /// Restarts since the last stable run: the back-off exponent.
    pub consecutive: u32,
    pub restarts: u32,
    pub last_exit: Option<Exit>,
    pub died_at: Option<Instant>,
    pub last_downtime: Option<Duration>,
    /// Stopped on purpose (rest_for_one): its exit is not a failure.
    pub expected_exit: bool,
    /// Why the supervisor killed it (a hang), for the history.
    pub kill_cause: Option<String>,
}

impl Child {
    fn new(spec: ProcessSpec) -> Self {
        Self {
            spec,
            state: ProcState::Waiting,
            alive: false,
            ready: false,
            started: None,
            started_ns: 0,
            last_beat: None,
            restart_at: None,
            consecutive: 0,
            restarts: 0,
            last_exit: None,
            died_at: None,
            last_downtime: None,
            expected_exit: false,
            kill_cause: None,
        }
    }
}

pub struct Lifecycle {
    cfg: SupervisorConfig,
    children: Vec<Child>,
    intensity: Intensity,
    start: Instant,
    safe_stop: Option<String>,
    history: Vec<Death>,
}

impl Lifecycle {
    /// The children in start order (config/mesh.toml's); `start` is when
    /// the supervisor started (the history's zero).
    pub fn new(cfg: SupervisorConfig, specs: Vec<ProcessSpec>, start: Instant) -> Self {
        Self {
            cfg,
            children: specs.into_iter().map(Child::new).collect(),
            intensity: Intensity::default(),
            start,
            safe_stop: None,
            history: Vec::new(),
        }
    }

    pub fn children(&self) -> &[Child] {
        &self.children
    }

    pub fn safe_stop(&self) -> Option<&str> {
        self.safe_stop.as_deref()
    }

    pub fn history(&self) -> &[Death] {
        &self.history
    }

    pub fn take_history(&mut self) -> Vec<Death> {
        std::mem::take(&mut self.history)
    }

    /// Every child is ready.
    pub fn all_ready(&self) -> bool {
        self.children.iter().all(|c| c.ready)
    }

    /// When child `i` waits to be found ready: since when a sample counts
    /// (CLOCK_MONOTONIC ns), and whether a beat came since its start (what
    /// heartbeat readiness asks).
    pub fn awaits_ready(&self, i: usize) -> Option<(u64, bool)> {
        let c = &self.children[i];
        (c.state == ProcState::Starting).then(|| {
            let beat_seen = c.last_beat.zip(c.started).is_some_and(|(b, s)| b >= s);
            (c.started_ns, beat_seen)
        })
    }

    pub fn on(&mut self, now: Instant, event: Event) -> Vec<Action> {
        let mut out = Vec::new();
        match event {
            Event::Beat(i) => self.children[i].last_beat = Some(now),
            Event::Exited(i, exit) => self.exited(i, exit, now, &mut out),
            Event::Spawned { child, started_ns } => {
                let c = &mut self.children[child];
                c.alive = true;
                c.state = ProcState::Starting;
                c.started = Some(now);
                c.started_ns = started_ns;
                c.last_beat = None;
                c.ready = false;
                c.kill_cause = None;
                c.expected_exit = false;
            }
            Event::SpawnFailed(i) => {
                let c = &mut self.children[i];
                c.state = ProcState::BackingOff;
                c.restart_at = Some(now + policy::backoff(&self.cfg, c.consecutive));
            }
            Event::Tick { child, ready } => self.tick(child, ready, now, &mut out),
            Event::Unwatched(gap) => {
                out.push(Action::Log(
                    Level::Warn,
                    format!(
                        "the supervisor did not run for {} ms (stopped or starved): \
                         that time does not count against heartbeat and ready deadlines",
                        gap.as_millis()
                    ),
                ));
                // Beats sent meanwhile are still in the listeners and
                // count at the next tick.
                for c in &mut self.children {
                    c.last_beat = c.last_beat.map(|b| b + gap);
                    c.started = c.started.map(|s| s + gap);
                }
            }
            Event::Stop => {
                // Reverse start order: what depends on a process stops
                // before it.
                for (i, c) in self.children.iter_mut().enumerate().rev() {
                    c.state = ProcState::Stopping;
                    // The last status says so: a stopped mesh is not a ready one.
                    c.ready = false;
                    if c.alive {
                        c.alive = false;
                        c.state = ProcState::Stopped;
                        out.push(Action::Stop {
                            child: i,
                            timeout: Duration::from_millis(c.spec.stop_timeout_ms),
                        });
                    }
                }
            }
        }
        out
    }

    fn deps_ready(&self, i: usize) -> bool {
        self.children[i].spec.depends_on.iter().all(|d| {
            // A dependency left out (sim_only without --sim) does not block.
            self.children
                .iter()
                .find(|c| &c.spec.name == d)
                .is_none_or(|c| c.ready)
        })
    }

    fn tick(&mut self, i: usize, ready: bool, now: Instant, out: &mut Vec<Action>) {
        let ready_timeout = Duration::from_millis(self.cfg.ready_timeout_ms);
        let c = &mut self.children[i];
        match c.state {
            ProcState::Starting if ready => {
                c.state = ProcState::Running;
                c.ready = true;
                match c.died_at.take() {
                    Some(d) => {
                        let down = now.saturating_duration_since(d);
                        c.last_downtime = Some(down);
                        out.push(Action::Log(
                            Level::Info,
                            format!(
                                "{} is back: {:.3} s from its death to ready",
                                c.spec.name,
                                down.as_secs_f64()
                            ),
                        ));
                        let name = &c.spec.name;
                        if let Some(h) = self
                            .history
                            .iter_mut()
                            .rev()
                            .find(|h| &h.process == name && h.downtime_s.is_none())
                        {
                            h.downtime_s = Some(down.as_secs_f64());
                        }
                    }
                    None => out.push(Action::Log(Level::Info, format!("{} ready", c.spec.name))),
                }
            }
            ProcState::Starting => {
                if c.started
                    .is_some_and(|s| now.saturating_duration_since(s) > ready_timeout)
                {
                    let cause = format!("not ready within {} ms", self.cfg.ready_timeout_ms);
                    kill(i, c, cause, out);
                }
            }
            ProcState::Running => {
                let deadline = Duration::from_millis(c.spec.heartbeat_deadline_ms);
                // Ready by its topic before its first beat arrived: the
                // deadline runs from the start, not from a beat never seen.
                let last = c.last_beat.or(c.started);
                let late = last.is_none_or(|b| now.saturating_duration_since(b) > deadline);
                if late && c.kill_cause.is_none() {
                    let age = c.last_beat.map_or("never".into(), |b| {
                        format!("{} ms ago", now.saturating_duration_since(b).as_millis())
                    });
                    let cause = format!(
                        "hung: last heartbeat {age} (deadline {} ms)",
                        c.spec.heartbeat_deadline_ms
                    );
                    kill(i, c, cause, out);
                }
                let stable = c.started.is_some_and(|s| {
                    now.saturating_duration_since(s).as_secs_f64() > self.cfg.stable_after_s
                });
                if stable {
                    c.consecutive = 0;
                }
            }
            ProcState::Waiting => {
                if self.safe_stop.is_none() && self.deps_ready(i) {
                    out.push(Action::Spawn(i));
                }
            }
            ProcState::BackingOff => {
                if self.safe_stop.is_none()
                    && c.restart_at.is_some_and(|t| now >= t)
                    && self.deps_ready(i)
                {
                    out.push(Action::Spawn(i));
                }
            }
            ProcState::Stopped | ProcState::Stopping => {}
        }
    }

    fn exited(&mut self, i: usize, exit: Exit, now: Instant, out: &mut Vec<Action>) {
        let now_s = now.saturating_duration_since(self.start).as_secs_f64();
        let c = &mut self.children[i];
        c.alive = false;
        c.ready = false;
        c.last_exit = Some(exit);
        c.started = None;
        if c.expected_exit {
            c.expected_exit = false;
            c.state = ProcState::Waiting;
            return;
        }
        let cause = c
            .kill_cause
            .take()
            .unwrap_or_else(|| format!("died: {exit}"));
        out.push(Action::Log(Level::Warn, format!("{} {cause}", c.spec.name)));
        c.died_at.get_or_insert(now);
        self.history.push(Death {
            process: c.spec.name.clone(),
            at_s: now_s,
            exit,
            cause: cause.clone(),
            downtime_s: None,
        });
        if !policy::restarts(c.spec.restart, exit) {
            out.push(Action::Log(
                Level::Info,
                format!("{}: {:?}, not restarted", c.spec.name, c.spec.restart),
            ));
            c.state = ProcState::Stopped;
            return;
        }
        if self.intensity.record(&self.cfg, now_s) && self.safe_stop.is_none() {
            let reason = format!(
                "restart intensity exceeded: {} restarts within {} s, last {} ({cause})",
                self.intensity.recent(),
                self.cfg.period_s,
                c.spec.name
            );
            out.push(Action::Log(
                Level::Error,
                format!("SAFE STOP: {reason}; motion stays stopped, the supervisor stays up"),
            ));
            self.safe_stop = Some(reason);
        }
        let delay = policy::backoff(&self.cfg, c.consecutive);
        c.consecutive += 1;
        c.restarts += 1;
        c.state = ProcState::BackingOff;
        c.restart_at = Some(now + delay);
        if self.safe_stop.is_none() {
            out.push(Action::Log(
                Level::Info,
                format!(
                    "{}: restart {} in {} ms",
                    c.spec.name,
                    c.restarts,
                    delay.as_millis()
                ),
            ));
        }
        if c.spec.rest_for_one {
            let name = c.spec.name.clone();
            self.restart_dependents(&name, out);
        }
    }

    /// rest_for_one: stop whatever depends on `name`, directly or not (a
    /// dependent later in the start order); each starts again once `name`
    /// is ready.
    fn restart_dependents(&mut self, name: &str, out: &mut Vec<Action>) {
        let mut gone = vec![name.to_string()];
        for (j, c) in self.children.iter_mut().enumerate() {
            if c.spec.depends_on.iter().any(|d| gone.contains(d)) {
                gone.push(c.spec.name.clone());
                if c.alive {
                    out.push(Action::Log(
                        Level::Info,
                        format!("{} restarts with {name} (rest_for_one)", c.spec.name),
                    ));
                    c.expected_exit = true;
                    out.push(Action::Term(j));
                }
            }
        }
    }
}

fn kill(i: usize, c: &mut Child, cause: String, out: &mut Vec<Action>) {
    out.push(Action::Log(
        Level::Warn,
        format!("{}: {cause}; killing it", c.spec.name),
    ));
    out.push(Action::Kill(i));
    c.kill_cause = Some(cause);
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use shared::config::RestartType;

    pub(crate) fn cfg() -> SupervisorConfig {
        SupervisorConfig {
            intensity: 100,
            ..crate::policy::tests::cfg()
        }
    }

    pub(crate) fn spec(name: &str, restart: RestartType, depends_on: &[&str]) -> ProcessSpec {
        ProcessSpec {
            name: name.into(),
            args: vec![],
            restart,
            depends_on: depends_on.iter().map(|d| d.to_string()).collect(),
            rest_for_one: false,
            ready_topic: None,
            heartbeat_deadline_ms: 500,
            stop_timeout_ms: 2000,
            sim_only: false,
            record_only: false,
            fleet_only: false,
            realtime_priority: None,
            lock_memory: false,
        }
    }

    /// A mesh under test, with its clock: `at(ms)` is `ms` after its start.
    struct Mesh {
        l: Lifecycle,
        t0: Instant,
    }

    impl Mesh {
        fn new(cfg: SupervisorConfig, specs: Vec<ProcessSpec>) -> Self {
            let t0 = Instant::now();
            Self {
                l: Lifecycle::new(cfg, specs, t0),
                t0,
            }
        }

        fn at(&self, ms: u64) -> Instant {
            self.t0 + Duration::from_millis(ms)
        }

        fn on(&mut self, ms: u64, e: Event) -> Vec<Action> {
            let now = self.at(ms);
            self.l.on(now, e)
        }

        fn tick(&mut self, ms: u64, i: usize, ready: bool) -> Vec<Action> {
            self.on(ms, Event::Tick { child: i, ready })
        }

        /// Child `i` spawned at `ms` (its tick asks for it) and ready at once.
        fn up(&mut self, ms: u64, i: usize) {
            assert_eq!(
                self.tick(ms, i, false),
                [Action::Spawn(i)],
                "child {i} at {ms} ms"
            );
            self.on(
                ms,
                Event::Spawned {
                    child: i,
                    started_ns: ms,
                },
            );
            self.tick(ms, i, true);
            assert_eq!(self.child(i).state, ProcState::Running);
        }

        fn crash(&mut self, ms: u64, i: usize) -> Vec<Action> {
            self.on(ms, Event::Exited(i, Exit::Signal(libc::SIGSEGV)))
        }

        fn child(&self, i: usize) -> &Child {
            &self.l.children()[i]
        }

        /// The back-off after a death at `ms`, in ms.
        fn backoff_ms(&self, i: usize, ms: u64) -> u128 {
            (self.child(i).restart_at.unwrap() - self.at(ms)).as_millis()
        }
    }

    fn logs(actions: &[Action], level: Level) -> Vec<&str> {
        actions
            .iter()
            .filter_map(|a| match a {
                Action::Log(l, line) if *l == level => Some(line.as_str()),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn a_child_starts_once_what_it_depends_on_is_ready() {
        let mut m = Mesh::new(
            cfg(),
            vec![
                spec("sim", RestartType::Permanent, &[]),
                spec("nav200", RestartType::Permanent, &["sim", "left-out"]),
            ],
        );
        assert_eq!(m.tick(0, 0, false), [Action::Spawn(0)]);
        m.on(
            0,
            Event::Spawned {
                child: 0,
                started_ns: 0,
            },
        );
        assert_eq!(m.tick(0, 1, false), [], "started before sim is ready");
        assert_eq!(m.child(0).state, ProcState::Starting);
        let a = m.tick(10, 0, true);
        assert_eq!(logs(&a, Level::Info), ["sim ready"]);
        assert!(m.child(0).ready && !m.l.all_ready());
        // A dependency the mesh does not run (sim_only without --sim) does not block.
        assert_eq!(m.tick(10, 1, false), [Action::Spawn(1)]);
    }

    #[test]
    fn heartbeat_readiness_counts_only_a_beat_after_the_start() {
        let mut m = Mesh::new(cfg(), vec![spec("action", RestartType::Permanent, &[])]);
        assert_eq!(m.l.awaits_ready(0), None, "not started");
        m.tick(0, 0, false);
        m.on(5, Event::Beat(0)); // a predecessor's, before the start
        m.on(
            10,
            Event::Spawned {
                child: 0,
                started_ns: 77,
            },
        );
        assert_eq!(m.l.awaits_ready(0), Some((77, false)));
        m.on(20, Event::Beat(0));
        assert_eq!(m.l.awaits_ready(0), Some((77, true)));
        m.tick(20, 0, true);
        assert_eq!(m.l.awaits_ready(0), None, "running");
    }

    #[test]
    fn the_first_restart_is_immediate() {
        let mut m = Mesh::new(cfg(), vec![spec("lrf", RestartType::Permanent, &[])]);
        m.up(0, 0);
        let a = m.crash(3000, 0);
        assert_eq!(logs(&a, Level::Warn), ["lrf died: signal 11 (SIGSEGV)"]);
        assert_eq!(logs(&a, Level::Info), ["lrf: restart 1 in 0 ms"]);
        assert_eq!(m.child(0).state, ProcState::BackingOff);
        assert_eq!(m.backoff_ms(0, 3000), 0);
        assert_eq!(m.tick(3000, 0, false), [Action::Spawn(0)]);
        let h = &m.l.history()[0];
        assert_eq!(
            (h.process.as_str(), h.at_s, h.exit),
            ("lrf", 3.0, Exit::Signal(11))
        );
    }

    #[test]
    fn repeated_crashes_back_off_doubling_to_the_cap() {
        let mut m = Mesh::new(cfg(), vec![spec("lrf", RestartType::Permanent, &[])]);
        m.up(0, 0);
        let mut delays = Vec::new();
        let mut t = 0;
        for _ in 0..7 {
            t += 50;
            m.crash(t, 0);
            let d = m.backoff_ms(0, t);
            delays.push(d);
            if d > 0 {
                assert_eq!(m.tick(t + d as u64 - 1, 0, false), [], "spawned early");
            }
            t += d as u64;
            m.up(t, 0);
        }
        assert_eq!(delays, [0, 100, 200, 400, 800, 1000, 1000]);
        assert_eq!(m.child(0).restarts, 7);
    }

    #[test]
    fn the_back_off_resets_after_a_stable_run_only() {
        let mut m = Mesh::new(cfg(), vec![spec("lrf", RestartType::Permanent, &[])]);
        m.up(0, 0);
        for t in [100, 200, 400] {
            m.crash(t, 0);
            let d = m.backoff_ms(0, t) as u64;
            m.up(t + d, 0);
        }
        // Up since 600 ms: 4.9 s is not stable yet.
        m.tick(5500, 0, false);
        assert_eq!(m.child(0).consecutive, 3);
        m.crash(5500, 0);
        assert_eq!(m.backoff_ms(0, 5500), 400, "reset by a short run");
        m.up(5900, 0);
        // Beating, and up for more than stable_after_s.
        m.on(11_000, Event::Beat(0));
        m.tick(11_000, 0, false);
        assert_eq!(m.child(0).consecutive, 0);
        m.crash(11_100, 0);
        assert_eq!(
            m.backoff_ms(0, 11_100),
            0,
            "the first restart after a stable run"
        );
    }

    #[test]
    fn a_frozen_child_is_killed_once_and_restarted_with_the_cause() {
        let mut m = Mesh::new(cfg(), vec![spec("action", RestartType::Permanent, &[])]);
        m.up(0, 0);
        m.on(100, Event::Beat(0));
        assert_eq!(m.tick(600, 0, false), [], "killed within its deadline");
        let a = m.tick(601, 0, false);
        assert_eq!(
            a,
            [
                Action::Log(
                    Level::Warn,
                    "action: hung: last heartbeat 501 ms ago (deadline 500 ms); killing it".into()
                ),
                Action::Kill(0)
            ]
        );
        assert_eq!(m.tick(700, 0, false), [], "killed twice");
        let a = m.on(705, Event::Exited(0, Exit::Signal(libc::SIGKILL)));
        assert_eq!(
            logs(&a, Level::Warn),
            ["action hung: last heartbeat 501 ms ago (deadline 500 ms)"]
        );
        assert_eq!(
            m.l.history()[0].cause,
            "hung: last heartbeat 501 ms ago (deadline 500 ms)"
        );
        assert_eq!(m.tick(705, 0, false), [Action::Spawn(0)]);
        m.on(
            705,
            Event::Spawned {
                child: 0,
                started_ns: 0,
            },
        );
        assert_eq!(m.child(0).kill_cause, None);
        // Back when ready: the downtime is in the history.
        let a = m.tick(905, 0, true);
        assert_eq!(
            logs(&a, Level::Info),
            ["action is back: 0.200 s from its death to ready"]
        );
        assert_eq!(m.l.history()[0].downtime_s, Some(0.2));
        assert_eq!(m.child(0).last_downtime, Some(Duration::from_millis(200)));
    }

    #[test]
    fn ready_by_topic_before_a_beat_the_deadline_runs_from_the_start() {
        let mut m = Mesh::new(cfg(), vec![spec("nav200", RestartType::Permanent, &[])]);
        m.up(0, 0);
        assert_eq!(m.tick(500, 0, false), []);
        let a = m.tick(501, 0, false);
        assert_eq!(a.last(), Some(&Action::Kill(0)));
        assert!(logs(&a, Level::Warn)[0].contains("last heartbeat never"));
    }

    #[test]
    fn a_child_not_ready_within_the_ready_timeout_is_killed() {
        let mut m = Mesh::new(cfg(), vec![spec("camera", RestartType::Permanent, &[])]);
        m.tick(0, 0, false);
        m.on(
            0,
            Event::Spawned {
                child: 0,
                started_ns: 0,
            },
        );
        assert_eq!(m.tick(1000, 0, false), []);
        let a = m.tick(1001, 0, false);
        assert_eq!(
            logs(&a, Level::Warn),
            ["camera: not ready within 1000 ms; killing it"]
        );
        assert_eq!(a.last(), Some(&Action::Kill(0)));
    }

    #[test]
    fn unwatched_time_does_not_count_against_a_child() {
        let mut m = Mesh::new(cfg(), vec![spec("plc-bridge", RestartType::Permanent, &[])]);
        m.up(0, 0);
        m.on(100, Event::Beat(0));
        // Stopped from 200 ms to 2200 ms.
        let a = m.on(2200, Event::Unwatched(Duration::from_millis(2000)));
        assert_eq!(logs(&a, Level::Warn).len(), 1);
        assert_eq!(
            m.tick(2200, 0, false),
            [],
            "killed for time it was not watched"
        );
        assert_eq!(m.tick(2601, 0, false).last(), Some(&Action::Kill(0)));
    }

    #[test]
    fn restart_types_decide_what_comes_back() {
        let mut m = Mesh::new(
            cfg(),
            vec![
                spec("recorder", RestartType::Temporary, &[]),
                spec("camera", RestartType::Transient, &[]),
                spec("sim", RestartType::Permanent, &[]),
            ],
        );
        for i in 0..3 {
            m.up(0, i);
        }
        let a = m.on(100, Event::Exited(0, Exit::Signal(libc::SIGSEGV)));
        assert_eq!(
            logs(&a, Level::Info),
            ["recorder: Temporary, not restarted"]
        );
        m.on(100, Event::Exited(1, Exit::Code(0)));
        m.on(100, Event::Exited(2, Exit::Code(0)));
        let states: Vec<_> = (0..3).map(|i| m.child(i).state).collect();
        assert_eq!(
            states,
            [
                ProcState::Stopped,
                ProcState::Stopped,
                ProcState::BackingOff
            ]
        );
        assert_eq!(m.tick(5000, 0, false), [], "a stopped child started again");
        m.on(200, Event::Exited(1, Exit::Code(3))); // (a second process of it)
        assert_eq!(
            m.child(1).state,
            ProcState::BackingOff,
            "a transient's failure"
        );
        assert_eq!(m.l.history().len(), 4, "every death is in the history");
    }

    #[test]
    fn too_many_restarts_within_the_period_end_in_a_safe_stop() {
        let mut c = cfg();
        c.intensity = 3;
        let mut m = Mesh::new(c, vec![spec("lrf", RestartType::Permanent, &[])]);
        m.up(0, 0);
        let mut t = 0;
        for _ in 0..3 {
            t += 1000;
            m.crash(t, 0);
            t += m.backoff_ms(0, t) as u64;
            m.up(t, 0);
        }
        assert!(m.l.safe_stop().is_none());
        let a = m.crash(t + 1000, 0);
        let reason = "restart intensity exceeded: 4 restarts within 10 s, last lrf \
                      (died: signal 11 (SIGSEGV))";
        assert_eq!(m.l.safe_stop(), Some(reason));
        assert_eq!(
            logs(&a, Level::Error),
            [format!(
                "SAFE STOP: {reason}; motion stays stopped, the supervisor stays up"
            )]
        );
        assert!(logs(&a, Level::Info).is_empty(), "a restart announced");
        assert_eq!(
            m.tick(t + 60_000, 0, false),
            [],
            "restarted after the safe stop"
        );
    }

    #[test]
    fn rest_for_one_stops_the_dependents_and_their_exit_is_no_failure() {
        let mut sim = spec("sim", RestartType::Permanent, &[]);
        sim.rest_for_one = true;
        let mut m = Mesh::new(
            cfg(),
            vec![
                sim,
                spec("nav200", RestartType::Permanent, &["sim"]),
                spec("action", RestartType::Permanent, &["nav200"]),
                spec("camera", RestartType::Permanent, &[]),
            ],
        );
        for i in 0..4 {
            m.up(0, i);
        }
        let a = m.crash(1000, 0);
        let terms: Vec<_> = a.iter().filter(|a| matches!(a, Action::Term(_))).collect();
        assert_eq!(terms, [&Action::Term(1), &Action::Term(2)]);
        assert_eq!(
            logs(&a, Level::Info)[1..],
            [
                "nav200 restarts with sim (rest_for_one)",
                "action restarts with sim (rest_for_one)"
            ]
        );
        let a = m.on(1010, Event::Exited(1, Exit::Signal(libc::SIGTERM)));
        assert_eq!(a, [], "an exit asked for");
        assert_eq!(m.child(1).state, ProcState::Waiting);
        assert_eq!((m.child(1).restarts, m.l.history().len()), (0, 1));
        // Back only once sim is ready again.
        assert_eq!(m.tick(1010, 0, false), [Action::Spawn(0)]);
        m.on(
            1010,
            Event::Spawned {
                child: 0,
                started_ns: 0,
            },
        );
        assert_eq!(m.tick(1010, 1, false), []);
        m.tick(1100, 0, true);
        assert_eq!(m.tick(1100, 1, false), [Action::Spawn(1)]);
    }

    #[test]
    fn shutdown_stops_the_running_children_in_reverse_order() {
        let mut m = Mesh::new(
            cfg(),
            vec![
                spec("sim", RestartType::Permanent, &[]),
                spec("nav200", RestartType::Permanent, &["sim"]),
                spec("recorder", RestartType::Temporary, &[]),
                spec("action", RestartType::Permanent, &["nav200"]),
            ],
        );
        m.up(0, 0);
        m.up(0, 1);
        m.up(0, 3);
        let a = m.on(100, Event::Stop);
        let t = Duration::from_millis(2000);
        assert_eq!(
            a,
            [
                Action::Stop {
                    child: 3,
                    timeout: t
                },
                Action::Stop {
                    child: 1,
                    timeout: t
                },
                Action::Stop {
                    child: 0,
                    timeout: t
                },
            ]
        );
        let states: Vec<_> = (0..4).map(|i| m.child(i).state).collect();
        use ProcState::*;
        assert_eq!(states, [Stopped, Stopped, Stopping, Stopped]);
        assert!(m.l.children().iter().all(|c| !c.ready && !c.alive));
    }

    #[test]
    fn the_recorder_runs_only_with_a_recording_and_writes_to_it() {
        let mut recorder = spec("recorder", RestartType::Temporary, &[]);
        recorder.record_only = true;
        recorder.args = vec!["record".into()];
        let mut sim = spec("sim", RestartType::Permanent, &[]);
        sim.sim_only = true;
        let all = [sim, spec("nav200", RestartType::Permanent, &[]), recorder];
        let names = |s: Vec<ProcessSpec>| s.into_iter().map(|p| p.name).collect::<Vec<_>>();
        assert_eq!(names(selected(&all, false, None, false)), ["nav200"]);
        assert_eq!(names(selected(&all, true, None, false)), ["sim", "nav200"]);
        let file = Path::new("/tmp/run.mcap");
        let with = selected(&all, true, Some(file), false);
        assert_eq!(names(with.clone()), ["sim", "nav200", "recorder"]);
        assert_eq!(with[2].argv(), ["record", "-o", "/tmp/run.mcap"]);
        assert_eq!(with[1].argv(), ["run", "nav200"], "others get no -o");
    }

    #[test]
    fn the_fleet_link_runs_only_on_a_vehicle_of_a_fleet() {
        let mut link = spec("fleet-link", RestartType::Permanent, &[]);
        link.fleet_only = true;
        let all = [spec("nav200", RestartType::Permanent, &[]), link];
        let names = |s: Vec<ProcessSpec>| s.into_iter().map(|p| p.name).collect::<Vec<_>>();
        assert_eq!(names(selected(&all, true, None, false)), ["nav200"]);
        assert_eq!(
            names(selected(&all, true, None, true)),
            ["nav200", "fleet-link"]
        );
    }

    #[test]
    fn a_failed_spawn_backs_off_and_tries_again() {
        let mut m = Mesh::new(cfg(), vec![spec("lrf", RestartType::Permanent, &[])]);
        m.up(0, 0);
        m.crash(100, 0);
        m.crash(200, 0); // (the restart's own crash: consecutive 2)
        assert_eq!(m.tick(400, 0, false), [Action::Spawn(0)]);
        m.on(400, Event::SpawnFailed(0));
        assert_eq!(m.child(0).state, ProcState::BackingOff);
        assert_eq!(m.backoff_ms(0, 400), 200);
        assert_eq!(m.tick(599, 0, false), []);
        assert_eq!(m.tick(600, 0, false), [Action::Spawn(0)]);
    }
}
