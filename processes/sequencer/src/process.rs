//! The sequencer process: every control period it hands the newest
//! deliberative/plan, action/status, resource/vehicle, resource/pose,
//! resource/pallet, sequencer/operator and supervisor/status samples to
//! [`Sequencer`], publishes the action command it decides on
//! sequencer/action_command, and sequencer/state on every transition and
//! five times a second.

use crate::core::{Geometry, Inputs, Resume, Sequencer};
use anyhow::Result;
use shared::checkpoint::Checkpoint;
use shared::config::VehicleConfig;
use shared::geometry::Pose2;
use shared::ipc::{Domain, Mesh};
use shared::topics;
use std::time::Duration;

const PERIOD: Duration = Duration::from_millis(50);
const STATE_EVERY_NS: u64 = 200_000_000;
const REPEAT_NS: u64 = 1_000_000_000;

pub fn run(cfg: &VehicleConfig, domain: &Domain) -> Result<()> {
    let mesh = Mesh::open("sequencer", domain)?;
    let plans = mesh.subscriber(topics::PLAN)?;
    let status = mesh.subscriber(topics::ACTION_STATUS)?;
    let vehicle = mesh.subscriber(topics::VEHICLE)?;
    let poses = mesh.subscriber(topics::POSE)?;
    let pallets = mesh.subscriber(topics::PALLET)?;
    let operator = mesh.subscriber(topics::OPERATOR)?;
    let supervisor = mesh.subscriber(topics::SUPERVISOR_STATUS)?;
    let commands = mesh.publisher(topics::ACTION_COMMAND)?;
    let states = mesh.publisher(topics::SEQUENCER_STATE)?;
    let mut core = Sequencer::new(
        cfg.mission.clone(),
        Geometry {
            front_m: cfg.geometry.front_m,
        },
    );
    let mut checkpoint = Checkpoint::new(&cfg.mission.state_dir, domain, "sequencer");
    match checkpoint.load::<Resume>() {
        Some(r) => {
            tracing::info!(
                "resuming task {} at step {} ({}) from {}",
                r.task_id,
                r.step_index,
                shared::msg::SeqState::from_u8(r.state).label(),
                checkpoint.path().display()
            );
            core.resume_from(&r);
        }
        None => {
            // A press older than this process was handled by the one before it.
            if let Some(o) = operator.latest()? {
                core.ignore_operator_before(o.seq);
            }
        }
    }
    let (mut plan, mut action, mut veh, mut pallet, mut op, mut sup) =
        (None, None, None, None, None, None);
    let (mut seq, mut last_state_ns) = (0u64, 0u64);
    let mut last_command: Option<(shared::msg::ActionCommand, u64)> = None;
    while mesh.sleep(PERIOD) {
        plan = plans.latest()?.or(plan);
        action = status.latest()?.or(action);
        veh = vehicle.latest()?.or(veh);
        pallet = pallets.latest()?.or(pallet);
        op = operator.latest()?.or(op);
        sup = supervisor.latest()?.or(sup);
        let pose = poses
            .latest()?
            .filter(|p| p.valid)
            .map(|p| Pose2::new(p.x_m, p.y_m, p.theta_rad));
        let safe_stop = sup
            .as_ref()
            .filter(|s: &&shared::msg::SupervisorStatus| s.safe_stop)
            .map(|s| s.reason().to_string());
        let now = shared::clock::now_ns();
        let out = core.tick(&Inputs {
            now_ns: now,
            plan: plan.as_ref(),
            action: action.as_ref(),
            vehicle: veh.as_ref(),
            pose,
            pallet: pallet.as_ref(),
            operator: op.as_ref(),
            safe_stop: safe_stop.as_deref(),
        });
        // The running command again every second, unchanged (same seq), so
        // that an action process that (re)starts after it gets it.
        match out.command {
            Some(c) => {
                commands.publish(c)?;
                last_command = Some((c, now));
            }
            None => {
                if let Some((c, at)) = last_command.as_mut()
                    && now.saturating_sub(*at) >= REPEAT_NS
                {
                    commands.publish(*c)?;
                    *at = now;
                }
            }
        }
        if let Err(e) = checkpoint.save(&core.resume_point()) {
            tracing::warn!("checkpoint {}: {e}", checkpoint.path().display());
        }
        let periodic = now.saturating_sub(last_state_ns) >= STATE_EVERY_NS;
        for mut t in out.transitions {
            seq += 1;
            t.seq = seq;
            states.publish(t)?;
            last_state_ns = now;
        }
        if periodic {
            seq += 1;
            last_state_ns = now;
            states.publish(core.message(now, seq))?;
        }
    }
    Ok(())
}
