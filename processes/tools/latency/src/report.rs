//! The report: every figure of a run, the machine it ran on, the ratios and
//! the goals of issue 7, as a terminal table and as JSON. Pure values: the
//! measuring code fills it, nothing here measures.

use crate::payload::PayloadKind;
use crate::peer::Transport;
use serde::Serialize;
use shared::stats::{Latency, human};
use std::fmt::Write as _;

/// Which measurements: the transport cases on a quiet machine, or the same
/// with a CPU-bound process started by the tool.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Group {
    Transport,
    Load,
}

impl Group {
    pub const ALL: [Group; 2] = [Group::Transport, Group::Load];

    pub fn name(self) -> &'static str {
        match self {
            Group::Transport => "transport",
            Group::Load => "load",
        }
    }

    fn title(self) -> &'static str {
        match self {
            Group::Transport => "transport (the tool adds no load)",
            Group::Load => "transport, with a CPU-bound process started by the tool",
        }
    }
}

/// Percentiles of one histogram, in nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Figures {
    pub samples: u64,
    pub min_ns: u64,
    pub mean_ns: f64,
    pub p50_ns: u64,
    pub p90_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
}

impl Figures {
    pub fn of(l: &Latency) -> Self {
        let p = l.percentiles();
        Self {
            samples: p.samples,
            min_ns: if p.samples == 0 { 0 } else { l.hist.min() },
            mean_ns: l.hist.mean(),
            p50_ns: p.p50_ns,
            p90_ns: p.p90_ns,
            p99_ns: p.p99_ns,
            p999_ns: p.p999_ns,
            max_ns: p.max_ns,
        }
    }
}

/// One transport x payload x group.
#[derive(Debug, Clone, Serialize)]
pub struct CaseResult {
    pub group: Group,
    pub transport: Transport,
    pub payload: PayloadKind,
    /// Size of the struct in shared memory.
    pub payload_bytes: usize,
    /// Bytes per message on a socket (length prefix + postcard); none for iceoryx2.
    pub wire_bytes: Option<usize>,
    /// Samples asked for (all rounds), warm-up round trips discarded per round.
    pub requested: u64,
    pub warmup: u64,
    pub rounds: u32,
    /// Time spent sampling (warm-up excluded), all rounds.
    pub elapsed_s: f64,
    /// A round stopped at its time cap before reaching its sample count.
    pub time_capped: bool,
    /// Receiver's now_ns() minus the sender's stamp taken just before sending.
    pub one_way: Figures,
    /// Half the round trip seen by the measuring side (peer turnaround included).
    pub rtt_half: Figures,
}

/// `numerator` p50 / `denominator` p50 (and the same at p99), per payload:
/// how many times faster the denominator is.
#[derive(Debug, Clone, Serialize)]
pub struct Ratio {
    pub group: Group,
    pub payload: PayloadKind,
    pub numerator: Transport,
    pub denominator: Transport,
    pub p50: f64,
    pub p99: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Goal {
    pub goal: String,
    /// None when the run did not measure what the goal needs.
    pub pass: Option<bool>,
    pub detail: String,
}

/// Facts about the host that the figures depend on.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    pub nproc: usize,
    pub kernel: String,
    pub cpu_model: String,
    /// The CPU flags say "hypervisor": a virtual machine.
    pub virtual_machine: bool,
    pub clocksource: String,
    /// /proc/loadavg when the run started and when it ended (others may be
    /// using the machine: a shared VM).
    pub loadavg_at_start: String,
    pub loadavg_at_end: String,
    /// Share of all CPUs busy in the half second before the run: what others
    /// were using when the tool started.
    pub cpu_busy_before_percent: f64,
    /// Share of CPU time the hypervisor took away during the run.
    pub steal_during_run_percent: f64,
    /// Mean cost of one `now_ns()`: part of every figure, the floor of the smallest.
    pub now_ns_cost_ns: f64,
    #[serde(skip)]
    cpu_at_start: Option<CpuTimes>,
}

/// The first line of /proc/stat, in clock ticks.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct CpuTimes {
    total: u64,
    idle: u64,
    steal: u64,
}

impl CpuTimes {
    fn read() -> Option<Self> {
        let stat = std::fs::read_to_string("/proc/stat").ok()?;
        let line = stat.lines().next()?.strip_prefix("cpu ")?;
        Self::parse(line)
    }

