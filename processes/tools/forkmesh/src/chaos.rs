//! `forkmesh chaos`: missions run while seeded random faults hit the
//! vehicle: SIGKILL and SIGSTOP of its processes, the supervisor frozen
//! while a child dies, a device's serial line silent or garbled (the
//! simulator's `sim.faults`, on the pseudo-terminal the driver reads).
//!
//! Each run is a `forkmesh up --sim --mission` of its own (its own iceoryx2
//! domain and devices folder; its terminal in `run-N.log` and its processes'
//! logs in `run-N-logs/` of the output folder). The campaign
//! watches the run's topics as an outside observer and reports, per fault,
//! the FSM state it hit, the time until the process was back (the
//! supervisor's report of a new, ready pid; a stopped one that came back
//! itself: its next heartbeat), and whether the truck slowed or stopped;
//! per run, the mission's own summary (completed, collisions, pallet error)
//! beside two figures of its own:
//!
//! - metres driven on a stale command: the truck moving while the PLC holds
//!   a drive set-point and the newest motor command is older than the
//!   bridge's command deadline plus the PLC's watchdog, the longest the
//!   design lets a command act (the bridge zeroes past its deadline; a dead
//!   bridge's last write is dropped by the PLC's watchdog). Must be 0;
//! - the largest gap between two set-point writes of the bridge.
//!
//! JSON and a table; the exit code is non-zero when a run fails or any
//! stale metre is seen.

pub mod schedule;

use anyhow::{Context, Result, bail};
use schedule::{FaultKind, Plan, Planned};
use serde::Serialize;
use shared::ipc::{Domain, Mesh};
use shared::msg::{SeqState, SupervisorStatus};
use shared::topics;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug, Clone)]
pub struct ChaosArgs {
    /// The mission to run (config/missions/*.toml).
    #[arg(long, default_value = "config/missions/paper.toml")]
    pub mission: PathBuf,
    /// How many runs of it.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub runs: u32,
    /// Faults per run.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(0..=1000))]
    pub faults: u32,
    /// The campaign's seed: the same seed, the same faults at the same moments.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Which faults (default all).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub kinds: Vec<FaultKind>,
    /// The first fault this long after the mesh is ready, s.
    #[arg(long, default_value_t = 5.0, value_parser = crate::args::seconds)]
    pub start_s: f64,
    /// Faults spread over this long after the first slot's start, s (keep
    /// it inside the mission's duration: faults after its end are skipped).
    #[arg(long, default_value_t = 90.0, value_parser = crate::args::seconds)]
    pub window_s: f64,
    /// Print the schedule (JSON) and exit, running nothing.
    #[arg(long)]
    pub schedule_only: bool,
    /// Give up on a run after this long, s.
    #[arg(long, default_value_t = 900.0, value_parser = crate::args::seconds)]
    pub timeout_s: f64,
    /// Where the runs' summaries, logs and the campaign's JSON go (default
    /// target/forkmesh/chaos/<mission file's stem>).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// What became of one planned fault.
#[derive(Debug, Clone, Serialize)]
pub struct Outcome {
    #[serde(flatten)]
    pub planned: Planned,
    /// Carried out (false: the run ended first, or the target was not running).
    pub done: bool,
    /// When it was carried out, s after the mesh was first ready.
    pub done_at_s: Option<f64>,
    /// The sequencer's state at that moment.
    pub fsm: String,
    /// The pid hit (signal faults).
    pub pid: u32,
    /// Fault start -> the process back (a new ready pid, or beating again),
    /// ms; None for line faults and when it was not back within 15 s.
    pub recovery_ms: Option<f64>,
    /// The truck's speed at the fault, and the lowest until 1 s after the
    /// process was back (line faults: after the line came back).
    pub v_at_fault_mps: f64,
    pub v_min_mps: f64,
    /// It was moving (> 0.05 m/s) and lost more than 0.05 m/s, or stopped
    /// (< 0.01 m/s). The mission's own stops in that time count too.
    pub slowed: bool,
    pub stopped: bool,
    pub note: String,
}

/// One run of the mission under faults.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    pub run: u32,
    pub domain: String,
    pub completed: bool,
    pub exit_code: Option<i32>,
    pub mission_time_s: Option<f64>,
    pub collisions: u32,
    pub pallet_error_m: Option<f64>,
    /// See the module docs.
    pub stale_m: f64,
    pub stale_threshold_ms: u64,
    pub max_setpoint_gap_ms: f64,
    pub faults: Vec<Outcome>,
    pub summary: PathBuf,
    pub log: PathBuf,
}

