//! Layer: tools. `forkmesh latency`: the one-way latency of forkmesh's real
//! payloads (pose, 682-point scan, 300 KB frame) between two processes, over
//! iceoryx2 (busy poll, WaitSet wake-up, and through forkmesh's own
//! `shared::ipc` ports) and over the alternatives a user would pick (Unix
//! socket, TCP loopback, both with postcard), with and without a CPU load.
//! Opens its own services in a domain of its own (`fm_lat<pid>_<n>_`), removed
//! at the end; reads and writes no mesh topic.

pub mod iox;
pub mod mesh;
pub mod payload;
pub mod peer;
pub mod protective;
pub mod report;
pub mod sock;

pub use payload::PayloadKind;
pub use peer::{ChildGuard, PEER_SUBCOMMAND, Peer, Transport, peer_main};
pub use report::{CaseResult, Figures, Group, Machine, Report};

use anyhow::{Context, Result, bail};
use payload::Payload;
use shared::ipc::{Domain, clean_domain, remove_domain_files};
use shared::msg::{Frame, Pose, Scan};
use shared::stats::{Latency, human};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// `forkmesh latency`.
#[derive(Debug, Clone, clap::Args)]
pub struct LatencyArgs {
    /// A short run: one round, 20 000 samples per case (5 000 frames), each case
    /// capped at 1.5 s: under a minute. The default is three rounds of 100 000
    /// (15 000 frames), capped at 5 s per case and round: a few minutes.
    #[arg(long)]
    pub quick: bool,
    /// Also write every figure, the settings and the machine facts to FILE (JSON).
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Which cases: transport (the tool adds no load), load (the same with
    /// CPU-bound processes started by the tool).
    #[arg(long, value_delimiter = ',', default_values = ["transport", "load"])]
    pub cases: Vec<Group>,
    /// Samples per case (all rounds together), instead of the mode's defaults.
    #[arg(long, value_name = "N")]
    pub samples: Option<u64>,
    /// Warm-up round trips per case and round, discarded.
    #[arg(long, value_name = "N")]
    pub warmup: Option<u64>,
    /// Rounds: each round measures every case once, with fresh processes
    /// (default 1 with --quick, else 3); the histograms are merged.
    #[arg(long, value_name = "N")]
    pub rounds: Option<u32>,
    /// Stop sampling a case after this many seconds per round.
    #[arg(long, value_name = "S")]
    pub max_seconds: Option<f64>,
    /// CPU-bound processes started for the load cases.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub burners: u32,
    /// Skip the mesh cases (recovery under the supervisor, command loss), which
    /// run the simulated vehicle and need the forkmesh executable.
    #[arg(long)]
    pub no_mesh: bool,
    /// Also measure the recorder's cost: the end-to-end drive in a mesh
    /// without and in one with `up --record`, side by side.
    #[arg(long)]
    pub recorder: bool,
    /// Kills per process in the recovery case (default 3 with --quick, else 10).
    #[arg(long, value_name = "N")]
    pub kills: Option<u32>,
    /// Start this executable as the peer, with argv `<role> <args...>` (the
    /// forkmesh-latency-peer binary); default: this executable, `latency-peer`.
    #[arg(long, value_name = "PATH", hide = true)]
    pub peer_exe: Option<PathBuf>,
}

impl Default for LatencyArgs {
    /// The default run (a few minutes), every case.
    fn default() -> Self {
        Self {
            quick: false,
            json: None,
            cases: Group::ALL.to_vec(),
            samples: None,
            warmup: None,
            rounds: None,
            max_seconds: None,
            burners: 1,
            no_mesh: false,
            recorder: false,
            kills: None,
            peer_exe: None,
        }
    }
}

impl LatencyArgs {
    /// `--quick`, every case.
    pub fn quick() -> Self {
        Self {
            quick: true,
            ..Self::default()
        }
    }
}

/// How long the measuring side waits for one answer, or for the peer to start.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(10);
/// How long a peer gets to exit after the last message.
const PEER_EXIT: Duration = Duration::from_secs(5);
/// The burner gets this long to be running before the case starts.
const BURNER_SETTLE: Duration = Duration::from_millis(100);

/// Sample counts and caps of a run.
#[derive(Debug, Clone)]
struct Plan {
    quick: bool,
    groups: Vec<Group>,
    rounds: u32,
    cap: Duration,
    burners: u32,
    samples: Option<u64>,
    warmup: Option<u64>,
}

impl Plan {
    fn new(args: &LatencyArgs) -> Result<Self> {
        let mut groups = args.cases.clone();
        groups.sort();
        groups.dedup();
        if groups.is_empty() {
            groups = Group::ALL.to_vec();
        }
        let rounds = args.rounds.unwrap_or(if args.quick { 1 } else { 3 });
        if rounds == 0 {
            bail!("--rounds must be at least 1");
        }
        if args.samples == Some(0) {
            bail!("--samples must be at least 1");
        }
        let cap_s = match (args.max_seconds, args.samples, args.quick) {
            (Some(s), _, _) => s,
            (None, Some(_), _) => 60.0,
            (None, None, true) => 1.5,
            (None, None, false) => 5.0,
        };
        if !(cap_s > 0.0 && cap_s.is_finite()) {
            bail!("--max-seconds must be positive");
        }
        if args.burners == 0 && groups.contains(&Group::Load) {
            bail!("the load cases need --burners of at least 1");
        }
        Ok(Self {
            quick: args.quick,
            groups,
            rounds,
            cap: Duration::from_secs_f64(cap_s),
            burners: args.burners,
            samples: args.samples,
            warmup: args.warmup,
        })
    }

