//! config/mesh.toml: the processes the supervisor starts and how it restarts
//! them, after Erlang/OTP (permanent / transient / temporary children, restart
//! intensity per period, rest_for_one), systemd (watchdog heartbeat, start
//! limits) and Kubernetes (readiness apart from liveness, capped exponential
//! back-off that resets after stable running).

use super::{ConfigError, Source, config_dir, overrides_for, positive};
use contracts::topics::ReadyTopic;
use serde::Deserialize;
use std::collections::HashSet;
use std::path::Path;

/// The highest priority mesh.toml may give: 99 is the kernel's own
/// (watchdog, migration threads).
pub const MAX_PRIORITY: u8 = 98;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshConfig {
    pub supervisor: SupervisorConfig,
    #[serde(rename = "process")]
    pub processes: Vec<ProcessSpec>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupervisorConfig {
    /// More than `intensity` restarts within `period_s`: restarts are exhausted
    /// and the mesh goes to a safe stop.
    pub intensity: u32,
    pub period_s: f64,
    /// Back-off before a restart: initial, doubled per recent restart, capped.
    pub backoff_initial_ms: u64,
    pub backoff_max_ms: u64,
    /// A process that ran this long has its back-off reset.
    pub stable_after_s: f64,
    /// A started process must be ready within this, or it counts as failed.
    pub ready_timeout_ms: u64,
    /// The supervisor's own thread under SCHED_FIFO at this priority where
    /// permitted, so that a death is seen and a restart made however busy
    /// the machine is (see [`ProcessSpec::realtime_priority`]).
    #[serde(default)]
    pub realtime_priority: Option<u8>,
    /// Where every process of the mesh writes `<process>.log` (relative to
    /// the folder `forkmesh up` runs in); `forkmesh up --log-dir` and
    /// `$FORKMESH_LOG_DIR` take precedence.
    #[serde(default = "default_log_dir")]
    pub log_dir: std::path::PathBuf,
}

fn default_log_dir() -> std::path::PathBuf {
    "target/forkmesh/logs".into()
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartType {
    /// Always restarted.
    Permanent,
    /// Restarted only after an abnormal exit (a signal or a non-zero code).
    Transient,
    /// Never restarted.
    Temporary,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessSpec {
    pub name: String,
    /// Arguments of the forkmesh executable; default `run <name>`.
    #[serde(default)]
    pub args: Vec<String>,
    pub restart: RestartType,
    /// Started after these (and only once they are ready).
    #[serde(default)]
    pub depends_on: Vec<String>,
    /// When this process restarts, the processes that depend on it restart too.
    #[serde(default)]
    pub rest_for_one: bool,
    /// Ready when the first sample of this topic (e.g. `resource/pose`) is
    /// seen; without it, when the first heartbeat is seen.
    #[serde(default)]
    pub ready_topic: Option<String>,
    /// A running process that has not beaten for this long is hung: killed and
    /// restarted.
    pub heartbeat_deadline_ms: u64,
    /// SIGTERM, then SIGKILL after this.
    pub stop_timeout_ms: u64,
    /// Only started with the simulator (`forkmesh up --sim`).
    #[serde(default)]
    pub sim_only: bool,
    /// Only started with a recording (`forkmesh up --record FILE`), which
    /// adds `-o FILE` to its `args`.
    #[serde(default)]
    pub record_only: bool,
    /// Only started on a vehicle of a fleet (`forkmesh up --fleet`): the
    /// fleet link, whose orders come from the fleet manager.
    #[serde(default)]
    pub fleet_only: bool,
    /// Run under SCHED_FIFO at this priority (1-99) where permitted (root,
    /// CAP_SYS_NICE, or systemd's CPUSchedulingPolicy / LimitRTPRIO); where
    /// not, at normal priority with a log line that says so.
    #[serde(default)]
    pub realtime_priority: Option<u8>,
    /// Lock the process's memory (mlockall) so that a page fault never
    /// delays its cycle; refused (RLIMIT_MEMLOCK) with a log line.
    #[serde(default)]
    pub lock_memory: bool,
}

impl ProcessSpec {
    pub fn argv(&self) -> Vec<String> {
        if self.args.is_empty() {
            vec!["run".into(), self.name.clone()]
        } else {
            self.args.clone()
        }
    }
}

impl MeshConfig {
    pub fn load_default() -> Result<Self, ConfigError> {
        Self::load(&config_dir().join("mesh.toml"))
    }

    pub fn load(file: &Path) -> Result<Self, ConfigError> {
        let src = Source::read(file)?;
        let cfg: Self = src.parse(&overrides_for("mesh")?)?;
        cfg.validate(&src)?;
        Ok(cfg)
    }

    pub fn validate(&self, src: &Source) -> Result<(), ConfigError> {
        use super::{Bounds::*, MAX_MS};
        let s = &self.supervisor;
        src.check_bounds(&[
            (
                "supervisor.intensity",
                s.intensity.into(),
                Positive(10_000.0),
            ),
            ("supervisor.period_s", s.period_s, Positive(86_400.0)),
            (
                "supervisor.backoff_initial_ms",
                s.backoff_initial_ms as f64,
                Positive(MAX_MS),
            ),
            (
                "supervisor.backoff_max_ms",
                s.backoff_max_ms as f64,
                Positive(MAX_MS),
            ),
            (
                "supervisor.stable_after_s",
                s.stable_after_s,
                Positive(86_400.0),
            ),
            (
                "supervisor.ready_timeout_ms",
                s.ready_timeout_ms as f64,
                Positive(MAX_MS),
            ),
        ])?;
        if s.log_dir.as_os_str().is_empty() {
            return Err(src.invalid("supervisor.log_dir", "must name a folder"));
        }
        if s.intensity == 0 {
            return Err(src.invalid("supervisor.intensity", "must allow at least one restart"));
        }
        if !positive(s.period_s) {
            return Err(src.invalid("supervisor.period_s", "must be positive"));
        }
        if s.backoff_initial_ms == 0 || s.backoff_max_ms < s.backoff_initial_ms {
            return Err(src.invalid(
                "supervisor.backoff_max_ms",
                "needs 0 < backoff_initial_ms <= backoff_max_ms",
            ));
        }
        if !positive(s.stable_after_s) {
            return Err(src.invalid("supervisor.stable_after_s", "must be positive"));
        }
        if let Some(prio) = s.realtime_priority
            && !(1..=MAX_PRIORITY).contains(&prio)
        {
            return Err(src.invalid(
                "supervisor.realtime_priority",
                format!("{prio}: SCHED_FIFO priorities are 1-{}", MAX_PRIORITY),
            ));
        }
        let mut seen = HashSet::new();
        for (i, p) in self.processes.iter().enumerate() {
            let bad = |key: &str, reason: String| src.invalid_in_array("process", i, key, reason);
            if p.name.is_empty()
                || !p
                    .name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
            {
                return Err(bad(
                    "name",
                    format!("`{}`: use letters, digits, - and _", p.name),
                ));
            }
            for d in &p.depends_on {
                if !seen.contains(d.as_str()) {
                    return Err(bad(
                        "depends_on",
                        format!("`{d}` must be declared before `{}`", p.name),
                    ));
                }
            }
            if !seen.insert(p.name.as_str()) {
                return Err(bad("name", format!("`{}` is declared twice", p.name)));
            }
            if let Some(t) = &p.ready_topic
                && ReadyTopic::parse(t).is_none()
            {
                return Err(bad(
                    "ready_topic",
                    format!("`{t}` is not one of {:?}", ReadyTopic::config_names()),
                ));
            }
            if !(200..=MAX_MS as u64).contains(&p.heartbeat_deadline_ms) {
                return Err(bad(
                    "heartbeat_deadline_ms",
                    "must be 200 ms (heartbeats come every 100 ms) to one hour".into(),
                ));
            }
            if !(1..=MAX_MS as u64).contains(&p.stop_timeout_ms) {
                return Err(bad("stop_timeout_ms", "must be 1 ms to one hour".into()));
            }
            if p.record_only && p.args.first().map(String::as_str) != Some("record") {
                return Err(bad(
                    "args",
                    format!(
                        "`{}` is record_only: its args must start with `record` (the file is added as -o FILE)",
                        p.name
                    ),
                ));
            }
            if let Some(prio) = p.realtime_priority
                && !(1..=MAX_PRIORITY).contains(&prio)
            {
                return Err(bad(
                    "realtime_priority",
                    format!(
                        "{prio}: SCHED_FIFO priorities are 1-{} (the kernel's own threads use 99)",
                        MAX_PRIORITY
                    ),
                ));
            }
        }
        Ok(())
    }

    pub fn process(&self, name: &str) -> Option<&ProcessSpec> {
        self.processes.iter().find(|p| p.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<MeshConfig, ConfigError> {
        let src = Source::from_text(Path::new("mesh.toml"), text);
        let cfg: MeshConfig = src.parse(&[])?;
        cfg.validate(&src)?;
        Ok(cfg)
    }

    const HEAD: &str = "[supervisor]\nintensity = 5\nperiod_s = 60.0\nbackoff_initial_ms = 100\nbackoff_max_ms = 2000\nstable_after_s = 10.0\nready_timeout_ms = 5000\n";

    #[test]
    fn a_record_only_process_must_run_the_recorder() {
        let proc = "[[process]]\nname = \"rec\"\nrestart = \"permanent\"\nrecord_only = true\nheartbeat_deadline_ms = 1000\nstop_timeout_ms = 3000\n";
        let e = parse(&format!("{HEAD}{proc}")).unwrap_err().to_string();
        assert!(e.contains("process[0].args") || e.contains("args"), "{e}");
        assert!(e.contains("record_only"), "{e}");
        let ok = parse(&format!("{HEAD}{proc}args = [\"record\", \"--segment\"]\n")).unwrap();
        assert!(ok.processes[0].record_only);
    }

    #[test]
    fn the_shipped_mesh_loads() {
        let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/mesh.toml");
        let cfg = MeshConfig::load(&file).unwrap();
        assert!(cfg.process("plc-bridge").is_some());
    }

    #[test]
    fn a_dependency_declared_later_is_refused_with_its_line() {
        let text = format!(
            "{HEAD}[[process]]\nname = \"a\"\nrestart = \"permanent\"\ndepends_on = [\"b\"]\nheartbeat_deadline_ms = 1000\nstop_timeout_ms = 1000\n"
        );
        let e = parse(&text).unwrap_err().to_string();
        assert!(
            e.contains("mesh.toml:11") && e.contains("process[0].depends_on"),
            "{e}"
        );
    }

    #[test]
    fn bad_restart_type_and_unknown_key_are_refused() {
        let text = format!(
            "{HEAD}[[process]]\nname = \"a\"\nrestart = \"sometimes\"\nheartbeat_deadline_ms = 1000\nstop_timeout_ms = 1000\n"
        );
        assert!(parse(&text).unwrap_err().to_string().contains("sometimes"));
        let text = format!(
            "{HEAD}[[process]]\nname = \"a\"\nrestart = \"permanent\"\nheartbeat_deadline_ms = 1000\nstop_timeout_ms = 1000\nretries = 3\n"
        );
        assert!(parse(&text).unwrap_err().to_string().contains("retries"));
    }

    #[test]
    fn durations_must_be_positive_and_at_most_an_hour() {
        let process = "[[process]]\nname = \"a\"\nrestart = \"permanent\"\nheartbeat_deadline_ms = 1000\nstop_timeout_ms = 1000\n";
        let e = parse(&format!(
            "{}{process}",
            HEAD.replace("period_s = 60.0", "period_s = inf")
        ))
        .unwrap_err()
        .to_string();
        assert_eq!(
            e,
            "mesh.toml:3: key `supervisor.period_s`: must be a number in (0, 86400], is inf"
        );
        let e = parse(&format!(
            "{HEAD}{}",
            process.replace(
                "heartbeat_deadline_ms = 1000",
                "heartbeat_deadline_ms = 9223372036854775807"
            )
        ))
        .unwrap_err()
        .to_string();
        assert!(e.contains("process[0].heartbeat_deadline_ms"), "{e}");
    }

    #[test]
    fn unknown_ready_topic_names_the_key() {
        let text = format!(
            "{HEAD}[[process]]\nname = \"a\"\nrestart = \"transient\"\nready_topic = \"resource/nope\"\nheartbeat_deadline_ms = 1000\nstop_timeout_ms = 1000\n"
        );
        assert!(
            parse(&text)
                .unwrap_err()
                .to_string()
                .contains("process[0].ready_topic")
        );
    }
}