#[derive(Debug, Clone, Serialize)]
pub struct Campaign {
    pub mission: String,
    pub seed: u64,
    pub runs: Vec<RunReport>,
    pub faults_planned: usize,
    pub faults_done: usize,
    pub completed: usize,
    pub collisions: u32,
    pub stale_m: f64,
}

impl Campaign {
    fn of(mission: String, seed: u64, runs: Vec<RunReport>) -> Self {
        Self {
            mission,
            seed,
            faults_planned: runs.iter().map(|r| r.faults.len()).sum(),
            faults_done: runs
                .iter()
                .map(|r| r.faults.iter().filter(|f| f.done).count())
                .sum(),
            completed: runs.iter().filter(|r| r.completed).count(),
            collisions: runs.iter().map(|r| r.collisions).sum(),
            stale_m: runs.iter().map(|r| r.stale_m).sum(),
            runs,
        }
    }

    pub fn failed(&self) -> bool {
        self.completed < self.runs.len() || self.stale_m > 0.0
    }
}

/// The campaign as a table: totals, then per kind and process the
/// recovery p50/max and how often the truck slowed or stopped.
pub fn table(c: &Campaign) -> String {
    use std::collections::BTreeMap;
    let mut s = format!(
        "chaos `{}` (seed {}): {}/{} runs completed, {} collisions, {:.3} m on a stale command, {}/{} faults carried out\n",
        c.mission,
        c.seed,
        c.completed,
        c.runs.len(),
        c.collisions,
        c.stale_m,
        c.faults_done,
        c.faults_planned
    );
    for r in &c.runs {
        s += &format!(
            "  run {}: {}, {} s, {} collisions, pallet {}, stale {:.3} m, largest set-point gap {:.0} ms\n",
            r.run,
            if r.completed { "completed" } else { "FAILED" },
            r.mission_time_s.map_or("-".into(), |t| format!("{t:.1}")),
            r.collisions,
            r.pallet_error_m
                .map_or("-".into(), |e| format!("{:.1} mm", e * 1e3)),
            r.stale_m,
            r.max_setpoint_gap_ms
        );
    }
    let mut groups: BTreeMap<(String, String), Vec<&Outcome>> = BTreeMap::new();
    for f in c.runs.iter().flat_map(|r| &r.faults).filter(|f| f.done) {
        groups
            .entry((f.planned.kind.label().to_string(), f.planned.target.clone()))
            .or_default()
            .push(f);
    }
    s += &format!(
        "  {:<13} {:<13} {:>6} {:>14} {:>14} {:>7} {:>8}\n",
        "fault", "target", "count", "back p50, ms", "back max, ms", "slowed", "stopped"
    );
    for ((kind, target), v) in &groups {
        let mut back: Vec<f64> = v.iter().filter_map(|f| f.recovery_ms).collect();
        back.sort_by(f64::total_cmp);
        let cell = |x: Option<&f64>| x.map_or("-".to_string(), |x| format!("{x:.0}"));
        s += &format!(
            "  {kind:<13} {target:<13} {:>6} {:>14} {:>14} {:>7} {:>8}\n",
            v.len(),
            cell(back.get(back.len() / 2)),
            cell(back.last()),
            v.iter().filter(|f| f.slowed).count(),
            v.iter().filter(|f| f.stopped).count()
        );
    }
    s
}

/// The simulator's clock is ahead of the mesh's first ready by about this
/// much: line faults are planned in simulated time with it, and reported at
/// the moment the run saw them start.
const SIM_AHEAD_S: f64 = 2.0;

