//! Reflexive layer, motor control: the PLC bridge. Subscribes
//! reflexive/motor_command, writes set-points and a changing heartbeat to the
//! PLC over Modbus RTU every cycle (50-100 Hz), reads its input registers and
//! publishes resource/vehicle. What it writes is decided by [`guard`]: zero on a
//! stale command, clamped to the limits, non-finite values refused; and by
//! [`arming`]: read before the first write, never reset a safety latch on its
//! own, zero after a re-arm until a newer command.

pub mod arming;
pub mod guard;

use anyhow::{Result, bail};
use arming::Arming;
use guard::Guard;
use shared::clock::now_ns;
use shared::config::VehicleConfig;
use shared::ipc::{Domain, Mesh, Poll, Pub, Sub};
use shared::msg::{MotorCommand, SupervisorStatus, VehicleState};
use shared::protocol::plc::{self, FrameCollector, Holding, Inputs, control, status};
use shared::serial::{Line, PortSpec};
use shared::topics;
use std::time::{Duration, Instant};

/// Samples in the speed window (5 cycles: 100 ms at 50 Hz).
const SPEED_WINDOW: usize = 5;

pub fn run(cfg: &VehicleConfig, domain: &Domain) -> Result<()> {
    let mesh = Mesh::open("plc-bridge", domain)?;
    let commands = mesh.subscriber(topics::MOTOR_COMMAND)?;
    let vehicle = mesh.publisher(topics::VEHICLE)?;
    let supervisor = mesh.poller(topics::SUPERVISOR_STATUS)?;
    let spec = PortSpec::from_config(&cfg.serial.plc);
    let mut bridge = Bridge::new(cfg);
    while mesh.running() {
        let Some(mut line) = Line::open_with_backoff(&spec, |d| mesh.sleep(d)) else {
            break;
        };
        match bridge.session(&mesh, &mut line, &commands, &vehicle, &supervisor) {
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

struct Bridge {
    cfg: VehicleConfig,
    guard: Guard,
    heartbeat: u16,
    commands: guard::Selector,
    seq: u64,
    link_errors: u32,
    /// Fault resets and the hold after a re-arm.
    arming: Arming,
    /// Recent (traction ticks, stamp) pairs: speed is taken over this window.
    history: std::collections::VecDeque<(i32, u64)>,
    fork_m: f64,
    /// The supervisor declared a safe stop.
    safe_stop: bool,
    /// The last command written: (seq, stamp, source stamp, written).
    written: Option<(u64, u64, u64, u64)>,
    /// The PLC's status word at the previous read.
    last_status: Option<u16>,
    /// Motor commands the port refused as malformed (shared::validate).
    port_refused: u32,
}

impl Bridge {
    fn new(cfg: &VehicleConfig) -> Self {
        Self {
            cfg: cfg.clone(),
            guard: Guard::new(cfg.bridge.command_deadline_ms),
            heartbeat: 0,
            commands: guard::Selector::default(),
            seq: 0,
            link_errors: 0,
            arming: Arming::default(),
            history: std::collections::VecDeque::new(),
            fork_m: 0.0,
            safe_stop: false,
            written: None,
            last_status: None,
            port_refused: 0,
        }
    }

    fn session(
        &mut self,
        mesh: &Mesh,
        line: &mut Line,
        commands: &Sub<MotorCommand>,
        vehicle: &Pub<VehicleState>,
        supervisor: &Poll<SupervisorStatus>,
    ) -> Result<()> {
        let period = Duration::from_secs_f64(1.0 / self.cfg.bridge.rate_hz);
        let mut collector = FrameCollector::for_responses();
        let mut failures = 0u32;
        let mut next_cycle = Instant::now();
        // Read before the first write: a latch set while no bridge ran must
        // be known before anything is written.
        self.arming = Arming::default();
        while mesh.running() {
            // A new command is written at once (latency); the cycle writes the
            // heartbeat and reads the inputs whether or not commands come.
            let refused = commands.refused();
            let fresh = commands.latest()?;
            if commands.refused() != refused {
                // A malformed command (refused by the port): hold at once, as
                // the guard does for a NaN one, rather than go on with the
                // last good command until its deadline.
                self.commands = guard::Selector::default();
                self.port_refused = commands.refused().min(u32::MAX.into()) as u32;
            }
            let new_command = fresh.is_some();
            if let Some(c) = fresh {
                self.commands.offer(c);
            }
            let cycle_due = Instant::now() >= next_cycle;
            if cycle_due || new_command {
                let (d, write) = self.decide(supervisor)?;
                let holding = self.holding(&d);
                let wrote = if write {
                    self.write(line, &mut collector, &holding).map(Some)
                } else {
                    Ok(None)
                };
                let result = wrote.and_then(|written| {
                    let Some(written_ns) = written else {
                        return self.read(line, &mut collector).map(Some);
                    };
                    // The first write of a command is its latency; the cycle
                    // writes it again with the next heartbeat.
                    if d.live
                        && let Some(c) = self.commands.select(now_ns(), self.guard.deadline_ns)
                        && self.written.is_none_or(|w| w.0 != c.seq)
                    {
                        self.written = Some((c.seq, c.stamp_ns, c.source_stamp_ns, written_ns));
                    }
                    if cycle_due {
                        self.read(line, &mut collector).map(Some)
                    } else {
                        Ok(None)
                    }
                });
                match result {
                    Ok(inputs) => {
                        failures = 0;
                        if let Some((inputs, stamp_ns)) = inputs {
                            self.observe(&inputs);
                            let state = self.state(&inputs, stamp_ns, &d);
                            self.arming
                                .observe(inputs.status, state.speed_mps, stamp_ns);
                            vehicle.publish(state)?;
                        }
                    }
                    Err(e) => {
                        self.link_errors += 1;
                        failures += 1;
                        tracing::debug!("PLC: {e:#}");
                        // About a second without answers: the link is gone.
                        if f64::from(failures) > 2.0 * self.cfg.bridge.rate_hz {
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
            let _ = commands.listener().timed_wait(|_| {}, wait);
        }
        Ok(())
    }

    /// This cycle's set-points: the guard's decision, held to zero by the
    /// arming rules or a safe stop; and whether to write at all.
    fn decide(&mut self, supervisor: &Poll<SupervisorStatus>) -> Result<(guard::Decision, bool)> {
        if let Some(s) = supervisor.latest()? {
            if s.safe_stop && !self.safe_stop {
                tracing::error!("safe stop: {}; holding zero motion", s.reason());
            }
            self.safe_stop = s.safe_stop;
        }
        let now = now_ns();
        let d = self.guard.decide(
            self.commands.select(now, self.guard.deadline_ns),
            now,
            &self.cfg.limits,
            self.fork_m,
        );
        let command_stamp = self
            .commands
            .select(now, self.guard.deadline_ns)
            .filter(|_| d.live)
            .map(|c| c.stamp_ns);
        let arm = self.arming.decide(d.fault_reset, command_stamp);
        if self.safe_stop {
            // Restarts are exhausted: no motion, the fork held where it is.
            return Ok((
                guard::Decision {
                    fork_m: self.fork_m,
                    ..Default::default()
                },
                arm.write,
            ));
        }
        let d = if arm.hold_zero {
            guard::Decision {
                v_mps: 0.0,
                steer_rad: 0.0,
                fork_m: if d.live { d.fork_m } else { self.fork_m },
                fault_reset: arm.fault_reset,
                live: false,
            }
        } else {
            guard::Decision {
                fault_reset: false,
                ..d
            }
        };
        Ok((d, arm.write))
    }

    fn holding(&mut self, d: &guard::Decision) -> Holding {
        let mut ctl = control::DRIVE_ENABLE | control::LIFT_ENABLE;
        if d.fault_reset {
            ctl |= control::FAULT_RESET;
        }
        self.heartbeat = self.heartbeat.wrapping_add(1);
        Holding {
            v_mm_s: plc::mm_s_from_mps(d.v_mps),
            steer_cdeg: plc::cdeg_from_rad(d.steer_rad),
            fork_mm: plc::mm_from_m(d.fork_m),
            heartbeat: self.heartbeat,
            control: ctl,
        }
    }

    /// fc 16: write the holding registers; returns when the request left (the
    /// write returned), before the PLC's answer.
    fn write(
        &mut self,
        line: &mut Line,
        collector: &mut FrameCollector,
        holding: &Holding,
    ) -> Result<u64> {
        let timeout = Duration::from_millis(self.cfg.bridge.response_timeout_ms);
        line.write_all(&plc::write_holdings_request(holding))?;
        let written_ns = now_ns();
        let (frame, _) = await_frame(line, collector, timeout)?;
        plc::parse_write_holdings_response(&frame)?;
        Ok(written_ns)
    }

    /// fc 04: read the input registers, stamped when the answer arrived.
    fn read(&mut self, line: &mut Line, collector: &mut FrameCollector) -> Result<(Inputs, u64)> {
        let timeout = Duration::from_millis(self.cfg.bridge.response_timeout_ms);
        line.write_all(&plc::read_inputs_request())?;
        let (frame, stamp) = await_frame(line, collector, timeout)?;
        Ok((plc::parse_read_inputs_response(&frame)?, stamp))
    }

    /// Log what changed in the PLC's safety state (the arming rules act on it).
    fn observe(&mut self, i: &Inputs) {
        let latched = status::ESTOP_LATCHED | status::BUMPER_LATCHED;
        let before = self.last_status;
        if i.status & latched != 0 && before.is_none_or(|b| b & latched == 0) {
            tracing::warn!(
                "PLC holds a bumper/e-stop latch (status {:#06x}); waiting for the operator's reset",
                i.status
            );
        }
        let trip = status::WATCHDOG_TRIPPED;
        if i.status & trip != 0 && i.status & latched == 0 && before.is_some_and(|b| b & trip == 0)
        {
            tracing::warn!("PLC watchdog tripped; re-arming at standstill");
        }
        self.last_status = Some(i.status);
        self.fork_m = plc::m_from_mm(i.fork_mm);
    }

    fn state(&mut self, i: &Inputs, stamp_ns: u64, d: &guard::Decision) -> VehicleState {
        // Over about 100 ms, so that read jitter does not show as speed noise.
        if self.history.len() >= SPEED_WINDOW {
            self.history.pop_front();
        }
        let speed = match self.history.front() {
            Some(&(ticks, t)) if stamp_ns > t => {
                let dticks = i.traction_ticks.wrapping_sub(ticks);
                f64::from(dticks) / self.cfg.plc.ticks_per_m / ((stamp_ns - t) as f64 * 1e-9)
            }
            _ => 0.0,
        };
        self.history.push_back((i.traction_ticks, stamp_ns));
        self.seq += 1;
        VehicleState {
            stamp_ns,
            seq: self.seq,
            speed_mps: speed,
            steer_rad: plc::rad_from_cdeg(i.steer_cdeg),
            fork_m: plc::m_from_mm(i.fork_mm),
            traction_ticks: i.traction_ticks,
            bumpers: (i.status & (status::BUMPER_FRONT | status::BUMPER_REAR)) as u8,
            estop: i.status & status::ESTOP != 0,
            watchdog_tripped: i.status & status::WATCHDOG_TRIPPED != 0,
            ready: i.status & status::DRIVE_READY != 0,
            setpoint_v_mps: d.v_mps,
            setpoint_steer_rad: d.steer_rad,
            refused_commands: self.guard.refused.saturating_add(self.port_refused),
            stale_cycles: self.guard.stale_cycles,
            link_errors: self.link_errors,
            command_seq: self.written.map_or(0, |w| w.0),
            command_stamp_ns: self.written.map_or(0, |w| w.1),
            command_source_stamp_ns: self.written.map_or(0, |w| w.2),
            command_written_ns: self.written.map_or(0, |w| w.3),
            loaded: i.status & status::LOAD != 0,
            safety_latched: i.status & (status::ESTOP_LATCHED | status::BUMPER_LATCHED) != 0,
            rearm_hold: self.arming.rearm_hold(),
        }
    }
}

/// Collect one response frame; a gap in the middle of a frame breaks it.
fn await_frame(
    line: &mut Line,
    collector: &mut FrameCollector,
    timeout: Duration,
) -> Result<(Vec<u8>, u64)> {
    let deadline = Instant::now() + timeout;
    let mut buf = [0u8; 256];
    collector.reset();
    while Instant::now() < deadline {
        let (bytes, stamp) = line.read_chunk(&mut buf, Duration::from_millis(5))?;
        collector.push(bytes);
        if let Some(f) = collector.next_frame() {
            return Ok((f, stamp));
        }
    }
    bail!(
        "no response within {timeout:?} (crc errors so far: {})",
        collector.crc_errors()
    )
}
