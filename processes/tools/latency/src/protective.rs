//! The protective-stop case of `forkmesh latency`: the action process drives
//! to a configuration goal, one input at a time goes stale, and the truck
//! must come to a standstill. Per input, over several runs: the time from
//! its last fresh sample to standstill, and the metres driven after it went
//! stale (its last fresh sample plus its deadline), from sim/truth.
//!
//! How each goes stale, with no process killed (the supervisor is not what
//! is measured here): the simulator cuts the NAV200's, the URG's or the
//! PLC's line for a while (sim/control), or the tool stops refreshing the
//! action command as a hung sequencer would. A cut PLC line also trips the
//! PLC's own watchdog (200 ms): the figure for the vehicle state is the
//! sooner of the two.

use crate::report::Figures;
use anyhow::Result;
use serde::Serialize;
use shared::clock::now_ns;
use shared::commander::Commander;
use shared::config::VehicleConfig;
use shared::ipc::{Domain, Mesh};
use shared::msg::{ActionCommand, ActionMode, SimControl, sim_control};
use shared::stats::Latency;
use shared::topics;
use std::collections::VecDeque;
use std::fmt::Write as _;
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Serialize)]
pub struct ProtectiveCase {
    pub input: String,
    pub how: String,
    pub deadline_ms: u64,
    pub runs: u32,
    /// The input's last fresh sample -> the true speed is zero.
    pub last_fresh_to_standstill: Figures,
    /// Metres driven after the last fresh sample plus the deadline: median, max.
    pub metres_after_stale_p50: f64,
    pub metres_after_stale_max: f64,
    /// The true speed when the input went stale: min, max.
    pub speed_min_mps: f64,
    pub speed_max_mps: f64,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Input {
    Pose,
    Scan,
    Vehicle,
    Command,
}

/// Every input, `runs` times each, on the mesh of `domain` (ready, at rest).
pub fn measure(domain: &Domain, runs: u32) -> Result<Vec<ProtectiveCase>> {
    let cfg = VehicleConfig::load_default()?;
    let obs = Mesh::open("latency-protective", domain)?;
    let truth = obs.subscriber(topics::SIM_TRUTH)?;
    let poses = obs.subscriber(topics::POSE)?;
    let scans = obs.subscriber(topics::SCAN)?;
    let vehicle = obs.subscriber(topics::VEHICLE)?;
    let commands_seen = obs.subscriber(topics::ACTION_COMMAND)?;
    let control = obs.publisher(topics::SIM_CONTROL)?;
    let commander = Commander::with_defaults(domain)?;
    let mut out = Vec::new();
    let mut seq = 5_000u64;
    let mut control_seq = 0u64;
    let cases = [
        (
            Input::Pose,
            "NAV200 line cut 2.5 s",
            cfg.control.pose_deadline_ms,
        ),
        (
            Input::Scan,
            "URG line cut 2.5 s",
            cfg.control.scan_deadline_ms,
        ),
        (
            Input::Vehicle,
            "PLC line cut 2.5 s (the PLC trips too)",
            cfg.safety.vehicle_deadline_ms,
        ),
        (
            Input::Command,
            "no refresh for 2.5 s (a hung sequencer)",
            cfg.safety.command_deadline_ms,
        ),
    ];
    // At rest first (the previous case's goal is being stopped).
    wait(Duration::from_secs(30), || {
        Ok(truth.latest()?.filter(|s| s.v_mps.abs() < 1e-3))
    })?;
    for (input, how, deadline_ms) in cases {
        let (mut times, mut metres, mut speeds) = (Latency::new(), Vec::new(), Vec::new());
        for run in 0..runs {
            // Drive to a goal 6 m on, ahead and behind in turn (the vehicle
            // stays in its aisle), until at speed (reversing is capped at the
            // rear bumper's speed, 0.43 m/s).
            let here = wait(Duration::from_secs(20), || Ok(truth.latest()?))?;
            let sign = if run % 2 == 0 { 1.0 } else { -1.0 };
            seq += 1;
            commander.send(ActionCommand {
                stamp_ns: now_ns(),
                seq,
                mode: ActionMode::Configuration as u8,
                goal_x_m: here.x_m + sign * 6.0 * here.theta_rad.cos(),
                goal_y_m: here.y_m + sign * 6.0 * here.theta_rad.sin(),
                goal_theta_rad: here.theta_rad,
                v_max_mps: 0.8,
                ..Default::default()
            });
            wait(Duration::from_secs(30), || {
                Ok(truth.latest()?.filter(|s| s.v_mps.abs() > 0.35))
            })?;
            let mut last_fresh = 0u64;
            let fresh = |last: &mut u64| -> Result<()> {
                let stamp = match input {
                    Input::Pose => poses.latest()?.filter(|p| p.valid).map(|p| p.stamp_ns),
                    // A valid scan only: the driver publishes an invalid
                    // one (no ranges) with a fresh stamp when it resyncs,
                    // which the action process does not take.
                    Input::Scan => scans.latest()?.filter(|s| s.is_valid()).map(|s| s.stamp_ns),
                    Input::Vehicle => vehicle.latest()?.map(|v| v.stamp_ns),
                    Input::Command => commands_seen.latest()?.map(|c| c.stamp_ns),
                };
                if let Some(s) = stamp {
                    *last = (*last).max(s);
                }
                Ok(())
            };
            fresh(&mut last_fresh)?;
            match input {
                Input::Command => commander.silence(true),
                _ => {
                    control_seq += 1;
                    control.publish(SimControl {
                        stamp_ns: now_ns(),
                        seq: control_seq,
                        kind: sim_control::CUT,
                        device: match input {
                            Input::Pose => sim_control::NAV200,
                            Input::Scan => sim_control::LRF,
                            _ => sim_control::PLC,
                        },
                        duration_ms: 2500,
                        ..Default::default()
                    })?;
                }
            }
            // Truth until standstill: (stamp, odometer, speed).
            let mut track: VecDeque<(u64, f64, f64)> = VecDeque::new();
            let until = Instant::now() + Duration::from_secs(10);
            let stop = loop {
                fresh(&mut last_fresh)?;
                if let Some(s) = truth.latest()? {
                    track.push_back((s.stamp_ns, s.odometer_m, s.v_mps));
                    if s.v_mps.abs() < 1e-3 {
                        break s;
                    }
                }
                anyhow::ensure!(Instant::now() < until, "no standstill within 10 s ({how})");
                std::thread::sleep(Duration::from_micros(500));
            };
            let stale_at = last_fresh + deadline_ms * 1_000_000;
            let at = |t: u64| {
                track
                    .iter()
                    .rev()
                    .find(|(s, ..)| *s <= t)
                    .or(track.front())
                    .copied()
                    .unwrap_or((0, stop.odometer_m, 0.0))
            };
            times.record_between(last_fresh, stop.stamp_ns);
            metres.push((stop.odometer_m - at(stale_at).1).abs());
            speeds.push(at(stale_at).2.abs().max(at(last_fresh).2.abs()));
            eprintln!(
                "latency: protective: {} {}/{runs}: standstill {:.0} ms after the last fresh sample, {:.3} m after it went stale",
                label(input),
                run + 1,
                stop.stamp_ns.saturating_sub(last_fresh) as f64 / 1e6,
                metres.last().unwrap()
            );
            // Let the input come back, stop the goal, at rest.
            if input == Input::Command {
                commander.silence(false);
            }
            std::thread::sleep(Duration::from_millis(2800));
            seq += 1;
            commander.send(ActionCommand {
                stamp_ns: now_ns(),
                seq,
                ..Default::default()
            });
            wait(Duration::from_secs(30), || {
                Ok(truth.latest()?.filter(|s| s.v_mps.abs() < 1e-3))
            })?;
        }
        metres.sort_by(f64::total_cmp);
        speeds.sort_by(f64::total_cmp);
        out.push(ProtectiveCase {
            input: label(input).into(),
            how: how.into(),
            deadline_ms,
            runs,
            last_fresh_to_standstill: Figures::of(&times),
            metres_after_stale_p50: metres.get(metres.len() / 2).copied().unwrap_or(f64::NAN),
            metres_after_stale_max: metres.last().copied().unwrap_or(f64::NAN),
            speed_min_mps: speeds.first().copied().unwrap_or(f64::NAN),
            speed_max_mps: speeds.last().copied().unwrap_or(f64::NAN),
        });
    }
    Ok(out)
}

fn label(i: Input) -> &'static str {
    match i {
        Input::Pose => "pose",
        Input::Scan => "scan",
        Input::Vehicle => "vehicle",
        Input::Command => "command",
    }
}