    /// Samples of all rounds together, for one case.
    fn total(&self, p: PayloadKind) -> u64 {
        self.samples.unwrap_or(match (self.quick, p) {
            (true, PayloadKind::Frame) => 5_000,
            (true, _) => 20_000,
            (false, PayloadKind::Frame) => 45_000,
            (false, _) => 300_000,
        })
    }

    fn per_round(&self, p: PayloadKind) -> u64 {
        self.total(p).div_ceil(u64::from(self.rounds))
    }

    fn warmup(&self, p: PayloadKind) -> u64 {
        let default = match (self.quick, p) {
            (_, PayloadKind::Frame) => 100,
            (true, _) => 500,
            (false, _) => 1_000,
        };
        // Tiny runs (tests) get a proportionate warm-up.
        self.warmup
            .unwrap_or_else(|| default.min(self.per_round(p).max(10)))
    }
}

/// One run's domain, distinct for every run of every process.
fn run_domain() -> Domain {
    static RUNS: AtomicU32 = AtomicU32::new(0);
    Domain {
        prefix: format!(
            "fm_lat{}_{}_",
            std::process::id(),
            RUNS.fetch_add(1, Ordering::Relaxed)
        ),
    }
}

/// Remove what runs of dead processes left (a run killed by a signal cannot
/// clean up): `fm_lat<pid>_*` whose pid no longer exists.
fn sweep_stale_domains() -> usize {
    let mut pids = Vec::new();
    for dir in shared::ipc::DOMAIN_DIRS {
        let Ok(entries) = std::fs::read_dir(dir) else {
            continue;
        };
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if let Some(rest) = name.strip_prefix("fm_lat")
                && let Some((pid, _)) = rest.split_once('_')
                && let Ok(pid) = pid.parse::<u32>()
                && !pid_alive(pid)
            {
                pids.push(pid);
            }
        }
    }
    pids.sort_unstable();
    pids.dedup();
    pids.iter()
        .map(|pid| remove_domain_files(&format!("fm_lat{pid}_")))
        .sum()
}

/// A process that exists and is not a zombie.
fn pid_alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| {
            s.rsplit_once(')')
                .map(|(_, rest)| rest.trim_start().chars().next())
        })
        .flatten()
        .is_some_and(|state| state != 'Z' && state != 'X')
}

const INTERRUPTED: &str = "interrupted";

/// What one measurement produced.
struct Sampled {
    one_way: Latency,
    rtt_half: Latency,
    elapsed: Duration,
    capped: bool,
    wire_bytes: Option<usize>,
}

