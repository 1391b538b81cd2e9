//! The chaos campaign's fault schedule: pure and seeded, so a seed names a
//! campaign exactly (`forkmesh chaos --seed S --schedule-only` prints it).
//!
//! A run's faults are spread over its window, one per slot of equal width,
//! at a random moment inside the slot's first 60 %, lasting at most 35 % of
//! a slot: faults never overlap, and each leaves time to recover before the
//! next.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::Serialize;

/// What the campaign does to the vehicle.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// SIGKILL of a process.
    Kill,
    /// SIGSTOP of a process, SIGCONT after `for_s` (past its heartbeat
    /// deadline the supervisor kills and restarts it).
    Stop,
    /// The supervisor SIGSTOPped for `for_s` while a child is SIGKILLed, then
    /// SIGCONT: the death is found only when the supervisor runs again.
    Freeze,
    /// The simulator's serial line of a device goes silent for `for_s`.
    LineSilent,
    /// The simulator's serial line of a device garbles a share of its replies.
    LineCorrupt,
}

impl FaultKind {
    pub const ALL: [Self; 5] = [
        Self::Kill,
        Self::Stop,
        Self::Freeze,
        Self::LineSilent,
        Self::LineCorrupt,
    ];

    pub fn label(self) -> &'static str {
        match self {
            Self::Kill => "kill",
            Self::Stop => "stop",
            Self::Freeze => "freeze",
            Self::LineSilent => "line-silent",
            Self::LineCorrupt => "line-corrupt",
        }
    }

    /// A fault the simulator carries out on a device's line, not a signal.
    pub fn is_line(self) -> bool {
        matches!(self, Self::LineSilent | Self::LineCorrupt)
    }
}

/// The vehicle processes a signal fault may hit: every process of the mesh
/// but the simulator, which is the world (its restart puts the truck back
/// at the map's start) and not a part of the vehicle.
pub const PROCESSES: [&str; 7] = [
    "plc-bridge",
    "nav200",
    "lrf",
    "action",
    "camera",
    "deliberative",
    "sequencer",
];

/// The devices a line fault may hit (vehicle.toml's `sim.faults` names).
pub const DEVICES: [&str; 3] = ["nav200", "lrf", "plc"];

/// One planned fault.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Planned {
    /// Seconds after the mesh was first ready (line faults: after the
    /// simulator started, which is within a second or two of that).
    pub at_s: f64,
    pub kind: FaultKind,
    /// A process (signal faults) or a device (line faults).
    pub target: String,
    /// How long a stop, a freeze or a line fault lasts (0 for a kill).
    pub for_s: f64,
}

/// The plan of one run.
#[derive(Debug, Clone, Copy)]
pub struct Plan<'a> {
    pub seed: u64,
    /// The run's number, 1-based: each run of a campaign has its own faults.
    pub run: u32,
    pub faults: u32,
    pub kinds: &'a [FaultKind],
    /// Faults fall in [start_s, start_s + window_s].
    pub start_s: f64,
    pub window_s: f64,
}

