//! `forkmesh status`: the supervisor's table of a running mesh (pid, state,
//! uptime, restarts, last exit, heartbeat age) and the topic rates, measured
//! here for one second; `--json` for machines.

use anyhow::{Result, bail};
use shared::clock::now_ns;
use shared::ipc::Mesh;
use shared::msg::ProcState;
use shared::topics;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct StatusArgs {
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn status(args: StatusArgs) -> Result<()> {
    let (_cfg, domain) = crate::load()?;
    let mesh = Mesh::open("status", &domain)?;
    let sup = mesh.subscriber(topics::SUPERVISOR_STATUS)?;
    let (pose, scan) = (
        mesh.subscriber(topics::POSE)?,
        mesh.subscriber(topics::SCAN)?,
    );
    let (vehicle, command) = (
        mesh.subscriber(topics::VEHICLE)?,
        mesh.subscriber(topics::MOTOR_COMMAND)?,
    );
    let mut counts = [0u32; 4];
    let mut last = None;
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(1) && mesh.running() {
        last = sup.latest()?.or(last);
        counts[0] += pose.latest()?.is_some() as u32;
        counts[1] += scan.latest()?.is_some() as u32;
        counts[2] += vehicle.latest()?.is_some() as u32;
        counts[3] += command.latest()?.is_some() as u32;
        std::thread::sleep(Duration::from_millis(2));
    }
    let Some(s) = last.filter(|s| now_ns().saturating_sub(s.stamp_ns) < 2_000_000_000) else {
        bail!("no supervisor is running in domain {}", domain.prefix);
    };
    let secs = start.elapsed().as_secs_f64();
    let rates: Vec<(&str, f64)> = [
        "resource/pose",
        "resource/scan",
        "resource/vehicle",
        "reflexive/motor_command",
    ]
    .into_iter()
    .zip(counts.iter().map(|&c| c as f64 / secs))
    .collect();
    let now = now_ns();
    if args.json {
        let rows: Vec<serde_json::Value> = s
            .rows()
            .iter()
            .map(|r| {
                serde_json::json!({
                    "name": r.name(), "pid": r.pid, "state": ProcState::label_of(r.state), "ready": r.ready,
                    "uptime_s": if r.started_ns > 0 { (now.saturating_sub(r.started_ns)) as f64 * 1e-9 } else { 0.0 },
                    "restarts": r.restarts, "last_exit_code": r.last_exit_code, "last_signal": r.last_signal,
                    "heartbeat_age_ms": if r.heartbeat_age_ms == u32::MAX { None } else { Some(r.heartbeat_age_ms) },
                    "last_downtime_ms": r.last_downtime_ms,
                })
            })
            .collect();
        let topics: serde_json::Map<String, serde_json::Value> = rates
            .iter()
            .map(|(n, r)| (n.to_string(), serde_json::json!(r)))
            .collect();
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "domain": domain.prefix, "supervisor_pid": s.supervisor_pid, "safe_stop": s.safe_stop,
                "reason": s.reason(), "total_restarts": s.total_restarts, "processes": rows, "topic_rates_hz": topics,
            }))?
        );
        return Ok(());
    }
    println!(
        "domain {}  supervisor pid {}  restarts {}",
        domain.prefix, s.supervisor_pid, s.total_restarts
    );
    if s.safe_stop {
        println!("SAFE STOP: {}", s.reason());
    }
    println!(
        "{:<12} {:>7} {:<12} {:>9} {:>8} {:<14} {:>10}",
        "process", "pid", "state", "uptime", "restarts", "last exit", "heartbeat"
    );
    for r in s.rows() {
        let uptime = if r.started_ns > 0 {
            format!("{:.1} s", now.saturating_sub(r.started_ns) as f64 * 1e-9)
        } else {
            "-".into()
        };
        let exit = match (r.last_exit_code, r.last_signal) {
            (-1, sig) if sig > 0 => format!("signal {sig}"),
            (0, 0) if r.restarts == 0 => "-".into(),
            (code, _) => format!("code {code}"),
        };
        let hb = if r.heartbeat_age_ms == u32::MAX {
            "-".into()
        } else {
            format!("{} ms", r.heartbeat_age_ms)
        };
        println!(
            "{:<12} {:>7} {:<12} {:>9} {:>8} {:<14} {:>10}",
            r.name(),
            if r.pid > 0 {
                r.pid.to_string()
            } else {
                "-".into()
            },
            ProcState::label_of(r.state),
            uptime,
            r.restarts,
            exit,
            hb
        );
    }
    println!();
    for (n, r) in rates {
        println!("{n:<26} {r:6.1} Hz");
    }
    Ok(())
}