/// Warm up, then sample `n` round trips or until `cap`.
fn sample_loop(
    round: &mut dyn FnMut(u64) -> Result<(u64, u64)>,
    n: u64,
    warmup: u64,
    cap: Duration,
) -> Result<Sampled> {
    let mut seq = 0;
    let warm_until = Instant::now() + cap / 4;
    for _ in 0..warmup {
        if shared::stop::requested() {
            bail!(INTERRUPTED);
        }
        round(seq)?;
        seq += 1;
        if Instant::now() >= warm_until {
            break;
        }
    }
    let (mut one_way, mut rtt_half) = (Latency::new(), Latency::new());
    let start = Instant::now();
    let mut capped = false;
    while one_way.hist.len() < n {
        if shared::stop::requested() {
            bail!(INTERRUPTED);
        }
        let (ow, rtt) = round(seq)?;
        seq += 1;
        one_way.record(ow);
        rtt_half.record(rtt / 2);
        if start.elapsed() >= cap {
            capped = one_way.hist.len() < n;
            break;
        }
    }
    Ok(Sampled {
        one_way,
        rtt_half,
        elapsed: start.elapsed(),
        capped,
        wire_bytes: None,
    })
}

/// One transport x payload with a fresh peer.
fn measure_case<P: Payload>(
    t: Transport,
    domain: &Domain,
    peer: &Peer,
    n: u64,
    warmup: u64,
    cap: Duration,
) -> Result<Sampled> {
    let payload = P::KIND.name();
    if let Some(ports) = t.ports() {
        let pinger = iox::Pinger::<P>::open(domain, ports)?;
        let mut child = peer.spawn("echo", &[t.name(), payload, &domain.prefix])?;
        let sampled = pinger.session(
            ANSWER_TIMEOUT,
            || child.check_alive(),
            |round| sample_loop(round, n, warmup, cap),
        )?;
        child.finish(PEER_EXIT)?;
        return Ok(sampled);
    }
    match t.socket() {
        None => unreachable!("every transport is iceoryx2 or a socket"),
        Some(kind) => {
            let (listener, endpoint) =
                sock::listen(kind, &format!("{}{}_{payload}", domain.prefix, t.name()))?;
            let mut child = peer.spawn("echo", &[t.name(), payload, &endpoint])?;
            let stream = listener.accept(ANSWER_TIMEOUT, || child.check_alive())?;
            drop(listener);
            // The session closes the stream when it ends: the peer sees the
            // end of the stream and exits.
            let (mut sampled, wire) =
                sock::session::<P, _>(stream, |round| sample_loop(round, n, warmup, cap))?;
            sampled.wire_bytes = Some(wire);
            child.finish(PEER_EXIT)?;
            Ok(sampled)
        }
    }
}

fn measure_kind(
    k: PayloadKind,
    t: Transport,
    domain: &Domain,
    peer: &Peer,
    plan: &Plan,
) -> Result<Sampled> {
    let (n, w, cap) = (plan.per_round(k), plan.warmup(k), plan.cap);
    match k {
        PayloadKind::Pose => measure_case::<Pose>(t, domain, peer, n, w, cap),
        PayloadKind::Scan => measure_case::<Scan>(t, domain, peer, n, w, cap),
        PayloadKind::Frame => measure_case::<Frame>(t, domain, peer, n, w, cap),
    }
}

/// The histograms of one case over all rounds.
struct Acc {
    one_way: Latency,
    rtt_half: Latency,
    elapsed: Duration,
    capped: bool,
    wire_bytes: Option<usize>,
}

