//! `forkmesh bench mission`: one mission run N times, one after the other,
//! each a `forkmesh up --sim --mission` of its own (its own iceoryx2 domain
//! and devices folder, so a run never sees another's samples), then the
//! figures of the runs side by side: min / median / max of the mission time,
//! its ratios to both bounds, the pallet errors, the clearances. The runs'
//! summaries stay in the output folder beside the bench's JSON.
//!
//! `--burners N` starts N CPU-bound busy loops (at normal priority) beside
//! every run, as other work on a vehicle PC would: with the time-critical
//! processes under SCHED_FIFO (mesh.toml) the mission should not notice. The
//! bench watches resource/vehicle in each run's domain to show whether it
//! does: the bridge's cycle (the interval between its input reads,
//! p50 / p99 / max) and the PLC watchdog trips the bridge reports.

use crate::up::SensorProfile;
use anyhow::{Context, Result, bail};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::Command;

#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// The mission to run (config/missions/*.toml).
    #[arg(long, default_value = "config/missions/paper.toml")]
    pub mission: PathBuf,
    /// How many runs.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=100))]
    pub runs: u32,
    /// Sensor periods (as for `up`).
    #[arg(long, value_enum, default_value = "paper")]
    pub sensors: SensorProfile,
    /// Give up on a run after this long, s.
    #[arg(long, default_value_t = 900.0, value_parser = crate::args::seconds)]
    pub timeout_s: f64,
    /// Where the runs' summaries and the bench's JSON go (default
    /// target/forkmesh/bench/<mission file's stem>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// CPU-bound busy loops to run beside each run (normal priority).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..=16))]
    pub burners: u32,
}

/// What the bench saw of the bridge during the runs.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct BridgeCycles {
    /// Intervals between consecutive input reads (resource/vehicle stamps), ms.
    pub p50_ms: Option<f64>,
    pub p99_ms: Option<f64>,
    pub max_ms: Option<f64>,
    pub cycles: usize,
    /// Rising edges of the PLC's watchdog-tripped bit.
    pub watchdog_trips: u32,
}

impl BridgeCycles {
    /// From each run's read stamps (ns, in order) and the tripped bit of
    /// each read; intervals are taken within a run only.
    pub fn of(runs: &[Vec<(u64, bool)>]) -> Self {
        let mut gaps: Vec<f64> = runs
            .iter()
            .flat_map(|r| r.windows(2))
            .filter(|w| w[1].0 > w[0].0)
            .map(|w| (w[1].0 - w[0].0) as f64 * 1e-6)
            .collect();
        gaps.sort_by(f64::total_cmp);
        let at = |q: f64| {
            (!gaps.is_empty()).then(|| gaps[((gaps.len() - 1) as f64 * q).round() as usize])
        };
        let trips = runs
            .iter()
            .flat_map(|r| r.windows(2))
            .filter(|w| w[1].1 && !w[0].1)
            .count();
        Self {
            p50_ms: at(0.5),
            p99_ms: at(0.99),
            max_ms: gaps.last().copied(),
            cycles: gaps.len(),
            watchdog_trips: u32::try_from(trips).unwrap_or(u32::MAX),
        }
    }
}

/// min / median / max of the runs that have the figure.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    pub min: f64,
    pub median: f64,
    pub max: f64,
    /// Runs that had the figure.
    pub n: usize,
}

impl Spread {
    pub fn of(values: impl IntoIterator<Item = Option<f64>>) -> Option<Self> {
        let mut v: Vec<f64> = values
            .into_iter()
            .flatten()
            .filter(|x| x.is_finite())
            .collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            (v[n / 2 - 1] + v[n / 2]) / 2.0
        };
        Some(Self {
            min: v[0],
            median,
            max: v[n - 1],
            n,
        })
    }
}

/// The bench's figures over its runs.
#[derive(Debug, Clone, Serialize)]
pub struct Bench {
    pub mission: String,
    pub runs: usize,
    pub completed: usize,
    pub collisions_total: u32,
    pub lower_bound_s: Option<f64>,
    pub kinematic_bound_s: Option<f64>,
    pub mission_time_s: Option<Spread>,
    pub time_ratio: Option<Spread>,
    pub kinematic_ratio: Option<Spread>,
    /// The worst pallet of each run (position, heading).
    pub pallet_error_m: Option<Spread>,
    pub pallet_error_rad: Option<Spread>,
    pub min_clearance_m: Option<Spread>,
    pub min_clearance_travelling_m: Option<Spread>,
    pub min_clearance_docking_m: Option<Spread>,
    /// Busy loops run beside each run.
    pub burners: u32,
    /// The bridge's cycles over all runs.
    pub bridge: BridgeCycles,
    /// Each run's summary file.
    pub summaries: Vec<PathBuf>,
}

