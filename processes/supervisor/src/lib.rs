//! The supervisor: `forkmesh up`. Starts the processes of config/mesh.toml in
//! dependency order, each once what it depends on is ready; reaps every child
//! (it is their parent and waits on their pidfds, so a death wakes it at once); detects a hang by
//! a missed heartbeat and kills it; cleans the dead node's iceoryx2 resources;
//! restarts per policy with back-off and keeps a death history. Publishes
//! supervisor/status; when restarts are exhausted it declares a safe stop (the
//! PLC bridge then holds zero motion) and stays up saying why.
//!
//! What it decides is the pure core in [`lifecycle`], fed the events this
//! shell sees and returning what to do; the shell does the system calls.
//!
//! Children die with the supervisor: each sets PR_SET_PDEATHSIG from its main
//! thread and then checks that its parent is still the pid that spawned it,
//! which closes the race of a supervisor killed between fork and prctl.
//!
//! One supervisor per domain ([`Launch`]). Time the supervisor itself did
//! not run (SIGSTOP, Ctrl-Z, a starved core) does not count against its
//! children's heartbeat and ready deadlines: it did not watch them then,
//! and a child suspended with it would be killed as hung at the resume.

mod child;
pub mod launch;
pub mod lifecycle;
pub mod notify;
pub mod policy;
mod probe;
mod reap;
pub mod status;

pub use child::{PARENT_ENV, die_with_parent};
use child::{check_realtime, signal, spawn};
pub use launch::Launch;
use probe::Probe;

use anyhow::{Context, Result};
use lifecycle::{Action, Event, Level, Lifecycle};
use policy::Exit;
use shared::clock::now_ns;
use shared::config::MeshConfig;
use shared::ipc::{Domain, Mesh};
use shared::msg::{MAX_PROCESSES, SupervisorStatus};
use shared::topics;
use std::os::fd::AsRawFd;
use std::path::PathBuf;
use std::process::Child;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

pub struct Options {
    pub sim: bool,
    pub mesh_file: Option<PathBuf>,
    /// Write the death history here (JSON) when the supervisor stops.
    pub history_file: Option<PathBuf>,
    /// Stop when this is set, as on SIGTERM (a mission runner in the same
    /// process). The supervisor sets it in turn when it sees the signal:
    /// iceoryx2 hands a signal to the first node that asks, so another
    /// thread's node would never see it.
    pub stop: Option<Arc<AtomicBool>>,
    /// The domain, taken before anything was touched ([`Launch::claim`]).
    pub launch: Launch,
    /// Record the mesh into this MCAP file: the `record_only` processes of
    /// the mesh file (the recorder) are started, with `-o FILE`.
    pub record: Option<PathBuf>,
    /// A vehicle of a fleet: the `fleet_only` processes (the fleet link) too.
    pub fleet: bool,
}

/// A tick of the supervisor later than this means it was not running (or
/// not scheduled): the gap is taken off its children's deadlines. Shorter
/// than the shortest heartbeat deadline of config/mesh.toml (500 ms).
const STALL: Duration = Duration::from_millis(250);

/// One death, for the history.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Death {
    pub process: String,
    /// Seconds since the supervisor started.
    pub at_s: f64,
    pub exit: Exit,
    pub cause: String,
    /// From the death to ready again; None if it never came back.
    pub downtime_s: Option<f64>,
}

/// The shell's side of a child: its process and what watches it. Its
/// lifecycle state is the core's ([`lifecycle::Child`], same index).
struct Managed {
    child: Option<Child>,
    /// The child's pidfd, readable once it exited ([`reap`]).
    pidfd: Option<std::os::fd::OwnedFd>,
    probe: Probe,
    heartbeat: shared::ipc::EventListener,
    /// Its real-time scheduling was refused, and that was said.
    rt_warned: bool,
}

pub struct Supervisor {
    cfg: MeshConfig,
    domain: Domain,
    mesh: Mesh,
    children: Vec<Managed>,
    /// Every decision: see [`lifecycle`].
    core: Lifecycle,
    seq: u64,
    stop: Option<Arc<AtomicBool>>,
}