/// Measure every case the arguments ask for; progress lines on stderr,
/// nothing on stdout.
pub fn measure(args: &LatencyArgs, peer: &Peer) -> Result<Report> {
    let plan = Plan::new(args)?;
    let swept = sweep_stale_domains();
    if swept > 0 {
        eprintln!("latency: removed {swept} files left by killed runs");
    }
    let mut machine = Machine::probe();
    let started = Instant::now();
    let domain = run_domain();
    let acc = measure_all(&plan, &domain, peer);
    clean_domain(&domain);
    let acc = acc?;
    machine.finish();

    let results: Vec<CaseResult> = acc
        .into_iter()
        .map(|((group, payload, transport), a)| CaseResult {
            group,
            transport,
            payload,
            payload_bytes: payload.bytes(),
            wire_bytes: a.wire_bytes,
            requested: plan.per_round(payload) * u64::from(plan.rounds),
            warmup: plan.warmup(payload),
            rounds: plan.rounds,
            elapsed_s: a.elapsed.as_secs_f64(),
            time_capped: a.capped,
            one_way: Figures::of(&a.one_way),
            rtt_half: Figures::of(&a.rtt_half),
        })
        .collect();
    Ok(Report {
        tool: "forkmesh latency".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        method: report::METHOD.iter().map(|s| s.to_string()).collect(),
        machine,
        settings: report::Settings {
            quick: plan.quick,
            groups: plan.groups.clone(),
            rounds: plan.rounds,
            time_cap_s: plan.cap.as_secs_f64(),
            burners: plan.burners,
        },
        domain_prefix: domain.prefix.clone(),
        total_s: started.elapsed().as_secs_f64(),
        ratios: report::ratios(&results),
        goals: report::goals(&results),
        results,
        mesh: None,
    })
}

fn measure_all(
    plan: &Plan,
    domain: &Domain,
    peer: &Peer,
) -> Result<BTreeMap<(Group, PayloadKind, Transport), Acc>> {
    let mut acc: BTreeMap<(Group, PayloadKind, Transport), Acc> = BTreeMap::new();
    let total =
        plan.groups.len() * PayloadKind::ALL.len() * Transport::ALL.len() * plan.rounds as usize;
    let mut done = 0;
    for round in 1..=plan.rounds {
        for &g in &plan.groups {
            for p in PayloadKind::ALL {
                for t in Transport::ALL {
                    done += 1;
                    let burners = match g {
                        Group::Load => {
                            let b = (0..plan.burners)
                                .map(|_| peer.spawn("burn", &[]))
                                .collect::<Result<Vec<ChildGuard>>>()?;
                            std::thread::sleep(BURNER_SETTLE);
                            b
                        }
                        Group::Transport => Vec::new(),
                    };
                    let s = measure_kind(p, t, domain, peer, plan)
                        .with_context(|| format!("{} {} {}", g.name(), t.name(), p.name()));
                    for mut b in burners {
                        if let Err(e) = b.check_alive()
                            && !shared::stop::requested()
                        {
                            eprintln!(
                                "latency: warning: {e:#} (the load was not there throughout)"
                            );
                        }
                        b.kill();
                    }
                    if shared::stop::requested() {
                        bail!(INTERRUPTED);
                    }
                    let s = s?;
                    let pc = s.one_way.percentiles();
                    eprintln!(
                        "latency: [{done}/{total}] round {round} {:<9} {:<8} {:<5} {:>6} samples in {:.2} s  p50 {}  p99 {}  max {}{}",
                        g.name(),
                        t.name(),
                        p.name(),
                        pc.samples,
                        s.elapsed.as_secs_f64(),
                        human(pc.p50_ns),
                        human(pc.p99_ns),
                        human(pc.max_ns),
                        if s.capped { "  (time cap)" } else { "" }
                    );
                    let a = acc.entry((g, p, t)).or_insert_with(|| Acc {
                        one_way: Latency::new(),
                        rtt_half: Latency::new(),
                        elapsed: Duration::ZERO,
                        capped: false,
                        wire_bytes: None,
                    });
                    a.one_way
                        .hist
                        .add(&s.one_way.hist)
                        .context("merge histograms")?;
                    a.rtt_half
                        .hist
                        .add(&s.rtt_half.hist)
                        .context("merge histograms")?;
                    a.elapsed += s.elapsed;
                    a.capped |= s.capped;
                    a.wire_bytes = s.wire_bytes.or(a.wire_bytes);
                }
            }
        }
    }
    Ok(acc)
}

/// Measure the transport cases, print the table on stdout, write `--json`;
/// the peer is given. No mesh cases: they need the forkmesh executable.
pub fn run_with_peer(args: &LatencyArgs, peer: &Peer) -> Result<Report> {
    let report = measure(args, peer)?;
    print!("{}", report.table());
    write_json(args, &report)?;
    Ok(report)
}