/// What the bench takes from one run's summary (its JSON).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunFigures {
    pub completed: bool,
    pub collisions: u32,
    pub lower_bound_s: Option<f64>,
    pub kinematic_bound_s: Option<f64>,
    pub mission_time_s: Option<f64>,
    pub time_ratio: Option<f64>,
    pub kinematic_ratio: Option<f64>,
    pub pallet_error_m: Option<f64>,
    pub pallet_error_rad: Option<f64>,
    pub min_clearance_m: Option<f64>,
    pub min_clearance_travelling_m: Option<f64>,
    pub min_clearance_docking_m: Option<f64>,
}

impl RunFigures {
    /// From a summary's JSON; a figure it lacks is `None`.
    pub fn from_json(v: &serde_json::Value) -> Self {
        let f = |k: &str| v.get(k).and_then(serde_json::Value::as_f64);
        let clearance = |k: &str| v.get(k).and_then(|c| c.get("m")).and_then(|m| m.as_f64());
        let worst_heading = v.get("tasks").and_then(|t| t.as_array()).and_then(|tasks| {
            tasks
                .iter()
                .filter_map(|t| t.get("heading_error_rad").and_then(|h| h.as_f64()))
                .reduce(f64::max)
        });
        Self {
            completed: v.get("completed").and_then(|c| c.as_bool()) == Some(true),
            collisions: v
                .get("collisions")
                .and_then(|c| c.as_u64())
                .map_or(0, |c| c.min(u64::from(u32::MAX)) as u32),
            lower_bound_s: f("lower_bound_time_s"),
            kinematic_bound_s: f("kinematic_bound_time_s"),
            mission_time_s: f("mission_time_s"),
            time_ratio: f("time_ratio"),
            kinematic_ratio: f("kinematic_ratio"),
            pallet_error_m: f("pallet_position_error_m"),
            pallet_error_rad: worst_heading,
            min_clearance_m: f("min_clearance_m"),
            min_clearance_travelling_m: clearance("min_clearance_travelling"),
            min_clearance_docking_m: clearance("min_clearance_docking"),
        }
    }
}

/// The figures of the runs (pure): spreads over the completed runs.
pub fn aggregate(mission: &str, runs: &[RunFigures], files: Vec<PathBuf>) -> Bench {
    let done: Vec<&RunFigures> = runs.iter().filter(|s| s.completed).collect();
    let over = |f: fn(&RunFigures) -> Option<f64>| Spread::of(done.iter().map(|s| f(s)));
    Bench {
        mission: mission.to_string(),
        runs: runs.len(),
        completed: done.len(),
        collisions_total: runs.iter().map(|s| s.collisions).sum(),
        lower_bound_s: runs.iter().find_map(|s| s.lower_bound_s),
        kinematic_bound_s: runs.iter().find_map(|s| s.kinematic_bound_s),
        mission_time_s: over(|s| s.mission_time_s),
        time_ratio: over(|s| s.time_ratio),
        kinematic_ratio: over(|s| s.kinematic_ratio),
        pallet_error_m: over(|s| s.pallet_error_m),
        pallet_error_rad: over(|s| s.pallet_error_rad),
        min_clearance_m: over(|s| s.min_clearance_m),
        min_clearance_travelling_m: over(|s| s.min_clearance_travelling_m),
        min_clearance_docking_m: over(|s| s.min_clearance_docking_m),
        burners: 0,
        bridge: BridgeCycles::default(),
        summaries: files,
    }
}

/// The bench as a table.
pub fn table(b: &Bench) -> String {
    let mut out = format!(
        "bench `{}`: {}/{} runs completed, {} collisions; lower bound {}, with acceleration and docking {}\n",
        b.mission,
        b.completed,
        b.runs,
        b.collisions_total,
        b.lower_bound_s.map_or("-".into(), |v| format!("{v:.1} s")),
        b.kinematic_bound_s
            .map_or("-".into(), |v| format!("{v:.1} s")),
    );
    out.push_str(&format!(
        "  {:<28}{:>10}{:>10}{:>10}\n",
        "figure", "min", "median", "max"
    ));
    let rows: [(&str, Option<Spread>, f64, usize); 9] = [
        ("mission time, s", b.mission_time_s, 1.0, 1),
        ("ratio to lower bound", b.time_ratio, 1.0, 2),
        ("ratio to 2nd bound", b.kinematic_ratio, 1.0, 2),
        ("pallet error, mm", b.pallet_error_m, 1e3, 1),
        (
            "pallet error, deg",
            b.pallet_error_rad,
            180.0 / std::f64::consts::PI,
            2,
        ),
        ("min clearance, m", b.min_clearance_m, 1.0, 3),
        ("  travelling, m", b.min_clearance_travelling_m, 1.0, 3),
        ("  docking, m", b.min_clearance_docking_m, 1.0, 3),
        ("", None, 1.0, 0),
    ];
    for (name, s, k, d) in rows.iter().filter(|r| !r.0.is_empty()) {
        let cell = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.d$}", v * k));
        out.push_str(&format!(
            "  {name:<28}{:>10}{:>10}{:>10}\n",
            cell(s.map(|s| s.min)),
            cell(s.map(|s| s.median)),
            cell(s.map(|s| s.max))
        ));
    }
    let ms = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2} ms"));
    out.push_str(&format!(
        "  bridge cycle ({} busy loops beside): p50 {}, p99 {}, max {} over {} cycles; {} PLC watchdog trips\n",
        b.burners,
        ms(b.bridge.p50_ms),
        ms(b.bridge.p99_ms),
        ms(b.bridge.max_ms),
        b.bridge.cycles,
        b.bridge.watchdog_trips
    ));
    out
}

