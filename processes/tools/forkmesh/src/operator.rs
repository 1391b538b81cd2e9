//! The operator's commands against a running mesh: `forkmesh task` (a task
//! for the deliberative layer, or `--cancel`), `forkmesh reset` (the reset
//! button: the PLC's fault reset and the sequencer's leave-Fault), `pause`
//! and `resume`.

use anyhow::{Result, bail};
use shared::clock::now_ns;
use shared::config::VehicleConfig;
use shared::ipc::{Mesh, Pub};
use shared::msg::{self, CommandMode, MotorCommand, OperatorCommand, TaskRequest};
use shared::topics;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct TaskArgs {
    /// The pallet to move (a name from the map).
    #[arg(long, required_unless_present = "cancel")]
    pub pallet: Option<String>,
    /// The station it stands at.
    #[arg(long, required_unless_present = "cancel")]
    pub from: Option<String>,
    /// The station to take it to.
    #[arg(long, required_unless_present = "cancel")]
    pub to: Option<String>,
    /// Cancel the running task (and the queued ones) instead.
    #[arg(long)]
    pub cancel: bool,
    /// How long to wait for the deliberative layer's answer, s.
    #[arg(long, default_value_t = 5.0, value_parser = crate::args::seconds)]
    pub wait_s: f64,
}

/// A sequence number no earlier press of this kind has used.
fn fresh_seq() -> u64 {
    now_ns()
}

pub fn task(args: TaskArgs) -> Result<()> {
    shared::logging::init("task");
    let (_, domain) = crate::load()?;
    let mesh = Mesh::open("task", &domain)?;
    let requests = mesh.publisher(topics::TASK_REQUEST)?;
    let plans = mesh.subscriber(topics::PLAN)?;
    let seq = fresh_seq();
    let mut r = TaskRequest {
        stamp_ns: now_ns(),
        seq,
        cancel: args.cancel,
        ..Default::default()
    };
    if !args.cancel {
        r.pallet = msg::name(args.pallet.as_deref().unwrap_or_default());
        r.from = msg::name(args.from.as_deref().unwrap_or_default());
        r.to = msg::name(args.to.as_deref().unwrap_or_default());
    }
    requests.publish(r)?;
    let deadline = Instant::now() + Duration::from_secs_f64(args.wait_s.max(0.1));
    while Instant::now() < deadline {
        if let Some(p) = plans.latest()?.filter(|p| p.request_seq == seq) {
            let reason = msg::text(&p.reason);
            if p.request_accepted {
                println!(
                    "{reason}: task {} {} ({} queued)",
                    p.task_id,
                    msg::PlanStatus::label_of(p.status),
                    p.queued
                );
                return Ok(());
            }
            bail!("refused: {reason}");
        }
        mesh.sleep(Duration::from_millis(20));
    }
    bail!(
        "no answer from the deliberative layer within {} s (is the mesh up?)",
        args.wait_s
    )
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Button {
    Reset,
    Pause,
    Resume,
}

pub fn press(button: Button) -> Result<()> {
    shared::logging::init("operator");
    let (cfg, domain) = crate::load()?;
    let mesh = Mesh::open("operator", &domain)?;
    if button == Button::Reset {
        let reset = ResetButton::new(&mesh, &cfg)?;
        reset.tell_sequencer()?;
        let vehicle = mesh.subscriber(topics::VEHICLE)?;
        let fork = vehicle
            .wait(Duration::from_millis(500))?
            .map(|v| v.fork_m)
            .ok_or_else(|| anyhow::anyhow!("no resource/vehicle: is the PLC bridge up?"))?;
        reset.pulse_plc(fork)?;
    } else {
        mesh.publisher(topics::OPERATOR)?.publish(OperatorCommand {
            stamp_ns: now_ns(),
            seq: fresh_seq(),
            pause: button == Button::Pause,
            resume: button == Button::Resume,
            ..Default::default()
        })?;
    }
    println!("{button:?} sent");
    Ok(())
}

/// The reset button, for `forkmesh reset` and for the mission runner playing
/// the operator after an e-stop. Its ports live as long as it does, so a
/// press is not lost with a publisher dropped before the sequencer read it.
pub struct ResetButton {
    buttons: Pub<OperatorCommand>,
    commands: Pub<MotorCommand>,
    period: Duration,
}

impl ResetButton {
    pub fn new(mesh: &Mesh, cfg: &VehicleConfig) -> Result<Self> {
        Ok(Self {
            buttons: mesh.publisher(topics::OPERATOR)?,
            commands: mesh.publisher(topics::MOTOR_COMMAND)?,
            period: Duration::from_secs_f64(1.0 / cfg.control.rate_hz),
        })
    }

    /// Both halves, the fork held at `fork_m`.
    pub fn press(&self, fork_m: f64) -> Result<()> {
        self.tell_sequencer()?;
        self.pulse_plc(fork_m)
    }

    /// The sequencer leaves Fault.
    pub fn tell_sequencer(&self) -> Result<()> {
        self.buttons.publish(OperatorCommand {
            stamp_ns: now_ns(),
            seq: fresh_seq(),
            reset: true,
            ..Default::default()
        })?;
        Ok(())
    }

    /// The PLC's own reset: a short manual pulse at standstill, the fork
    /// held at `fork_m` (never lowered under a load). A plain sleep between
    /// pulses: iceoryx2 hands a termination signal to the one node that asks
    /// first, and the caller's loop must be the one to see it.
    pub fn pulse_plc(&self, fork_m: f64) -> Result<()> {
        for seq in 1..=6u64 {
            self.commands.publish(MotorCommand {
                stamp_ns: now_ns(),
                source_stamp_ns: now_ns(),
                seq,
                fork_m,
                mode: CommandMode::Manual as u8,
                fault_reset: true,
                ..Default::default()
            })?;
            std::thread::sleep(self.period);
        }
        Ok(())
    }
}