impl Supervisor {
    pub fn new(opts: &Options, domain: &Domain) -> Result<Self> {
        let cfg = match &opts.mesh_file {
            Some(f) => MeshConfig::load(f)?,
            None => MeshConfig::load_default()?,
        };
        let mesh = Mesh::open("supervisor", domain)?;
        // What a killed predecessor left behind goes first.
        let (cleaned, _) = mesh.cleanup_dead_nodes();
        if cleaned > 0 {
            tracing::info!("cleaned {cleaned} dead nodes of domain {}", domain.prefix);
        }
        let specs =
            lifecycle::selected(&cfg.processes, opts.sim, opts.record.as_deref(), opts.fleet);
        anyhow::ensure!(
            specs.len() <= MAX_PROCESSES,
            "more than {MAX_PROCESSES} processes"
        );
        let mut children = Vec::new();
        for spec in &specs {
            children.push(Managed {
                probe: Probe::open(&mesh, spec.ready_topic.as_deref())?,
                heartbeat: mesh.heartbeat_listener(&spec.name)?,
                child: None,
                pidfd: None,
                rt_warned: false,
            });
        }
        Ok(Self {
            core: Lifecycle::new(cfg.supervisor.clone(), specs, Instant::now()),
            cfg,
            domain: domain.clone(),
            mesh,
            children,
            seq: 0,
            stop: opts.stop.clone(),
        })
    }

    /// Set from outside (see [`Options::stop`]).
    fn stop_requested(&self) -> bool {
        self.stop.as_ref().is_some_and(|s| s.load(Ordering::SeqCst))
    }