fn wait<T>(timeout: Duration, mut f: impl FnMut() -> Result<Option<T>>) -> Result<T> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(v) = f()? {
            return Ok(v);
        }
        anyhow::ensure!(Instant::now() < deadline, "timed out");
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// The cases as a table.
pub fn table(cases: &[ProtectiveCase]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "\nmesh: protective stop, the action driving to a goal, one input stale at a time"
    );
    let _ = writeln!(
        s,
        "  {:<8} {:<42} {:>8} {:>5} {:>10} {:>10} {:>10} {:>10}",
        "input", "how", "deadline", "runs", "p50", "max", "m p50", "m max"
    );
    for c in cases {
        let f = &c.last_fresh_to_standstill;
        let _ = writeln!(
            s,
            "  {:<8} {:<42} {:>6} ms {:>5} {:>7.0} ms {:>7.0} ms {:>9.3} m {:>9.3} m",
            c.input,
            c.how,
            c.deadline_ms,
            c.runs,
            f.p50_ns as f64 / 1e6,
            f.max_ns as f64 / 1e6,
            c.metres_after_stale_p50,
            c.metres_after_stale_max
        );
    }
    let _ = writeln!(
        s,
        "  (time: last fresh sample -> true speed zero; metres: driven after the last fresh sample + its deadline)"
    );
    s
}
