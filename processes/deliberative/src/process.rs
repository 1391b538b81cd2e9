//! The deliberative process, the shell around [`Deliberative`]: it loads the
//! mission and the map, takes the predecessor's checkpoint or the mission's
//! tasks, opens the ports, and every 50 ms feeds the core the newest pose,
//! fork height, task request and sequencer states. A changed plan goes to
//! the checkpoint first, then on deliberative/plan; an unchanged one is sent
//! again every second.

use crate::core::{Deliberative, State};
use crate::tasks::TaskPlanner;
use anyhow::{Context, Result};
use shared::checkpoint::Checkpoint;
use shared::config::{Mission, VehicleConfig};
use shared::ipc::{Domain, Mesh};
use shared::map::Map;
use shared::msg::Plan;
use shared::topics;
use std::time::{Duration, Instant};

/// The map a mission is written for, else vehicle.toml's.
pub fn mission_and_map(cfg: &VehicleConfig) -> Result<(Option<Mission>, Map)> {
    let mission = if cfg.site.mission.as_os_str().is_empty() {
        None
    } else {
        Some(Mission::load(&cfg.site.mission)?)
    };
    let map_file = mission
        .as_ref()
        .and_then(|m| m.map.clone())
        .unwrap_or_else(|| cfg.site.map.clone());
    let map = Map::load(&map_file)?;
    Ok((mission, map))
}

/// How often an unchanged plan is published again: iceoryx2 hands its
/// history to a late subscriber only on the publisher's next send, so a
/// sequencer that starts (or restarts) after the last change gets it.
const REPEAT: Duration = Duration::from_secs(1);

pub fn run(cfg: &VehicleConfig, domain: &Domain) -> Result<()> {
    let (mission, map) = mission_and_map(cfg)?;
    let planner = TaskPlanner::new(map, cfg).context("the map cannot be planned over")?;
    let mut checkpoint = Checkpoint::new(&cfg.mission.state_dir, domain, "deliberative");
    let mut core = match checkpoint.load::<State>() {
        Some(s) => {
            tracing::info!(
                "resuming from {}: {} of {} task(s) done, revision {}",
                checkpoint.path().display(),
                s.tasks_done,
                s.tasks_total,
                s.revision
            );
            Deliberative::resume(planner, s)
        }
        None => {
            let mut core = Deliberative::new(planner);
            if let Some(m) = &mission {
                core.take_mission(m);
            }
            core
        }
    };
    let mesh = Mesh::open("deliberative", domain)?;
    let plans = mesh.publisher(topics::PLAN)?;
    let requests = mesh.poller(topics::TASK_REQUEST)?;
    let sequencer = mesh.poller(topics::SEQUENCER_STATE)?;
    let poses = mesh.poller(topics::POSE)?;
    let vehicle = mesh.poller(topics::VEHICLE)?;
    if let Some(r) = requests.latest()? {
        core.answered_up_to(r.seq);
    }
    let mut last: Option<(Plan, Instant)> = None;
    // The first pass at once, then every period: a successor publishes
    // its first output without waiting a period first.
    loop {
        if let Some(p) = poses.latest()? {
            core.on_pose(&p);
        }
        if let Some(v) = vehicle.latest()? {
            core.on_fork(v.fork_m);
        }
        if let Some(r) = requests.latest()? {
            core.on_request(&r);
        }
        for s in sequencer.drain()? {
            core.on_sequencer(&s);
        }
        if let Some(plan) = core.poll(shared::clock::now_ns()) {
            // The checkpoint first: a plan on the wire is one a successor knows.
            if let Err(e) = checkpoint.save(core.state()) {
                tracing::warn!("checkpoint {}: {e}", checkpoint.path().display());
            }
            plans.publish(plan)?;
            last = Some((plan, Instant::now()));
        } else if let Some((plan, at)) = last.as_mut().filter(|(_, at)| at.elapsed() >= REPEAT) {
            plans.publish(*plan)?;
            *at = Instant::now();
        }
        if !mesh.sleep(Duration::from_millis(50)) {
            break;
        }
    }
    Ok(())
}