    /// `user nice system idle iowait irq softirq steal ...`
    fn parse(fields: &str) -> Option<Self> {
        let v: Vec<u64> = fields
            .split_whitespace()
            .map(|f| f.parse().ok())
            .collect::<Option<_>>()?;
        if v.len() < 8 {
            return None;
        }
        // guest and guest_nice (fields 9, 10) are already in user and nice.
        Some(Self {
            total: v.iter().take(8).sum(),
            idle: v[3] + v[4],
            steal: v[7],
        })
    }

    /// (busy %, steal %) from `self` to `later`.
    fn percent_since(self, later: Self) -> (f64, f64) {
        let total = later.total.saturating_sub(self.total);
        if total == 0 {
            return (0.0, 0.0);
        }
        let idle = later.idle.saturating_sub(self.idle);
        let steal = later.steal.saturating_sub(self.steal);
        (
            100.0 * total.saturating_sub(idle) as f64 / total as f64,
            100.0 * steal as f64 / total as f64,
        )
    }
}

impl Machine {
    pub fn probe() -> Self {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let field = |name: &str| {
            cpuinfo
                .lines()
                .find(|l| l.split(':').next().is_some_and(|k| k.trim() == name))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        };
        let virtual_machine =
            field("flags").is_some_and(|f| f.split_whitespace().any(|x| x == "hypervisor"));
        let read = |p: &str| {
            std::fs::read_to_string(p)
                .map(|s| s.trim().to_string())
                .unwrap_or_default()
        };
        // SAFETY: sysconf has no preconditions.
        let online = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
        let before = CpuTimes::read();
        std::thread::sleep(std::time::Duration::from_millis(500));
        let start = CpuTimes::read();
        let busy = match (before, start) {
            (Some(a), Some(b)) => a.percent_since(b).0,
            _ => 0.0,
        };
        Self {
            nproc: if online > 0 {
                online as usize
            } else {
                std::thread::available_parallelism().map_or(1, |n| n.get())
            },
            kernel: uname(),
            cpu_model: field("model name").unwrap_or_else(|| "unknown".into()),
            virtual_machine,
            clocksource: read("/sys/devices/system/clocksource/clocksource0/current_clocksource"),
            loadavg_at_start: read("/proc/loadavg"),
            loadavg_at_end: String::new(),
            cpu_busy_before_percent: busy,
            steal_during_run_percent: 0.0,
            now_ns_cost_ns: clock_cost_ns(),
            cpu_at_start: start,
        }
    }

    /// The facts known only at the end of the run.
    pub fn finish(&mut self) {
        self.loadavg_at_end = std::fs::read_to_string("/proc/loadavg")
            .map(|s| s.trim().to_string())
            .unwrap_or_default();
        if let (Some(a), Some(b)) = (self.cpu_at_start, CpuTimes::read()) {
            self.steal_during_run_percent = a.percent_since(b).1;
        }
    }
}

/// The first `n` whitespace-separated fields of `s`.
fn first_field(s: &str, n: usize) -> String {
    s.split_whitespace().take(n).collect::<Vec<_>>().join(" ")
}

/// `sysname release version machine`, from uname(2).
fn uname() -> String {
    // SAFETY: utsname is plain C data, all zeroes is valid; uname fills it
    // with NUL-terminated strings.
    let mut u: libc::utsname = unsafe { std::mem::zeroed() };
    if unsafe { libc::uname(&mut u) } != 0 {
        return "unknown".into();
    }
    let s = |f: &[libc::c_char]| {
        let bytes: Vec<u8> = f
            .iter()
            .take_while(|&&c| c != 0)
            .map(|&c| c as u8)
            .collect();
        String::from_utf8_lossy(&bytes).into_owned()
    };
    format!(
        "{} {} {} {}",
        s(&u.sysname),
        s(&u.release),
        s(&u.version),
        s(&u.machine)
    )
}

fn clock_cost_ns() -> f64 {
    const N: u32 = 200_000;
    let start = std::time::Instant::now();
    let mut x = 0u64;
    for _ in 0..N {
        x = x.wrapping_add(shared::clock::now_ns());
    }
    std::hint::black_box(x);
    start.elapsed().as_nanos() as f64 / f64::from(N)
}

/// How the tool ran.
#[derive(Debug, Clone, Serialize)]
pub struct Settings {
    pub quick: bool,
    pub groups: Vec<Group>,
    pub rounds: u32,
    /// Per measurement and round, sampling stops at this many seconds.
    pub time_cap_s: f64,
    pub burners: u32,
}

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub tool: String,
    pub version: String,
    pub method: Vec<String>,
    pub machine: Machine,
    pub settings: Settings,
    /// iceoryx2 domain prefix of the run (removed at the end).
    pub domain_prefix: String,
    pub total_s: f64,
    pub results: Vec<CaseResult>,
    pub ratios: Vec<Ratio>,
    pub goals: Vec<Goal>,
    /// The mesh cases (recovery, command loss), when they ran.
    pub mesh: Option<crate::mesh::MeshReport>,
}