/// The output folder of a campaign of runs of `mission` (`out`, else
/// `<root>/<mission file's stem>`), made.
pub fn out_dir(mission: &Path, out: Option<&Path>, root: &str) -> Result<PathBuf> {
    let stem = mission
        .file_stem()
        .map_or("mission".into(), |s| s.to_string_lossy().into_owned());
    let out = out.map_or_else(|| PathBuf::from(root).join(&stem), Path::to_path_buf);
    std::fs::create_dir_all(&out).with_context(|| format!("create {}", out.display()))?;
    Ok(out)
}

/// The `FORKMESH_SET` entries of one run of a campaign: the operator's own
/// first, then the run's device links in `devices`.
pub fn run_overrides(devices: &Path) -> Vec<String> {
    let mut set = shared::config::device_overrides(devices);
    if let Ok(user) = std::env::var(shared::config::SET_ENV)
        && !user.is_empty()
    {
        set.insert(0, user);
    }
    set
}

/// Run the bench: the runs, then the table on stdout and the JSON beside
/// the runs' summaries. Fails unless every run completed.
pub fn run(args: BenchArgs) -> Result<()> {
    shared::logging::init("bench");
    let mission = shared::config::Mission::load(&args.mission)?;
    let out = out_dir(&args.mission, args.out.as_deref(), "target/forkmesh/bench")?;
    let exe = std::env::current_exe().context("the forkmesh binary")?;
    let sensors = match args.sensors {
        SensorProfile::Paper => "paper",
        SensorProfile::Fast => "fast",
        SensorProfile::Config => "config",
    };
    let (mut runs, mut files, mut reads) = (Vec::new(), Vec::new(), Vec::new());
    for k in 1..=args.runs {
        let file = out.join(format!("run-{k}.json"));
        let _ = std::fs::remove_file(&file);
        let prefix = format!("fm_b{}r{k}_", std::process::id());
        let devices = std::env::temp_dir().join(format!("{prefix}devices"));
        let overrides = run_overrides(&devices);
        eprintln!("bench `{}`: run {k}/{}", mission.name, args.runs);
        let peer = latency::peer::Peer::current_exe()?;
        let _burners = (0..args.burners)
            .map(|_| peer.spawn("burn", &[]))
            .collect::<Result<Vec<_>>>()?;
        let mut up = Command::new(&exe)
            .args(["up", "--sim", "--mission"])
            .arg(&args.mission)
            .arg("--summary")
            .arg(&file)
            .arg("--svg")
            .arg(out.join(format!("run-{k}.svg")))
            .args(["--sensors", sensors, "--timeout-s"])
            .arg(args.timeout_s.to_string())
            .env(shared::ipc::PREFIX_ENV, &prefix)
            .env(shared::config::SET_ENV, overrides.join(";"))
            .env(
                shared::logging::LOG_DIR_ENV,
                out.join(format!("run-{k}-logs")),
            )
            .spawn()
            .context("start `forkmesh up`")?;
        let domain = shared::ipc::Domain {
            prefix: prefix.clone(),
        };
        let (status, run_reads) = watch_bridge(&mut up, &domain)?;
        reads.push(run_reads);
        // The mesh left its domain's files while the bench's observer was
        // still a node of it; that node is gone now.
        shared::lock::remove_domain(&domain);
        let _ = std::fs::remove_dir_all(&devices);
        let summary = read_summary(&file)
            .with_context(|| format!("run {k} (exit {status}) left no summary"))?;
        runs.push(summary);
        files.push(file);
    }
    let mut bench = aggregate(&mission.name, &runs, files);
    bench.burners = args.burners;
    bench.bridge = BridgeCycles::of(&reads);
    let json = out.join("bench.json");
    std::fs::write(&json, serde_json::to_string_pretty(&bench)?)
        .with_context(|| format!("write {}", json.display()))?;
    print!("{}", table(&bench));
    println!("  json {}", json.display());
    if bench.completed < bench.runs {
        bail!(
            "{} of {} runs did not complete",
            bench.runs - bench.completed,
            bench.runs
        );
    }
    Ok(())
}

