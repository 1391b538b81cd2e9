//! The action process: the shell around [`crate::node::ActionNode`]. It
//! opens the ports, waits (control.rate_hz, a WaitSet interval, and the
//! arrival of each resource/pose, so that a new pose is acted on at once),
//! hands the newest samples to the node and publishes what it decides on
//! reflexive/motor_command and action/status, and writes what a successor
//! needs ([`crate::carry`], the seen map) off the loop.
//!
//! [`run`] takes its commands from sequencer/action_command (a new seq
//! replaces the running action at once) and reports on action/status;
//! [`run_with`] runs one fixed command.
//!
//! Restarts: the newest sample of every input is written to the checkpoint
//! as it is taken, and a successor starts from them, so that it commands in
//! its first step, before the topics deliver.

use crate::carry::Carry;
use crate::core::{ActionCore, ActionGoal};
use crate::node::{ActionNode, Samples};
use crate::protective::seen::SeenSnapshot;
use anyhow::Context;
use iceoryx2::prelude::*;
use shared::checkpoint::{Background, Checkpoint};
use shared::clock::now_ns;
use shared::config::VehicleConfig;
use shared::ipc::{Domain, Mesh};
use shared::topics;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// The action process: commands from sequencer/action_command, status on
/// action/status.
pub fn run(cfg: &VehicleConfig, domain: &Domain) -> anyhow::Result<()> {
    run_loop(cfg, domain, None, &AtomicBool::new(false))
}

/// The action process running one fixed command.
pub fn run_with(cfg: &VehicleConfig, domain: &Domain, goal: &ActionGoal) -> anyhow::Result<()> {
    run_until(cfg, domain, goal, &AtomicBool::new(false))
}

/// [`run_with`] that also returns when `stop` is set (tests, embedding).
pub fn run_until(
    cfg: &VehicleConfig,
    domain: &Domain,
    goal: &ActionGoal,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    run_loop(cfg, domain, Some(goal), stop)
}

fn run_loop(
    cfg: &VehicleConfig,
    domain: &Domain,
    fixed: Option<&ActionGoal>,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    let mesh = Mesh::open("action", domain)?;
    // The motor command port first: a restarted process commands from what
    // its predecessor carried over before it opens anything else, so the
    // bridge's deadline does not run out meanwhile.
    let commands = mesh.publisher(topics::MOTOR_COMMAND)?;
    let mut core = ActionCore::new(cfg)?;
    let seen_saver = seen_saver(&mut core, cfg, domain);
    let mut carried = Checkpoint::new(&cfg.mission.state_dir, domain, Carry::NAME);
    let taken = carried.load::<Carry>().unwrap_or_default();
    let mut node = ActionNode::new(core, cfg, fixed, taken, now_ns())?;
    let running = || mesh.running() && !stop.load(Ordering::Relaxed);
    let last_step = std::cell::Cell::new(0u64);
    if running()
        && let Some(m) = node.first_command(now_ns())
    {
        last_step.set(now_ns());
        commands.publish(m)?;
    }
    let carry_saver = Background::start(carried, "action carry");
    let pose_sub = mesh.subscriber(topics::POSE)?;
    let scan_sub = mesh.subscriber(topics::SCAN)?;
    let vehicle_sub = mesh.subscriber(topics::VEHICLE)?;
    let command_sub = mesh.subscriber(topics::ACTION_COMMAND)?;
    let status = mesh.publisher(topics::ACTION_STATUS)?;
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("waitset: {e:?}"))?;
    let period = Duration::from_secs_f64(node.core().params().period_s);
    let tick = waitset
        .attach_interval(period)
        .map_err(|e| anyhow::anyhow!("waitset interval: {e:?}"))?;
    let on_pose = waitset
        .attach_notification(pose_sub.listener())
        .map_err(|e| anyhow::anyhow!("waitset pose: {e:?}"))?;
    // One step: the newest samples in, the motor command and the status out.
    let mut step = |pose_event: bool| -> anyhow::Result<()> {
        let scan = scan_sub.latest()?;
        let samples = Samples {
            command: if fixed.is_none() {
                command_sub.latest()?
            } else {
                None
            },
            vehicle: vehicle_sub.latest()?,
            pose: pose_sub.latest()?,
            pose_event,
            scan: scan.as_ref(),
        };
        for l in [
            pose_sub.listener(),
            scan_sub.listener(),
            vehicle_sub.listener(),
            command_sub.listener(),
        ] {
            let _ = l.try_wait(|_| {});
        }
        let now = now_ns();
        let out = node.step(samples, now)?;
        if let Some(c) = out.carry {
            carry_saver.offer(c);
        }
        if let Some(s) = out.seen {
            seen_saver.offer(s);
        }
        if let Some((motor, st)) = out.out {
            last_step.set(now);
            commands.publish(motor)?;
            status.publish(st)?;
        }
        Ok(())
    };
    // The first step from the topics at once, on what they hold; then steps
    // on poses and ticks.
    if running() {
        step(false)?;
    }
    let mut error: Option<anyhow::Error> = None;
    let mut on_event = |id: WaitSetAttachmentId<ipc::Service>| {
        let pose_event = id.has_event_from(&on_pose);
        if !(pose_event || id.has_event_from(&tick)) {
            return CallbackProgression::Continue;
        }
        if !running() {
            return CallbackProgression::Stop;
        }
        // A periodic step right after a step on a pose's arrival adds
        // nothing: skip it, so steps stay about a period apart.
        if !pose_event && now_ns().saturating_sub(last_step.get()) < period.as_nanos() as u64 / 2 {
            return CallbackProgression::Continue;
        }
        match step(pose_event) {
            Ok(()) => CallbackProgression::Continue,
            Err(e) => {
                error = Some(e);
                CallbackProgression::Stop
            }
        }
    };
    loop {
        let r = waitset
            .wait_and_process(&mut on_event)
            .map_err(|e| anyhow::anyhow!("waitset: {e:?}"))
            .context("action loop")?;
        // An interrupt alone (the SIGCONT of a resume) is no reason to stop.
        if r != iceoryx2::waitset::WaitSetRunResult::Interrupt || shared::ipc::terminates(r) {
            break;
        }
    }
    error.map_or(Ok(()), Err)
}

/// Loads a predecessor's seen map into `core` and starts the writer of this
/// process's: a restarted action process still knows the way behind.
/// Checkpoints are removed when a mesh starts, so a new mesh starts blind.
fn seen_saver(
    core: &mut ActionCore,
    cfg: &VehicleConfig,
    domain: &Domain,
) -> Background<SeenSnapshot> {
    let mut checkpoint = Checkpoint::new(&cfg.mission.state_dir, domain, "action-seen");
    if let Some(snap) = checkpoint.load::<SeenSnapshot>() {
        let taken = core.restore_seen(&snap, now_ns());
        tracing::info!("seen map: {taken} cells from the predecessor's checkpoint");
    }
    Background::start(checkpoint, "seen map")
}