pub const METHOD: &[&str] = &[
    "Two processes: the tool and a peer it starts from its own executable. One message in flight: the tool sends a ping, the peer answers with a pong of the same payload type and seq; every seq is checked, so a lost message is an error.",
    "One-way = the tool's CLOCK_MONOTONIC when it has the pong minus the peer's stamp in the pong, taken just before its send. Same host: one clock.",
    "iox-busy / iox-wait: iceoryx2 ports; the payload is copied into the loaned sample, then stamped, then send(); the receiver reads the stamp in place. iox-wait notifies the event service after send and the receiver sleeps in a WaitSet (drains its listener when woken).",
    "fm-ipc: forkmesh's shared::ipc as the processes use it, busy poll: stamp, then Pub::publish(value) (loan, copy, send, notify); Sub::latest() copies out. Frames: publish_in_place (stamped in the fill, after the loan) and with_latest.",
    "uds / tcp: blocking SOCK_STREAM Unix socket (abstract address) and TCP 127.0.0.1 with TCP_NODELAY; stamp before serializing, then u32 length + postcard of the whole struct in one write; the receiver's time is taken after deserializing into its own struct.",
    "All iceoryx2 cases use the QoS of the forkmesh topics (history 1, buffer 1, safe overflow), lossless with one message in flight.",
    "rtt/2 = half of (pong seen - ping stamp): a cross-check that includes the peer's turnaround (for frames: copying 300 KB into the loan).",
    "Warm-up round trips are discarded. Cases interleave per payload; with several rounds each round starts fresh processes and the histograms are merged. Not pinned to cores.",
    "Load: CPU-bound busy-loop processes (one by default) started before the peer and killed after each case.",
];

fn find(results: &[CaseResult], g: Group, t: Transport, p: PayloadKind) -> Option<&CaseResult> {
    results
        .iter()
        .find(|r| r.group == g && r.transport == t && r.payload == p)
}

/// `84x`, `6.3x`, `0.004x`: enough digits to read a ratio at any size.
fn times(r: f64) -> String {
    if !r.is_finite() {
        "-".into()
    } else if r >= 10.0 {
        format!("{r:.0}x")
    } else if r >= 0.1 {
        format!("{r:.1}x")
    } else {
        format!("{r:.3}x")
    }
}

fn ratio(num: u64, den: u64) -> f64 {
    if den == 0 {
        f64::NAN
    } else {
        num as f64 / den as f64
    }
}

/// The ratios the table shows: each socket against each iceoryx2 case, and
/// the wake-up against busy polling.
pub fn ratios(results: &[CaseResult]) -> Vec<Ratio> {
    const PAIRS: [(Transport, Transport); 6] = [
        (Transport::Uds, Transport::IoxBusy),
        (Transport::Tcp, Transport::IoxBusy),
        (Transport::Uds, Transport::IoxWait),
        (Transport::Tcp, Transport::IoxWait),
        (Transport::IoxWait, Transport::IoxBusy),
        (Transport::FmIpc, Transport::IoxBusy),
    ];
    let mut out = Vec::new();
    for g in Group::ALL {
        for p in PayloadKind::ALL {
            for (n, d) in PAIRS {
                if let (Some(a), Some(b)) = (find(results, g, n, p), find(results, g, d, p)) {
                    out.push(Ratio {
                        group: g,
                        payload: p,
                        numerator: n,
                        denominator: d,
                        p50: ratio(a.one_way.p50_ns, b.one_way.p50_ns),
                        p99: ratio(a.one_way.p99_ns, b.one_way.p99_ns),
                    });
                }
            }
        }
    }
    out
}

/// Busy-poll p50 limit for pose and scan (issue 7).
pub const GOAL_BUSY_P50_NS: u64 = 2_000;
/// The frame over iceoryx2 against the Unix socket, at p50 (issue 7).
pub const GOAL_FRAME_VS_UDS: f64 = 20.0;