pub fn run(args: ChaosArgs) -> Result<()> {
    shared::logging::init("chaos");
    let mission = shared::config::Mission::load(&args.mission)?;
    let plans: Vec<Vec<Planned>> = (1..=args.runs)
        .map(|run| {
            schedule::schedule(Plan {
                seed: args.seed,
                run,
                faults: args.faults,
                kinds: &args.kinds,
                start_s: args.start_s,
                window_s: args.window_s,
            })
        })
        .collect();
    if args.schedule_only {
        println!("{}", serde_json::to_string_pretty(&plans)?);
        return Ok(());
    }
    let out = crate::mission::bench::out_dir(
        &args.mission,
        args.out.as_deref(),
        "target/forkmesh/chaos",
    )?;
    let mut reports = Vec::new();
    for (k, plan) in (1..=args.runs).zip(plans) {
        eprintln!(
            "chaos `{}`: run {k}/{}, {} faults",
            mission.name,
            args.runs,
            plan.len()
        );
        reports.push(run_one(&args, &out, k, plan)?);
    }
    let campaign = Campaign::of(mission.name.clone(), args.seed, reports);
    let json = out.join("chaos.json");
    std::fs::write(&json, serde_json::to_string_pretty(&campaign)?)
        .with_context(|| format!("write {}", json.display()))?;
    print!("{}", table(&campaign));
    println!("  json {}", json.display());
    if campaign.failed() {
        bail!(
            "{} of {} runs failed, {:.3} m driven on a stale command",
            campaign.runs.len() - campaign.completed,
            campaign.runs.len(),
            campaign.stale_m
        );
    }
    Ok(())
}

fn signal(pid: u32, sig: i32) {
    if pid == 0 || pid == std::process::id() {
        return;
    }
    // SAFETY: kill(2) on a pid the run's supervisor reported (or its own).
    unsafe {
        libc::kill(pid as i32, sig);
    }
}

/// The run's `up` child: stopped on drop (and anything the campaign
/// stopped is continued first), its domain's files removed.
struct Run {
    up: Child,
    domain: Domain,
    devices: PathBuf,
    stopped: Vec<u32>,
}