    /// Run until SIGINT / SIGTERM (or [`Options::stop`]), then stop every
    /// child in reverse order.
    pub fn run(&mut self) -> Result<()> {
        let status = self.mesh.publisher(topics::SUPERVISOR_STATUS)?;
        let tick = Duration::from_millis(10);
        let mut last_status = Instant::now() - Duration::from_secs(1);
        tracing::info!(
            "supervising {} in domain {}",
            self.core
                .children()
                .iter()
                .map(|c| c.spec.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            self.domain.prefix
        );
        if let Some(prio) = self.cfg.supervisor.realtime_priority {
            match shared::rt::set_fifo(prio, true) {
                Ok(()) => tracing::info!("supervisor: scheduled SCHED_FIFO {prio}"),
                Err(e) => tracing::warn!(
                    "supervisor: SCHED_FIFO {prio} not permitted ({e}): it runs at normal priority"
                ),
            }
        }
        let mut systemd = notify::Notifier::from_env();
        if systemd.active() {
            tracing::info!("notifying systemd (READY=1 once the mesh is ready, WATCHDOG=1)");
        }
        let mut last_tick = Instant::now();
        while !self.stop_requested() {
            // A child's death ends the wait at once; so does a signal, and
            // the first beat or sample of a child that is starting (its
            // readiness is seen when it comes, not at the next tick).
            let deaths = self
                .children
                .iter()
                .filter_map(|c| c.pidfd.as_ref().map(|f| f.as_raw_fd()));
            let starting = self.children.iter().enumerate().filter_map(|(i, c)| {
                self.core.awaits_ready(i)?;
                Some(shared::ipc::listener_fd(
                    c.probe.listener().unwrap_or(&c.heartbeat),
                ))
            });
            reap::wait_any(deaths.chain(starting), tick);
            if !self.mesh.running() {
                if let Some(stop) = &self.stop {
                    stop.store(true, Ordering::SeqCst);
                }
                break;
            }
            let gap = last_tick.elapsed();
            last_tick = Instant::now();
            if gap > STALL {
                // Time not watched does not count against a child.
                let actions = self.core.on(Instant::now(), Event::Unwatched(gap - tick));
                self.act(actions);
            }
            for i in 0..self.children.len() {
                self.tend(i);
            }
            if last_status.elapsed() >= Duration::from_millis(100) {
                last_status = Instant::now();
                status.publish(self.status())?;
            }
            // A safe stop is settled too: the supervisor stays up and says
            // why (STATUS=), rather than be restarted by systemd's start
            // timeout.
            if systemd.active() {
                systemd.tick(
                    self.core.all_ready() || self.core.safe_stop().is_some(),
                    &self.summary(),
                );
            }
        }
        systemd.stopping();
        tracing::info!("stopping the mesh");
        self.stop_all();
        status.publish(self.status())?;
        Ok(())
    }

    /// One line for `systemctl status`.
    fn summary(&self) -> String {
        status::summary(&self.core)
    }

    /// One tick for child `i`: its beat, its exit, then the core's
    /// decision with the probe's answer.
    fn tend(&mut self, i: usize) {
        let now = Instant::now();
        let mut beat = false;
        let _ = self.children[i].heartbeat.try_wait(|_| beat = true);
        if beat {
            self.core.on(now, Event::Beat(i));
        }
        let m = &mut self.children[i];
        let exited = m.child.as_mut().and_then(|c| c.try_wait().ok().flatten());
        if let Some(status) = exited {
            m.child = None;
            m.pidfd = None;
            let actions = self
                .core
                .on(now, Event::Exited(i, Exit::from_status(status)));
            self.act(actions);
            // On to the tick at once: a restart without back-off (the first
            // after a stable run) is spawned now, not at the next tick.
        }
        let m = &mut self.children[i];
        let ready = self
            .core
            .awaits_ready(i)
            .is_some_and(|(since_ns, beat_seen)| m.probe.ready(since_ns, beat_seen));
        let actions = self.core.on(now, Event::Tick { child: i, ready });
        self.act(actions);
    }

    /// Carry out the core's decisions.
    fn act(&mut self, actions: Vec<Action>) {
        for action in actions {
            match action {
                Action::Spawn(i) => self.start_child(i),
                Action::Kill(i) => self.signal(i, libc::SIGKILL),
                Action::Term(i) => self.signal(i, libc::SIGTERM),
                Action::Stop { child, timeout } => self.stop_child(child, timeout),
                Action::Log(Level::Info, line) => tracing::info!("{line}"),
                Action::Log(Level::Warn, line) => tracing::warn!("{line}"),
                Action::Log(Level::Error, line) => tracing::error!("{line}"),
            }
        }
    }

    fn signal(&self, i: usize, sig: i32) {
        if let Some(child) = &self.children[i].child {
            signal(child, sig);
        }
    }

    fn start_child(&mut self, i: usize) {
        let spec = &self.core.children()[i].spec;
        let started_ns = now_ns();
        let event = match spawn(spec, &self.domain) {
            Ok(child) => {
                tracing::info!("{} started (pid {})", spec.name, child.id());
                let m = &mut self.children[i];
                m.pidfd = reap::pidfd(child.id());
                check_realtime(spec, child.id(), &mut m.rt_warned);
                m.child = Some(child);
                Event::Spawned {
                    child: i,
                    started_ns,
                }
            }
            Err(e) => {
                tracing::error!("{e:#}");
                Event::SpawnFailed(i)
            }
        };
        let actions = self.core.on(Instant::now(), event);
        self.act(actions);
        // A dead predecessor's ports must not linger in the services it
        // used: removed while the successor execs and loads its
        // configuration, not before it is started (iceoryx2 keeps a
        // service's port list consistent under concurrent change).
        self.mesh.cleanup_dead_nodes();
    }

    /// SIGTERM in reverse start order, SIGKILL after each stop timeout.
    fn stop_all(&mut self) {
        let actions = self.core.on(Instant::now(), Event::Stop);
        self.act(actions);
    }

    /// SIGTERM, then SIGKILL once `timeout` has passed; reaped either way.
    fn stop_child(&mut self, i: usize, timeout: Duration) {
        let Some(child) = self.children[i].child.take() else {
            return;
        };
        self.children[i].pidfd = None;
        child::stop(child, timeout, &self.core.children()[i].spec.name);
    }

    fn status(&mut self) -> SupervisorStatus {
        self.seq += 1;
        let pids: Vec<Option<u32>> = self
            .children
            .iter()
            .map(|m| m.child.as_ref().map(Child::id))
            .collect();
        status::status(&self.core, &pids, self.seq, now_ns(), Instant::now())
    }
}

/// `forkmesh up`: supervise until SIGINT / SIGTERM, then clean the domain.
pub fn up(opts: Options, domain: &Domain) -> Result<()> {
    supervise(opts, domain).map(drop)
}

/// [`up`], returning the death history (for a mission's summary).
pub fn supervise(opts: Options, domain: &Domain) -> Result<Vec<Death>> {
    // Checkpoints are for a restart within this run: none from an earlier one.
    let state_dir = shared::config::VehicleConfig::load_default()
        .map(|c| c.mission.state_dir)
        .ok();
    if let Some(d) = &state_dir {
        shared::checkpoint::clear(d, domain);
    }
    let mut sup = Supervisor::new(&opts, domain)?;
    let result = sup.run();
    if let Some(d) = &state_dir {
        shared::checkpoint::clear(d, domain);
    }
    // Every port of ours goes before the domain's files do.
    let history = sup.core.take_history();
    drop(sup);
    let left = shared::ipc::clean_domain(domain);
    if left > 0 {
        tracing::info!("removed {left} stale files of domain {}", domain.prefix);
    }
    if !history.is_empty() {
        tracing::info!("death history:");
        for d in &history {
            tracing::info!(
                "  {:8.2} s  {:12} {}  down {}",
                d.at_s,
                d.process,
                d.cause,
                d.downtime_s.map_or("-".into(), |s| format!("{s:.3} s"))
            );
        }
    }
    if let Some(file) = &opts.history_file {
        std::fs::write(file, serde_json::to_string_pretty(&history)?)
            .with_context(|| format!("write {}", file.display()))?;
    }
    result.map(|()| history)
}