/// The goals of issue 7, judged on the quiet-machine group.
pub fn goals(results: &[CaseResult]) -> Vec<Goal> {
    let g = Group::Transport;
    let busy = |p| find(results, g, Transport::IoxBusy, p).map(|r| r.one_way.p50_ns);
    let goal1 = match (busy(PayloadKind::Pose), busy(PayloadKind::Scan)) {
        (Some(a), Some(b)) => {
            let helper = |p| find(results, g, Transport::FmIpc, p).map(|r| r.one_way.p50_ns);
            let helper = match (helper(PayloadKind::Pose), helper(PayloadKind::Scan)) {
                (Some(a), Some(b)) => format!(
                    " (through shared::ipc, fm-ipc: pose {}, scan {})",
                    human(a),
                    human(b)
                ),
                _ => String::new(),
            };
            Goal {
                goal: format!(
                    "iceoryx2 busy-poll one-way p50 <= {} for pose and scan",
                    human(GOAL_BUSY_P50_NS)
                ),
                pass: Some(a <= GOAL_BUSY_P50_NS && b <= GOAL_BUSY_P50_NS),
                detail: format!("pose {}, scan {}{helper}", human(a), human(b)),
            }
        }
        _ => Goal {
            goal: format!(
                "iceoryx2 busy-poll one-way p50 <= {} for pose and scan",
                human(GOAL_BUSY_P50_NS)
            ),
            pass: None,
            detail: "not measured in this run".into(),
        },
    };
    let frame = |t| find(results, g, t, PayloadKind::Frame).map(|r| r.one_way.p50_ns);
    let name = format!(
        "frame over iceoryx2 (busy poll) at least {GOAL_FRAME_VS_UDS}x faster than the Unix socket at p50"
    );
    let goal2 = match (frame(Transport::IoxBusy), frame(Transport::Uds)) {
        (Some(iox), Some(uds)) => {
            let r = ratio(uds, iox);
            let wait = frame(Transport::IoxWait)
                .map(|w| format!("; with WaitSet wake-up {:.1}x", ratio(uds, w)))
                .unwrap_or_default();
            Goal {
                goal: name,
                pass: Some(r >= GOAL_FRAME_VS_UDS),
                detail: format!(
                    "{r:.1}x (uds {} / iceoryx2 {}){wait}",
                    human(uds),
                    human(iox)
                ),
            }
        }
        _ => Goal {
            goal: name,
            pass: None,
            detail: "not measured in this run".into(),
        },
    };
    vec![goal1, goal2]
}

impl Report {
    /// Every (group, transport, payload) the settings asked for that is
    /// missing or has no samples: empty for a complete report.
    pub fn missing(&self) -> Vec<String> {
        let mut out = Vec::new();
        for &g in &self.settings.groups {
            for p in PayloadKind::ALL {
                for t in Transport::ALL {
                    match find(&self.results, g, t, p) {
                        None => {
                            out.push(format!("{} {} {}: missing", g.name(), t.name(), p.name()))
                        }
                        Some(r) if r.one_way.samples == 0 || r.rtt_half.samples == 0 => out.push(
                            format!("{} {} {}: no samples", g.name(), t.name(), p.name()),
                        ),
                        Some(_) => {}
                    }
                }
            }
        }
        out
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("the report holds only plain values")
    }