impl Drop for Run {
    fn drop(&mut self) {
        for &pid in &self.stopped {
            signal(pid, libc::SIGCONT);
        }
        if self.up.try_wait().ok().flatten().is_none() {
            signal(self.up.id(), libc::SIGTERM);
            let until = Instant::now() + Duration::from_secs(20);
            while Instant::now() < until && self.up.try_wait().ok().flatten().is_none() {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = self.up.kill();
        }
        let _ = self.up.wait();
        shared::lock::remove_domain(&self.domain);
        let _ = std::fs::remove_dir_all(&self.devices);
    }
}

/// A fault being carried out.
struct Active {
    index: usize,
    started: Instant,
    pid: u32,
    supervisor: u32,
    /// SIGCONT (stop, freeze) is due at this time.
    resume_at: Option<Instant>,
    /// The process was seen back (or the line came back) at this time.
    back_at: Option<Instant>,
}

fn row_pid(s: &SupervisorStatus, name: &str) -> Option<(u32, bool, u32)> {
    s.rows()
        .iter()
        .find(|r| r.name() == name)
        .map(|r| (r.pid, r.ready, r.heartbeat_age_ms))
}

fn run_one(
    args: &ChaosArgs,
    out: &std::path::Path,
    k: u32,
    plan: Vec<Planned>,
) -> Result<RunReport> {
    let cfg = shared::config::VehicleConfig::load_default()?;
    let stale_threshold_ms = cfg.bridge.command_deadline_ms + cfg.plc.watchdog_ms;
    let prefix = format!("fm_c{}r{k}_", std::process::id());
    let domain = Domain {
        prefix: prefix.clone(),
    };
    let devices = std::env::temp_dir().join(format!("{prefix}devices"));
    let mut set = crate::mission::bench::run_overrides(&devices);
    if let Some(faults) = schedule::sim_faults(&plan, SIM_AHEAD_S) {
        set.push(faults);
    }
    let summary = out.join(format!("run-{k}.json"));
    let log = out.join(format!("run-{k}.log"));
    let _ = std::fs::remove_file(&summary);
    let log_file =
        std::fs::File::create(&log).with_context(|| format!("create {}", log.display()))?;
    let exe = std::env::current_exe().context("the forkmesh binary")?;
    let up = Command::new(&exe)
        .args(["up", "--sim", "--mission"])
        .arg(&args.mission)
        .arg("--summary")
        .arg(&summary)
        .arg("--svg")
        .arg(out.join(format!("run-{k}.svg")))
        .arg("--timeout-s")
        .arg(args.timeout_s.to_string())
        .env(shared::ipc::PREFIX_ENV, &prefix)
        .env(shared::config::SET_ENV, set.join(";"))
        // Each run's processes log into a folder of its own.
        .env(
            shared::logging::LOG_DIR_ENV,
            out.join(format!("run-{k}-logs")),
        )
        .stdin(Stdio::null())
        .stdout(log_file.try_clone()?)
        .stderr(log_file)
        .spawn()
        .context("start `forkmesh up`")?;
    let mut run = Run {
        up,
        domain: domain.clone(),
        devices,
        stopped: Vec::new(),
    };
    let obs = Mesh::open("chaos", &domain)?;
    let sup = obs.subscriber(topics::SUPERVISOR_STATUS)?;
    let truth = obs.subscriber(topics::SIM_TRUTH)?;
    let fsm = obs.subscriber(topics::SEQUENCER_STATE)?;
    let commands = obs.subscriber(topics::MOTOR_COMMAND)?;
    let vehicle = obs.subscriber(topics::VEHICLE)?;

    let mut status: Option<SupervisorStatus> = None;
    let ready_by = Instant::now() + Duration::from_secs(120);
    let ready_at = loop {
        if let Some(s) = sup.latest()? {
            status = Some(s);
        }
        if status
            .as_ref()
            .is_some_and(|s| s.count > 0 && s.rows().iter().all(|r| r.ready))
        {
            break Instant::now();
        }
        if run.up.try_wait()?.is_some() {
            bail!(
                "run {k}: `forkmesh up` ended before its mesh was ready; see {}",
                log.display()
            );
        }
        if Instant::now() > ready_by {
            bail!(
                "run {k}: the mesh was not ready within 120 s; see {}",
                log.display()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut outcomes: Vec<Outcome> = plan
        .iter()
        .map(|p| Outcome {
            planned: p.clone(),
            done: false,
            done_at_s: None,
            fsm: String::new(),
            pid: 0,
            recovery_ms: None,
            v_at_fault_mps: 0.0,
            v_min_mps: 0.0,
            slowed: false,
            stopped: false,
            note: String::new(),
        })
        .collect();
    let (mut next, mut active): (usize, Option<Active>) = (0, None);
    let (mut state, mut v, mut last_cmd_ns, mut sim_offset) = (SeqState::Idle, 0.0f64, 0u64, None);
    let (mut last_truth_ns, mut stale_m) = (0u64, 0.0f64);
    let (mut last_written, mut max_gap_ns) = (0u64, 0u64);
    let mut last_progress = Instant::now();
    let exit = loop {
        if let Some(s) = sup.latest()? {
            status = Some(s);
        }
        if let Some(s) = fsm.latest()? {
            // A state byte that names nothing (never from a checked
            // port) keeps the last known state.
            state = SeqState::try_from(s.state).unwrap_or(state);
        }
        if let Some(c) = commands.latest()? {
            last_cmd_ns = last_cmd_ns.max(c.stamp_ns);
        }
        if let Some(vs) = vehicle.latest()?
            && vs.command_written_ns != last_written
        {
            if last_written != 0 {
                max_gap_ns = max_gap_ns.max(vs.command_written_ns.saturating_sub(last_written));
            }
            last_written = vs.command_written_ns;
        }
        for t in truth.drain()? {
            sim_offset.get_or_insert(t.sim_time_s - ready_at.elapsed().as_secs_f64());
            if last_truth_ns != 0 {
                let dt = t.stamp_ns.saturating_sub(last_truth_ns) as f64 / 1e9;
                let age_ms = t.stamp_ns.saturating_sub(last_cmd_ns) / 1_000_000;
                if t.plc_setpoint_v_mps.abs() > 1e-3 && age_ms > stale_threshold_ms {
                    stale_m += t.v_mps.abs() * dt.min(0.1);
                }
            }
            last_truth_ns = t.stamp_ns;
            v = t.v_mps;
        }
        let now_s = ready_at.elapsed().as_secs_f64();
        // The active fault: its resume, its recovery, its speed watch.
        if let Some(a) = &mut active {
            let o = &mut outcomes[a.index];
            o.v_min_mps = o.v_min_mps.min(v.abs());
            if let Some(at) = a.resume_at
                && Instant::now() >= at
            {
                let pid = if o.planned.kind == FaultKind::Freeze {
                    a.supervisor
                } else {
                    a.pid
                };
                signal(pid, libc::SIGCONT);
                run.stopped.retain(|&p| p != pid);
                a.resume_at = None;
            }
            if a.back_at.is_none() && a.resume_at.is_none() {
                let back = if o.planned.kind.is_line() {
                    true
                } else {
                    status
                        .as_ref()
                        .and_then(|s| row_pid(s, &o.planned.target))
                        .is_some_and(|(pid, ready, age)| {
                            ready
                                && (pid != a.pid
                                    || (o.planned.kind == FaultKind::Stop && age < 300))
                        })
                };
                if back {
                    a.back_at = Some(Instant::now());
                    if !o.planned.kind.is_line() {
                        o.recovery_ms = Some(a.started.elapsed().as_secs_f64() * 1e3);
                    }
                }
            }
            let settled = a
                .back_at
                .is_some_and(|b| b.elapsed() >= Duration::from_secs(1));
            if settled || a.started.elapsed() > Duration::from_secs(15) {
                if a.back_at.is_none() {
                    o.note = "not back within 15 s".into();
                }
                o.slowed = o.v_at_fault_mps > 0.05 && o.v_at_fault_mps - o.v_min_mps > 0.05;
                o.stopped = o.v_at_fault_mps > 0.05 && o.v_min_mps < 0.01;
                active = None;
            }
        }
        // The next fault, when it is due and nothing else is going on.
        if active.is_none() && next < outcomes.len() {
            let o = &mut outcomes[next];
            let due = if o.planned.kind.is_line() {
                // Planned in simulated time: due when the simulator's clock says.
                o.planned.at_s + SIM_AHEAD_S - sim_offset.unwrap_or(SIM_AHEAD_S)
            } else {
                o.planned.at_s
            };
            if now_s >= due {
                let s = status.unwrap_or_default();
                let (pid, ..) = row_pid(&s, &o.planned.target).unwrap_or((0, false, 0));
                o.fsm = state.label().to_string();
                o.v_at_fault_mps = v.abs();
                o.v_min_mps = v.abs();
                o.done_at_s = Some(now_s);
                let mut a = Active {
                    index: next,
                    started: Instant::now(),
                    pid,
                    supervisor: s.supervisor_pid,
                    resume_at: None,
                    back_at: None,
                };
                let for_d = Duration::from_secs_f64(o.planned.for_s);
                match o.planned.kind {
                    _ if !o.planned.kind.is_line() && pid == 0 => {
                        o.note = "not running at the time".into();
                    }
                    FaultKind::Kill => signal(pid, libc::SIGKILL),
                    FaultKind::Stop => {
                        signal(pid, libc::SIGSTOP);
                        run.stopped.push(pid);
                        a.resume_at = Some(a.started + for_d);
                    }
                    FaultKind::Freeze => {
                        signal(a.supervisor, libc::SIGSTOP);
                        run.stopped.push(a.supervisor);
                        signal(pid, libc::SIGKILL);
                        a.resume_at = Some(a.started + for_d);
                    }
                    FaultKind::LineSilent | FaultKind::LineCorrupt => {
                        a.resume_at = Some(a.started + for_d);
                    }
                }
                o.done = o.note.is_empty();
                o.pid = pid;
                if o.done {
                    tracing::debug!("chaos: {:?} at {now_s:.1} s", o.planned);
                    active = Some(a);
                }
                next += 1;
            }
        }
        if let Some(code) = run.up.try_wait()? {
            break code;
        }
        if last_progress.elapsed() >= Duration::from_secs(10) {
            last_progress = Instant::now();
            eprintln!(
                "chaos run {k}: {now_s:.0} s, {next}/{} faults, {}, {stale_m:.3} m stale",
                outcomes.len(),
                state.label()
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    drop((sup, truth, fsm, commands, vehicle));
    drop(obs);
    drop(run);
    for o in outcomes.iter_mut().filter(|o| !o.done && o.note.is_empty()) {
        o.note = "the run ended first".into();
    }
    let figures = std::fs::read_to_string(&summary)
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .map(|v| crate::mission::bench::RunFigures::from_json(&v))
        .unwrap_or_default();
    Ok(RunReport {
        run: k,
        domain: prefix,
        completed: figures.completed && exit.success(),
        exit_code: exit.code(),
        mission_time_s: figures.mission_time_s,
        collisions: figures.collisions,
        pallet_error_m: figures.pallet_error_m,
        stale_m,
        stale_threshold_ms,
        max_setpoint_gap_ms: max_gap_ns as f64 / 1e6,
        faults: outcomes,
        summary,
        log,
    })
}
