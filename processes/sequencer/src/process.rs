//! The sequencer process: every control period it hands the newest
//! deliberative/plan, action/status, resource/vehicle, resource/pose,
//! resource/pallet, sequencer/operator and supervisor/status samples to
//! [`Sequencer`], publishes the action command it decides on
//! sequencer/action_command, and sequencer/state on every transition and
//! five times a second.
//!
//! The running command is refreshed every safety.command_refresh_ms (same
//! seq, a new stamp and deadline): the action process stops the truck when
//! the refreshes stop, so a hung sequencer cannot leave it driving. The
//! ages of resource/pose, resource/vehicle and action/status are checked
//! here: one past its deadline is a stale input, which the sequencer holds
//! in Fault until every input is fresh again.

use crate::core::{Geometry, Inputs, Progress, Sequencer};
use anyhow::Result;
use shared::checkpoint::Checkpoint;
use shared::clock::age_ns;
use shared::config::VehicleConfig;
use shared::geometry::Pose2;
use shared::ipc::{Domain, Mesh};
use shared::msg::{ActionStatus, stale_input};
use shared::topics;
use std::time::Duration;

const PERIOD: Duration = Duration::from_millis(50);
const STATE_EVERY_NS: u64 = 200_000_000;

/// The deadlines of the inputs the sequencer watches itself (ns).
#[derive(Debug, Clone, Copy)]
pub struct Deadlines {
    pub pose_ns: u64,
    pub vehicle_ns: u64,
    pub status_ns: u64,
}

impl Deadlines {
    pub fn from_config(cfg: &VehicleConfig) -> Self {
        let ns = |ms: u64| ms.saturating_mul(1_000_000);
        Self {
            pose_ns: ns(cfg.control.pose_deadline_ms),
            vehicle_ns: ns(cfg.safety.vehicle_deadline_ms),
            status_ns: ns(cfg.safety.status_deadline_ms),
        }
    }

    /// [`stale_input`] bits at `now_ns` from the stamps of the newest valid
    /// pose, vehicle state and action status, and what the action reports.
    pub fn stale(
        &self,
        now_ns: u64,
        pose_ns: Option<u64>,
        vehicle_ns: Option<u64>,
        status: Option<&ActionStatus>,
    ) -> u8 {
        let old = |t: Option<u64>, d: u64| t.is_none_or(|t| age_ns(t, now_ns) > d);
        let mut bits = 0;
        if old(pose_ns, self.pose_ns) {
            bits |= stale_input::POSE;
        }
        if old(vehicle_ns, self.vehicle_ns) {
            bits |= stale_input::VEHICLE;
        }
        match status {
            Some(s) if age_ns(s.stamp_ns, now_ns) <= self.status_ns => {
                // The action's own view, but for its command: the sequencer
                // is the one who refreshes that.
                bits |= s.stale_inputs & !stale_input::COMMAND;
            }
            _ => bits |= stale_input::ACTION,
        }
        bits
    }
}

pub fn run(cfg: &VehicleConfig, domain: &Domain) -> Result<()> {
    let mesh = Mesh::open("sequencer", domain)?;
    let plans = mesh.poller(topics::PLAN)?;
    let status = mesh.poller(topics::ACTION_STATUS)?;
    let vehicle = mesh.poller(topics::VEHICLE)?;
    let poses = mesh.poller(topics::POSE)?;
    let pallets = mesh.poller(topics::PALLET)?;
    let operator = mesh.poller(topics::OPERATOR)?;
    let supervisor = mesh.poller(topics::SUPERVISOR_STATUS)?;
    let commands = mesh.publisher(topics::ACTION_COMMAND)?;
    let states = mesh.publisher(topics::SEQUENCER_STATE)?;
    let mut core = Sequencer::new(
        cfg.mission.clone(),
        Geometry {
            front_m: cfg.geometry.front_m,
        },
    );
    let mut checkpoint = Checkpoint::new(&cfg.mission.state_dir, domain, "sequencer");
    match checkpoint.load::<Progress>() {
        Some(r) => {
            tracing::info!(
                "resuming task {} at step {} ({}) from {}",
                r.task_id,
                r.step_index,
                r.state.label(),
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
    let deadlines = Deadlines::from_config(cfg);
    let refresh_ns = cfg.safety.command_refresh_ms.saturating_mul(1_000_000);
    let command_deadline_ns = cfg.safety.command_deadline_ms.saturating_mul(1_000_000);
    let mut pose_stamp: Option<u64> = None;
    // The first pass at once, then every period: a successor publishes
    // its first output without waiting a period first.
    loop {
        plan = plans.latest()?.or(plan);
        action = status.latest()?.or(action);
        veh = vehicle.latest()?.or(veh);
        pallet = pallets.latest()?.or(pallet);
        op = operator.latest()?.or(op);
        sup = supervisor.latest()?.or(sup);
        let fix = poses.latest()?.filter(|p| p.valid);
        if let Some(p) = fix {
            pose_stamp = Some(p.stamp_ns);
        }
        let pose = fix.map(|p| Pose2::new(p.x_m, p.y_m, p.theta_rad));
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
            stale: deadlines.stale(
                now,
                pose_stamp,
                veh.as_ref().map(|v| v.stamp_ns),
                action.as_ref(),
            ),
        });
        // The running command again every refresh period, the same seq with a
        // new stamp and deadline: the action process goes on while they come
        // (and one that restarts gets it at once).
        match out.command {
            Some(mut c) => {
                c.stamp_ns = now;
                c.deadline_ns = now.saturating_add(command_deadline_ns);
                commands.publish(c)?;
                last_command = Some((c, now));
            }
            None => {
                if let Some((c, at)) = last_command.as_mut()
                    && now.saturating_sub(*at) >= refresh_ns
                {
                    c.stamp_ns = now;
                    c.deadline_ns = now.saturating_add(command_deadline_ns);
                    commands.publish(*c)?;
                    *at = now;
                }
            }
        }
        if let Err(e) = checkpoint.save(core.progress()) {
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
        if !mesh.sleep(PERIOD) {
            break;
        }
    }
    Ok(())
}
