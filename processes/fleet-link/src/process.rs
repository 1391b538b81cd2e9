//! The fleet-link process (`forkmesh up --fleet`): reads its order and
//! instantActions keys over Zenoh, resource/pose, resource/vehicle,
//! deliberative/plan and sequencer/state; writes deliberative/task and
//! sequencer/operator (pause, resume) in the mesh, and its state (1 Hz and
//! on every change), connection and factsheet over Zenoh, with a liveliness
//! token the manager watches. Its checkpoint holds the order and the
//! progress, so a restarted link goes on with the same order.

use crate::follow::{Follower, Mesh as Seen, TrafficHold};
use crate::{FleetConfig, keys, transport};
use anyhow::{Context, Result, anyhow};
use fleet::graph::Graph;
use fleet::link::{Link, Verdict};
use fleet::vda5050 as v;
use shared::checkpoint::Checkpoint;
use shared::config::VehicleConfig;
use shared::ipc::{Domain, Mesh};
use shared::map::Map;
use shared::msg::{OperatorCommand, TaskRequest};
use shared::topics;
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// The link's checkpoint: the follower as JSON (the VDA types leave absent
/// fields out, which postcard cannot read back), in the postcard file.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Resume {
    json: String,
}

impl shared::checkpoint::Consistent for Resume {
    fn check(&self) -> Result<(), String> {
        serde_json::from_str::<Follower>(&self.json)
            .map(|_| ())
            .map_err(|e| format!("not a fleet link ({e})"))
    }
}

/// Milliseconds since the epoch, for the VDA 5050 timestamps.
pub fn wall_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// The connection and the factsheet again this often, for a manager that
/// starts later (Zenoh keeps no retained message).
const ANNOUNCE: Duration = Duration::from_secs(5);
/// An unanswered task request is sent again this often.
const REQUEST_AGAIN: Duration = Duration::from_millis(500);