/// Wait for `up` to end, meanwhile taking every resource/vehicle sample of
/// its domain (the bridge publishes one per input read, 50 Hz; a 2 ms poll
/// sees each): their stamps and tripped bits, in order.
fn watch_bridge(
    up: &mut std::process::Child,
    domain: &shared::ipc::Domain,
) -> Result<(std::process::ExitStatus, Vec<(u64, bool)>)> {
    let observer = shared::ipc::Mesh::open("bench", domain)?;
    let vehicle = observer.poller(shared::topics::VEHICLE)?;
    let mut reads = Vec::new();
    let status = loop {
        if let Some(status) = up.try_wait().context("wait for `forkmesh up`")? {
            break status;
        }
        for v in vehicle.drain()? {
            reads.push((v.stamp_ns, v.watchdog_tripped));
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    };
    Ok((status, reads))
}

fn read_summary(file: &Path) -> Result<RunFigures> {
    let text = std::fs::read_to_string(file).with_context(|| format!("read {}", file.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("parse {}", file.display()))?;
    Ok(RunFigures::from_json(&v))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bridge_cycles_are_taken_within_each_run_and_trips_are_rising_edges() {
        const MS: u64 = 1_000_000;
        let run1: Vec<(u64, bool)> = (0..101).map(|i| (i * 20 * MS, false)).collect();
        // A second run much later, with one late read (the reads after it
        // keep the period from it) and one trip over two reads.
        let mut run2: Vec<(u64, bool)> = (0..10)
            .map(|i| (10_000 * MS + i * 20 * MS, false))
            .collect();
        for r in &mut run2[5..] {
            r.0 += 30 * MS;
        }
        for r in &mut run2[6..8] {
            r.1 = true;
        }
        let c = BridgeCycles::of(&[run1, run2]);
        assert_eq!(c.cycles, 100 + 9, "the gap between runs is no cycle");
        assert_eq!(c.p50_ms, Some(20.0));
        assert_eq!(c.max_ms, Some(50.0));
        assert_eq!(c.watchdog_trips, 1);
        assert_eq!(BridgeCycles::of(&[]).p99_ms, None);
    }

    #[test]
    fn spread_is_min_median_max_of_the_figures_there_are() {
        let s = Spread::of([Some(3.0), None, Some(1.0), Some(2.0)]).unwrap();
        assert_eq!((s.min, s.median, s.max, s.n), (1.0, 2.0, 3.0, 3));
        let s = Spread::of([Some(4.0), Some(1.0)]).unwrap();
        assert_eq!(s.median, 2.5);
        assert_eq!(Spread::of([None, Some(f64::NAN)]), None);
    }

    #[test]
    fn the_runs_figures_come_from_their_summaries_and_only_completed_runs_count() {
        let run = |done: bool, t: f64, clear: f64| {
            RunFigures::from_json(&serde_json::json!({
                "completed": done, "collisions": u32::from(!done),
                "lower_bound_time_s": 68.0, "kinematic_bound_time_s": 80.0,
                "mission_time_s": t, "time_ratio": t / 68.0, "kinematic_ratio": t / 80.0,
                "pallet_position_error_m": 0.004, "min_clearance_m": clear,
                "min_clearance_travelling": { "m": clear + 0.1 },
                "min_clearance_docking": null,
                "tasks": [{ "heading_error_rad": 0.001 }, { "heading_error_rad": 0.003 }],
            }))
        };
        let runs = [
            run(true, 200.0, 0.2),
            run(false, 50.0, 0.0),
            run(true, 100.0, 0.3),
        ];
        assert_eq!(runs[0].pallet_error_rad, Some(0.003));
        let b = aggregate("paper", &runs, Vec::new());
        assert_eq!((b.runs, b.completed, b.collisions_total), (3, 2, 1));
        let t = b.mission_time_s.unwrap();
        assert_eq!((t.min, t.median, t.max), (100.0, 150.0, 200.0));
        assert_eq!(b.min_clearance_m.unwrap().min, 0.2);
        assert!((b.min_clearance_travelling_m.unwrap().max - 0.4).abs() < 1e-12);
        assert_eq!(b.min_clearance_docking_m, None);
        assert_eq!(b.kinematic_bound_s, Some(80.0));
        let text = table(&b);
        assert!(
            text.contains("2/3 runs completed") && text.contains("150.0"),
            "{text}"
        );
    }
}