    /// The terminal table: the machine, one block per group (one-way
    /// percentiles and rtt/2 p50), the p50 / p99 ratios, the goals.
    pub fn table(&self) -> String {
        let m = &self.machine;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "forkmesh latency {} ({} run, {:.0} s): one-way, receiver's now_ns() - sender's stamp before send",
            self.version,
            if self.settings.quick {
                "quick"
            } else {
                "default"
            },
            self.total_s
        );
        let _ = writeln!(
            s,
            "machine: {} CPUs, {}{}, {}, clocksource {} (now_ns {:.0} ns)",
            m.nproc,
            m.cpu_model,
            if m.virtual_machine {
                " (virtual machine)"
            } else {
                ""
            },
            m.kernel,
            m.clocksource,
            m.now_ns_cost_ns,
        );
        let _ = writeln!(
            s,
            "others' load: CPUs {:.0}% busy before the run, loadavg {} at start, {} at end; steal {:.1}%",
            m.cpu_busy_before_percent,
            first_field(&m.loadavg_at_start, 3),
            first_field(&m.loadavg_at_end, 3),
            m.steal_during_run_percent
        );
        for t in Transport::ALL {
            if self.results.iter().any(|r| r.transport == t) {
                let _ = writeln!(s, "  {:<9} {}", t.name(), t.describe());
            }
        }
        let _ = writeln!(
            s,
            "bytes: the struct in shared memory (iceoryx2), the message on the wire (sockets); rtt/2 includes the peer's turnaround"
        );
        for g in Group::ALL {
            let rows: Vec<&CaseResult> = self.results.iter().filter(|r| r.group == g).collect();
            if rows.is_empty() {
                continue;
            }
            let _ = writeln!(s, "\n{}", g.title());
            let _ = writeln!(
                s,
                "{:<9} {:<6} {:>7} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10}",
                "case",
                "payload",
                "bytes",
                "samples",
                "p50",
                "p90",
                "p99",
                "p99.9",
                "max",
                "rtt/2 p50"
            );
            for r in rows {
                let f = &r.one_way;
                let _ = writeln!(
                    s,
                    "{:<9} {:<6} {:>7} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10}{}",
                    r.transport.name(),
                    r.payload.name(),
                    r.wire_bytes.unwrap_or(r.payload_bytes),
                    f.samples,
                    human(f.p50_ns),
                    human(f.p90_ns),
                    human(f.p99_ns),
                    human(f.p999_ns),
                    human(f.max_ns),
                    human(r.rtt_half.p50_ns),
                    if r.time_capped { "  (time cap)" } else { "" }
                );
            }
            let rs: Vec<&Ratio> = self.ratios.iter().filter(|r| r.group == g).collect();
            if !rs.is_empty() {
                let _ = writeln!(
                    s,
                    "ratios of one-way p50 (p99): how many times faster the second is"
                );
                for p in PayloadKind::ALL {
                    let cells: Vec<String> = rs
                        .iter()
                        .filter(|r| r.payload == p)
                        .map(|r| {
                            format!(
                                "{}/{} {} ({})",
                                r.numerator.name(),
                                r.denominator.name(),
                                times(r.p50),
                                times(r.p99)
                            )
                        })
                        .collect();
                    if !cells.is_empty() {
                        let _ = writeln!(s, "  {:<6} {}", p.name(), cells.join("  "));
                    }
                }
            }
        }
        let _ = writeln!(
            s,
            "\ngoals (issue 7, judged on the transport cases without added load)"
        );
        for goal in &self.goals {
            let verdict = match goal.pass {
                Some(true) => "PASS",
                Some(false) => "FAIL",
                None => "----",
            };
            let _ = writeln!(s, "  [{verdict}] {}: {}", goal.goal, goal.detail);
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn figures_of(values: impl IntoIterator<Item = u64>) -> Figures {
        let mut l = Latency::new();
        for v in values {
            l.record(v);
        }
        Figures::of(&l)
    }

    fn close(a: u64, b: u64) -> bool {
        (a as f64 - b as f64).abs() <= b as f64 * 0.001 + 1.0
    }

    #[test]
    fn percentiles_of_a_uniform_distribution() {
        let f = figures_of(1..=10_000);
        assert_eq!(f.samples, 10_000);
        assert!(close(f.min_ns, 1), "{f:?}");
        assert!(close(f.p50_ns, 5_000), "{f:?}");
        assert!(close(f.p90_ns, 9_000), "{f:?}");
        assert!(close(f.p99_ns, 9_900), "{f:?}");
        assert!(close(f.p999_ns, 9_990), "{f:?}");
        assert!(close(f.max_ns, 10_000), "{f:?}");
        assert!((f.mean_ns - 5_000.5).abs() < 5.0, "{f:?}");
    }

    #[test]
    fn cpu_times_give_busy_and_steal_shares() {
        let a = CpuTimes::parse("100 0 50 800 50 0 0 0 0 0").unwrap();
        let b = CpuTimes::parse("200 0 150 1500 100 0 0 50 0 0").unwrap();
        let (busy, steal) = a.percent_since(b);
        // 1000 ticks: 750 idle or iowait, 50 stolen.
        assert!(
            (busy - 25.0).abs() < 1e-9 && (steal - 5.0).abs() < 1e-9,
            "{busy} {steal}"
        );
        assert_eq!(CpuTimes::parse("1 2 3"), None);
        assert_eq!(a.percent_since(a), (0.0, 0.0));
    }

    #[test]
    fn ratios_print_with_enough_digits() {
        assert_eq!(
            (times(84.1), times(6.34), times(0.0042), times(f64::NAN)),
            ("84x".into(), "6.3x".into(), "0.004x".into(), "-".into())
        );
    }

    #[test]
    fn one_outlier_shows_only_in_the_max() {
        // 999 samples of 1 us and one of 1 ms: p99.9 is the 999th value.
        let f = figures_of(std::iter::repeat_n(1_000, 999).chain([1_000_000]));
        assert_eq!(f.samples, 1000);
        assert!(
            close(f.p50_ns, 1_000) && close(f.p99_ns, 1_000) && close(f.p999_ns, 1_000),
            "{f:?}"
        );
        assert!(close(f.max_ns, 1_000_000), "{f:?}");
        // Two outliers in a thousand reach p99.9.
        let f = figures_of(std::iter::repeat_n(1_000, 998).chain([1_000_000, 1_000_000]));
        assert!(close(f.p999_ns, 1_000_000), "{f:?}");
    }

    #[test]
    fn an_empty_histogram_reports_zero_samples() {
        let f = figures_of([]);
        assert_eq!((f.samples, f.p50_ns, f.min_ns), (0, 0, 0));
    }

    fn result(g: Group, t: Transport, p: PayloadKind, p50: u64) -> CaseResult {
        let f = figures_of(std::iter::repeat_n(p50, 10));
        CaseResult {
            group: g,
            transport: t,
            payload: p,
            payload_bytes: p.bytes(),
            wire_bytes: None,
            requested: 10,
            warmup: 0,
            rounds: 1,
            elapsed_s: 0.1,
            time_capped: false,
            one_way: f,
            rtt_half: f,
        }
    }

    #[test]
    fn ratios_and_goals_follow_the_figures() {
        let mut rs = Vec::new();
        for p in PayloadKind::ALL {
            rs.push(result(Group::Transport, Transport::IoxBusy, p, 1_000));
            rs.push(result(Group::Transport, Transport::IoxWait, p, 5_000));
            rs.push(result(Group::Transport, Transport::Uds, p, 30_000));
            rs.push(result(Group::Transport, Transport::Tcp, p, 40_000));
        }
        let ratios = ratios(&rs);
        assert_eq!(ratios.len(), 3 * 5);
        let uds_busy = ratios
            .iter()
            .find(|r| {
                r.payload == PayloadKind::Frame
                    && r.numerator == Transport::Uds
                    && r.denominator == Transport::IoxBusy
            })
            .unwrap();
        assert!((uds_busy.p50 - 30.0).abs() < 0.1, "{uds_busy:?}");
        let verdicts = |rs: &[CaseResult]| goals(rs).iter().map(|g| g.pass).collect::<Vec<_>>();
        assert_eq!(verdicts(&rs), [Some(true), Some(true)]);

        // A slow frame misses the 20x goal; a slow scan the 2 us goal.
        rs.retain(|r| !(r.transport == Transport::IoxBusy && r.payload != PayloadKind::Pose));
        rs.push(result(
            Group::Transport,
            Transport::IoxBusy,
            PayloadKind::Scan,
            2_500,
        ));
        rs.push(result(
            Group::Transport,
            Transport::IoxBusy,
            PayloadKind::Frame,
            2_000,
        ));
        assert_eq!(verdicts(&rs), [Some(false), Some(false)]);
        // Nothing measured: no verdict.
        assert_eq!(verdicts(&[]), [None, None]);
    }

    #[test]
    fn a_report_knows_what_it_misses_and_prints_every_row() {
        let mut results = Vec::new();
        for p in PayloadKind::ALL {
            for t in Transport::ALL {
                results.push(result(Group::Transport, t, p, 1_000));
            }
        }
        let mut report = Report {
            tool: "t".into(),
            version: "0".into(),
            method: vec![],
            machine: Machine::probe(),
            settings: Settings {
                quick: true,
                groups: vec![Group::Transport],
                rounds: 1,
                time_cap_s: 1.0,
                burners: 1,
            },
            domain_prefix: "x".into(),
            total_s: 1.0,
            ratios: ratios(&results),
            goals: goals(&results),
            results,
            mesh: None,
        };
        assert!(report.missing().is_empty());
        let table = report.table();
        assert_eq!(
            table.lines().filter(|l| l.starts_with("iox-busy ")).count(),
            3,
            "{table}"
        );
        assert!(table.contains("[PASS]"), "{table}");
        let json: serde_json::Value = serde_json::from_str(&report.to_json()).unwrap();
        assert_eq!(json["results"].as_array().unwrap().len(), 15);
        assert!(json["machine"]["nproc"].as_u64().unwrap() >= 1);

        report.results.pop();
        report.settings.groups.push(Group::Load);
        let missing = report.missing();
        assert_eq!(missing.len(), 1 + 15, "{missing:?}");
    }
}