pub fn run(cfg: &VehicleConfig, domain: &Domain) -> Result<()> {
    let fc = FleetConfig::from_vehicle(cfg)?;
    let map = Map::load(&cfg.site.map)?;
    let graph = Arc::new(
        Graph::from_map_with_stations(&map)
            .with_context(|| format!("the roadmap of {}", cfg.site.map.display()))?,
    );
    let mesh = Mesh::open("fleet-link", domain)?;
    let poses = mesh.subscriber(topics::POSE)?;
    let vehicle = mesh.subscriber(topics::VEHICLE)?;
    let plans = mesh.subscriber(topics::PLAN)?;
    let sequencer = mesh.subscriber(topics::SEQUENCER_STATE)?;
    let requests = mesh.publisher(topics::TASK_REQUEST)?;
    let operator = mesh.publisher(topics::OPERATOR)?;
    let mut checkpoint = Checkpoint::new(&cfg.mission.state_dir, domain, "fleet-link");
    let resumed = checkpoint
        .load::<Resume>()
        .and_then(|r| serde_json::from_str::<Follower>(&r.json).ok())
        .and_then(|mut f| {
            f.link = f.link.with_graph(Arc::clone(&graph))?;
            Some(f)
        });
    let mut follower = match resumed {
        Some(f) if f.link.serial == fc.serial => {
            tracing::info!(
                "resuming from {}: order `{}` at `{}`",
                checkpoint.path().display(),
                f.link.order_id(),
                graph.nodes[f.link.node()].name
            );
            f
        }
        _ => {
            // Where it stands: the roadmap's node nearest its first pose.
            let mut pose = None;
            while pose.is_none() {
                if !mesh.sleep(Duration::from_millis(50)) {
                    return Ok(());
                }
                pose = poses.latest()?.filter(|p| p.valid);
            }
            let p = pose.expect("checked");
            let node = (0..graph.nodes.len())
                .min_by(|&a, &b| {
                    let d =
                        |n: usize| (graph.nodes[n].x_m - p.x_m).hypot(graph.nodes[n].y_m - p.y_m);
                    d(a).total_cmp(&d(b))
                })
                .ok_or_else(|| anyhow!("the roadmap has no nodes"))?;
            tracing::info!(
                "vehicle {} at `{}` ({:.2}, {:.2})",
                fc.serial,
                graph.nodes[node].name,
                p.x_m,
                p.y_m
            );
            Follower::new(Link::new(&fc.serial, Arc::clone(&graph), node), fc.reach_m)
        }
    };

    let session = transport::open(&fc.listen, &fc.connect)?;
    let z = |e: zenoh::Error| anyhow!("zenoh: {e}");
    let key = |topic: &str| keys::vehicle(&fc.serial, topic);
    let orders = session
        .declare_subscriber(key(keys::ORDER))
        .wait()
        .map_err(z)?;
    let instant = session
        .declare_subscriber(key(keys::INSTANT_ACTIONS))
        .wait()
        .map_err(z)?;
    let state_pub = session
        .declare_publisher(key(keys::STATE))
        .wait()
        .map_err(z)?;
    let connection_pub = session
        .declare_publisher(key(keys::CONNECTION))
        .wait()
        .map_err(z)?;
    let factsheet_pub = session
        .declare_publisher(key(keys::FACTSHEET))
        .wait()
        .map_err(z)?;
    // The manager sees this vehicle's loss by this token's.
    let _token = session
        .liveliness()
        .declare_token(key(keys::CONNECTION))
        .wait()
        .map_err(z)?;
    tracing::info!("fleet link {} on {:?}", fc.serial, fc.connect);

    let period = Duration::from_millis(fc.state_period_ms);
    let mut connection_header = 0u32;
    let mut announced: Option<Instant> = None;
    let mut last_state: Option<Instant> = None;
    let mut last_request: Option<Instant> = None;
    let mut corrupt = 0u64;
    let mut seen = Seen::default();
    let mut hold = TrafficHold::default();
    while mesh.sleep(Duration::from_millis(50)) {
        if announced.is_none_or(|t| t.elapsed() >= ANNOUNCE) {
            connection_header += 1;
            let c =
                follower
                    .link
                    .connection(connection_header, wall_ms(), v::ConnectionState::Online);
            connection_pub.put(transport::json(&c)?).wait().map_err(z)?;
            let f = follower.link.factsheet(wall_ms());
            factsheet_pub.put(transport::json(&f)?).wait().map_err(z)?;
            announced = Some(Instant::now());
        }
        let mut changed = false;
        while let Some(sample) = orders.try_recv().map_err(z)? {
            let order: v::Order = match serde_json::from_slice(&sample.payload().to_bytes()) {
                Ok(o) => o,
                Err(e) => {
                    corrupt += 1;
                    tracing::warn!("order {corrupt} not read, dropped: {e}");
                    continue;
                }
            };
            let (verdict, request) = follower.on_order(&order, shared::clock::now_ns());
            match &verdict {
                Verdict::Accepted => tracing::info!(
                    "order `{}` update {} accepted ({} nodes)",
                    order.order_id,
                    order.order_update_id,
                    order.nodes.len()
                ),
                Verdict::Duplicate => {}
                Verdict::Rejected(r) => tracing::warn!(
                    "order `{}` update {} rejected: {} ({})",
                    order.order_id,
                    order.order_update_id,
                    r.description,
                    r.error_type
                ),
            }
            if let Some(r) = request {
                tracing::info!(
                    "task for the deliberative layer: {} from {} to {}",
                    shared::msg::text(&r.pallet),
                    shared::msg::text(&r.from),
                    shared::msg::text(&r.to)
                );
                requests.publish(r)?;
                last_request = Some(Instant::now());
            }
            changed |= verdict != Verdict::Duplicate;
        }
        while let Some(sample) = instant.try_recv().map_err(z)? {
            let ia: v::InstantActions = match serde_json::from_slice(&sample.payload().to_bytes()) {
                Ok(ia) => ia,
                Err(e) => {
                    corrupt += 1;
                    tracing::warn!("instantActions {corrupt} not read, dropped: {e}");
                    continue;
                }
            };
            for a in &ia.actions {
                let now = shared::clock::now_ns();
                match a.action_type.as_str() {
                    v::CANCEL_ORDER if follower.work.is_some() => {
                        requests.publish(TaskRequest {
                            stamp_ns: now,
                            seq: now,
                            cancel: true,
                            ..Default::default()
                        })?
                    }
                    v::START_PAUSE | v::STOP_PAUSE => operator.publish(OperatorCommand {
                        stamp_ns: now,
                        seq: now,
                        pause: a.action_type == v::START_PAUSE,
                        resume: a.action_type == v::STOP_PAUSE,
                        ..Default::default()
                    })?,
                    _ => {}
                }
            }
            follower.link.on_instant_actions(&ia);
            changed = true;
        }
        seen.pose = poses
            .latest()?
            .filter(|p| p.valid)
            .map(|p| (p.x_m, p.y_m, p.theta_rad));
        if let Some(s) = vehicle.latest()? {
            seen.speed_mps = s.speed_mps;
        }
        if let Some(p) = plans.latest()? {
            seen.plan = Some(p);
        }
        let steps = sequencer.drain()?;
        if steps.is_empty() {
            changed |= follower.follow(&seen);
        }
        for s in steps {
            seen.sequencer = Some(s);
            changed |= follower.follow(&seen);
        }
        if let Some(pause) = hold.step(follower.link.held_up(), follower.link.paused()) {
            let now = shared::clock::now_ns();
            tracing::info!(
                "{} at `{}`: {}",
                if pause { "held" } else { "let go" },
                graph.nodes[follower.link.node()].name,
                if pause {
                    "the end of the base, the rest not released"
                } else {
                    "the base grew"
                }
            );
            operator.publish(OperatorCommand {
                stamp_ns: now,
                seq: now,
                pause,
                resume: !pause,
                ..Default::default()
            })?;
        }
        if let Some(r) = follower.pending_request(shared::clock::now_ns())
            && last_request.is_none_or(|t| t.elapsed() >= REQUEST_AGAIN)
        {
            requests.publish(r)?;
            last_request = Some(Instant::now());
        }
        if changed {
            let json = serde_json::to_string(&follower)?;
            if let Err(e) = checkpoint.save(&Resume { json }) {
                tracing::warn!("checkpoint {}: {e}", checkpoint.path().display());
            }
        }
        if changed || last_state.is_none_or(|t| t.elapsed() >= period) {
            let s = follower.link.state(wall_ms());
            state_pub.put(transport::json(&s)?).wait().map_err(z)?;
            last_state = Some(Instant::now());
        }
    }
    connection_header += 1;
    let c = follower
        .link
        .connection(connection_header, wall_ms(), v::ConnectionState::Offline);
    connection_pub.put(transport::json(&c)?).wait().map_err(z)?;
    Ok(())
}