/// The faults of one run, in time order.
pub fn schedule(plan: Plan<'_>) -> Vec<Planned> {
    let kinds: Vec<FaultKind> = if plan.kinds.is_empty() {
        FaultKind::ALL.to_vec()
    } else {
        plan.kinds.to_vec()
    };
    // splitmix64 of the seed and the run, so runs differ and seeds do too.
    let mut z = plan
        .seed
        .wrapping_add(u64::from(plan.run).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    let mut rng = StdRng::seed_from_u64(z ^ (z >> 31));
    let n = plan.faults.max(1);
    let slot = plan.window_s.max(0.0) / f64::from(n);
    (0..plan.faults)
        .map(|i| {
            let kind = kinds[rng.random_range(0..kinds.len())];
            let at_s = plan.start_s + slot * (f64::from(i) + 0.6 * rng.random::<f64>());
            let (target, for_s) = match kind {
                FaultKind::Kill => (PROCESSES[rng.random_range(0..PROCESSES.len())], 0.0),
                FaultKind::Stop | FaultKind::Freeze => (
                    PROCESSES[rng.random_range(0..PROCESSES.len())],
                    round_ms(rng.random_range(0.2..2.0f64).min(0.35 * slot)),
                ),
                FaultKind::LineSilent | FaultKind::LineCorrupt => (
                    DEVICES[rng.random_range(0..DEVICES.len())],
                    round_ms(rng.random_range(0.3..2.0f64).min(0.35 * slot)),
                ),
            };
            Planned {
                at_s: round_ms(at_s),
                kind,
                target: target.to_string(),
                for_s,
            }
        })
        .collect()
}

fn round_ms(s: f64) -> f64 {
    (s * 1000.0).round() / 1000.0
}

/// The simulator's `sim.faults` entry (a `FORKMESH_SET` value) for the line
/// faults of a schedule, `at_s` moved by `sim_offset_s` (the simulator's
/// clock starts before the mesh is ready).
pub fn sim_faults(faults: &[Planned], sim_offset_s: f64) -> Option<String> {
    let entries: Vec<String> = faults
        .iter()
        .filter(|f| f.kind.is_line())
        .map(|f| {
            let kind = match f.kind {
                FaultKind::LineSilent => "silent",
                _ => "corrupt",
            };
            format!(
                "{{ device = \"{}\", kind = \"{kind}\", at_s = {:.3}, for_s = {:.3}, ratio = 0.5 }}",
                f.target,
                f.at_s + sim_offset_s,
                f.for_s
            )
        })
        .collect();
    (!entries.is_empty()).then(|| format!("sim.faults=[{}]", entries.join(", ")))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(seed: u64, run: u32) -> Plan<'static> {
        Plan {
            seed,
            run,
            faults: 40,
            kinds: &[],
            start_s: 5.0,
            window_s: 100.0,
        }
    }

    #[test]
    fn a_seed_gives_the_same_schedule_and_another_seed_or_run_another() {
        assert_eq!(schedule(plan(7, 1)), schedule(plan(7, 1)));
        assert_ne!(schedule(plan(7, 1)), schedule(plan(8, 1)));
        assert_ne!(schedule(plan(7, 1)), schedule(plan(7, 2)));
    }

    #[test]
    fn faults_are_in_order_inside_the_window_and_never_overlap() {
        for seed in 0..50 {
            let s = schedule(plan(seed, 1));
            assert_eq!(s.len(), 40);
            for w in s.windows(2) {
                assert!(w[0].at_s + w[0].for_s < w[1].at_s, "{w:?}");
            }
            assert!(s.iter().all(|f| (5.0..=105.0).contains(&f.at_s)));
            for f in &s {
                match f.kind {
                    FaultKind::Kill => assert_eq!(f.for_s, 0.0),
                    k if k.is_line() => assert!(DEVICES.contains(&f.target.as_str())),
                    _ => assert!(PROCESSES.contains(&f.target.as_str()) && f.for_s >= 0.2),
                }
                assert_ne!(f.target, "sim", "the world is not a vehicle process");
            }
        }
    }

    #[test]
    fn only_the_kinds_asked_for_and_every_kind_over_a_campaign() {
        let kinds = [FaultKind::Kill, FaultKind::Stop];
        let s = schedule(Plan {
            kinds: &kinds,
            ..plan(3, 1)
        });
        assert!(s.iter().all(|f| kinds.contains(&f.kind)));
        let all = schedule(plan(3, 1));
        for k in FaultKind::ALL {
            assert!(all.iter().any(|f| f.kind == k), "{k:?} never drawn");
        }
    }

    #[test]
    fn line_faults_become_the_simulators_fault_table() {
        let faults = vec![
            Planned {
                at_s: 10.0,
                kind: FaultKind::Kill,
                target: "action".into(),
                for_s: 0.0,
            },
            Planned {
                at_s: 20.0,
                kind: FaultKind::LineSilent,
                target: "lrf".into(),
                for_s: 1.5,
            },
        ];
        let set = sim_faults(&faults, 1.25).unwrap();
        assert_eq!(
            set,
            "sim.faults=[{ device = \"lrf\", kind = \"silent\", at_s = 21.250, for_s = 1.500, ratio = 0.5 }]"
        );
        // The value is what the configuration loader parses.
        let (_, value) = set.split_once('=').unwrap();
        let parsed: toml::Table = format!("v = {value}").parse().unwrap();
        assert_eq!(parsed["v"].as_array().unwrap().len(), 1);
        assert!(sim_faults(&faults[..1], 0.0).is_none());
    }
}
