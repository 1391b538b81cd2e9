//! Reflexive layer, motor control: the PLC bridge. Subscribes
//! reflexive/motor_command, writes set-points and a changing heartbeat to the
//! PLC over Modbus RTU every cycle (50-100 Hz), reads its input registers and
//! publishes resource/vehicle. What it writes and publishes is decided by
//! [`core::BridgeCore`], with no I/O: [`guard`] (zero on a stale command,
//! clamped to the limits, non-finite values refused) and [`arming`] (read
//! before the first write, never reset a safety latch on its own, zero after a
//! re-arm until a newer command). This file is the shell: the serial line,
//! the ports and the cycle's timing.

pub mod arming;
pub mod core;
pub mod guard;
pub mod link;

use crate::core::BridgeCore;
use anyhow::{Result, bail};
use codecs::plc::FrameCollector;
use shared::clock::now_ns;
use shared::config::VehicleConfig;
use shared::ipc::{Domain, Mesh, Poll, Pub, Sub};
use shared::msg::{MotorCommand, SupervisorStatus, VehicleState};
use shared::serial::{Line, PortSpec};
use shared::topics;
use std::time::{Duration, Instant};

pub fn run(cfg: &VehicleConfig, domain: &Domain) -> Result<()> {
    let mesh = Mesh::open("plc-bridge", domain)?;
    let commands = mesh.subscriber(topics::MOTOR_COMMAND)?;
    let vehicle = mesh.publisher(topics::VEHICLE)?;
    let supervisor = mesh.poller(topics::SUPERVISOR_STATUS)?;
    let spec = PortSpec::from_config(&cfg.serial.plc);
    let mut core = BridgeCore::new(cfg);
    let ports = Ports {
        mesh: &mesh,
        commands: &commands,
        vehicle: &vehicle,
        supervisor: &supervisor,
    };
    while mesh.running() {
        let Some(mut line) = Line::open_with_backoff(&spec, |d| mesh.sleep(d)) else {
            break;
        };
        match session(cfg, &mut core, &ports, &mut line) {
            Ok(()) => break,
            Err(e) => {
                tracing::warn!("PLC link: {e:#}; reopening");
                if !mesh.sleep(Duration::from_millis(200)) {
                    break;
                }
            }
        }
    }
    Ok(())
}

struct Ports<'a> {
    mesh: &'a Mesh,
    commands: &'a Sub<MotorCommand>,
    vehicle: &'a Pub<VehicleState>,
    supervisor: &'a Poll<SupervisorStatus>,
}

/// One serial session: until the line fails (an error) or the process is
/// asked to stop (Ok).
fn session(
    cfg: &VehicleConfig,
    core: &mut BridgeCore,
    ports: &Ports,
    line: &mut Line,
) -> Result<()> {
    let period = Duration::from_secs_f64(1.0 / cfg.bridge.rate_hz);
    let timeout = Duration::from_millis(cfg.bridge.response_timeout_ms);
    let mut collector = FrameCollector::for_responses();
    let mut failures = 0u32;
    let mut next_cycle = Instant::now();
    core.new_session();
    while ports.mesh.running() {
        // A new command is written at once (latency); the cycle writes the
        // heartbeat and reads the inputs whether or not commands come.
        let refused = ports.commands.refused();
        let fresh = ports.commands.latest()?;
        if ports.commands.refused() != refused {
            core.on_refused(ports.commands.refused());
        }
        let new_command = fresh.is_some();
        if let Some(c) = fresh {
            core.on_command(c);
        }
        let cycle_due = Instant::now() >= next_cycle;
        if cycle_due || new_command {
            if let Some(s) = ports.supervisor.latest()? {
                core.on_supervisor(&s);
            }
            let cycle = core.cycle(now_ns());
            let result = link::transact(line, &mut collector, timeout, core, &cycle, cycle_due);
            match result {
                Ok(inputs) => {
                    failures = 0;
                    if let Some((inputs, stamp_ns)) = inputs {
                        ports
                            .vehicle
                            .publish(core.on_inputs(&inputs, stamp_ns, &cycle))?;
                    }
                }
                Err(e) => {
                    core.on_link_error();
                    failures += 1;
                    tracing::debug!("PLC: {e:#}");
                    // About a second without answers: the link is gone.
                    if f64::from(failures) > 2.0 * cfg.bridge.rate_hz {
                        bail!("no answer from the PLC for {failures} transactions");
                    }
                }
            }
        }
        if cycle_due {
            next_cycle += period;
            if next_cycle < Instant::now() {
                next_cycle = Instant::now() + period;
            }
        }
        let wait = next_cycle.saturating_duration_since(Instant::now());
        ports.commands.wait_event(wait);
    }
    Ok(())
}