fn write_json(args: &LatencyArgs, report: &Report) -> Result<()> {
    if let Some(file) = &args.json {
        std::fs::write(file, report.to_json())
            .with_context(|| format!("write {}", file.display()))?;
        eprintln!("latency: wrote {}", file.display());
    }
    Ok(())
}

/// `forkmesh latency`: the peer is this executable (`latency-peer ...`), or
/// `--peer-exe`; then, unless `--no-mesh` or a foreign peer, the mesh cases
/// with this executable.
pub fn run(args: &LatencyArgs) -> Result<Report> {
    shared::stop::install();
    let peer = match &args.peer_exe {
        Some(exe) => Peer::standalone(exe),
        None => Peer::current_exe()?,
    };
    let mut report = measure(args, &peer)?;
    print!("{}", report.table());
    // The mesh cases need forkmesh itself: `up`, and the action process.
    if !args.no_mesh && args.peer_exe.is_none() {
        let exe = std::env::current_exe().context("locate the forkmesh executable")?;
        let kills = args.kills.unwrap_or(if args.quick { 3 } else { 10 });
        let deadline_ms = shared::config::VehicleConfig::load_default()
            .map(|c| c.bridge.command_deadline_ms)
            .unwrap_or(150);
        eprintln!(
            "latency: mesh cases: the simulated vehicle under the supervisor, {kills} kills per process"
        );
        let e2e_seconds = if args.quick { 8.0 } else { 30.0 };
        let mut mesh = mesh::measure(&exe, kills, deadline_ms, e2e_seconds)?;
        if args.recorder {
            mesh.recorder = Some(mesh::recorder_cost(&exe, e2e_seconds)?);
        }
        print!("{}", mesh.table());
        report.mesh = Some(mesh);
    }
    write_json(args, &report)?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plans_follow_the_arguments() {
        let p = Plan::new(&LatencyArgs::quick()).unwrap();
        assert_eq!(
            (p.rounds, p.cap, p.groups.clone()),
            (1, Duration::from_millis(1500), Group::ALL.to_vec())
        );
        assert_eq!(
            (p.per_round(PayloadKind::Pose), p.warmup(PayloadKind::Pose)),
            (20_000, 500)
        );
        let p = Plan::new(&LatencyArgs::default()).unwrap();
        assert_eq!(
            (
                p.rounds,
                p.total(PayloadKind::Scan),
                p.per_round(PayloadKind::Scan)
            ),
            (3, 300_000, 100_000)
        );
        let p = Plan::new(&LatencyArgs {
            samples: Some(20),
            rounds: Some(3),
            cases: vec![Group::Load, Group::Load],
            ..LatencyArgs::quick()
        })
        .unwrap();
        assert_eq!(
            (
                p.per_round(PayloadKind::Frame),
                p.warmup(PayloadKind::Frame),
                p.groups.clone()
            ),
            (7, 10, vec![Group::Load])
        );
        assert!(
            Plan::new(&LatencyArgs {
                samples: Some(0),
                ..LatencyArgs::quick()
            })
            .is_err()
        );
    }

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        args: LatencyArgs,
    }

    #[test]
    fn the_command_line_parses() {
        use clap::{CommandFactory, Parser};
        Cli::command().debug_assert();
        let a = Cli::try_parse_from(["t"]).unwrap().args;
        assert_eq!(
            (a.quick, a.cases, a.samples, a.burners),
            (false, Group::ALL.to_vec(), None, 1)
        );
        let a = Cli::try_parse_from([
            "t",
            "--quick",
            "--cases",
            "load",
            "--samples",
            "50",
            "--json",
            "x.json",
        ])
        .unwrap()
        .args;
        assert_eq!(
            (a.quick, a.cases, a.samples),
            (true, vec![Group::Load], Some(50))
        );
        assert_eq!(a.json.as_deref(), Some(std::path::Path::new("x.json")));
        let a = Cli::try_parse_from(["t", "--cases", "transport,load"])
            .unwrap()
            .args;
        assert_eq!(a.cases, Group::ALL.to_vec());
        assert!(Cli::try_parse_from(["t", "--cases", "end-to-end"]).is_err());
    }

    #[test]
    fn domains_differ_per_run() {
        assert_ne!(run_domain(), run_domain());
    }
}
