//! The fleet-link process (`forkmesh up --fleet`), the shell around
//! [`LinkCore`]: it reads its order and instantActions keys over Zenoh and
//! resource/pose, resource/vehicle, deliberative/plan and sequencer/state
//! in the mesh, and every 50 ms hands them to the core; what it returns
//! goes on deliberative/task and sequencer/operator, to the checkpoint
//! (the order and the progress, so a restarted link goes on with the same
//! order) and, as JSON, to the state, connection and factsheet keys. A
//! liveliness token tells the manager it is there.

use crate::core::{Inputs, LinkCore, Out, Resume, fresh};
use crate::{FleetConfig, keys, transport};
use anyhow::{Context, Result, anyhow};
use fleet::graph::Graph;
use shared::checkpoint::Checkpoint;
use shared::config::VehicleConfig;
use shared::ipc::{Domain, Mesh};
use shared::map::Map;
use shared::topics;
use std::sync::Arc;
use std::time::Duration;
use zenoh::Wait;

/// Milliseconds since the epoch, for the VDA 5050 timestamps.
pub fn wall_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

fn z(e: zenoh::Error) -> anyhow::Error {
    anyhow!("zenoh: {e}")
}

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
    let name = |n: usize| &graph.nodes[n].name;
    let follower = match checkpoint
        .load::<Resume>()
        .and_then(|r| r.follower(&graph, &fc.serial))
    {
        Some(f) => {
            let (order, at) = (f.link.order_id(), name(f.link.node()));
            let path = checkpoint.path().display();
            tracing::info!("resuming from {path}: order `{order}` at `{at}`");
            f
        }
        None => loop {
            // Where it stands: the roadmap's node nearest its first pose.
            if !mesh.sleep(Duration::from_millis(50)) {
                return Ok(());
            }
            if let Some(p) = poses.latest()?.filter(|p| p.valid) {
                let f = fresh(&fc.serial, &graph, p.x_m, p.y_m, fc.reach_m)
                    .ok_or_else(|| anyhow!("the roadmap has no nodes"))?;
                let (s, at) = (&fc.serial, name(f.link.node()));
                tracing::info!("vehicle {s} at `{at}` ({:.2}, {:.2})", p.x_m, p.y_m);
                break f;
            }
        },
    };
    let mut core = LinkCore::new(follower, Arc::clone(&graph), fc.state_period_ms);

    let session = transport::open(&fc.listen, &fc.connect)?;
    let key = |topic: &str| keys::vehicle(&fc.serial, topic);
    let sub = |topic| session.declare_subscriber(key(topic)).wait().map_err(z);
    let (orders, instant) = (sub(keys::ORDER)?, sub(keys::INSTANT_ACTIONS)?);
    let put = |topic| session.declare_publisher(key(topic)).wait().map_err(z);
    let (state, connection) = (put(keys::STATE)?, put(keys::CONNECTION)?);
    let factsheet = put(keys::FACTSHEET)?;
    // The manager sees this vehicle's loss by this token's.
    let token = session.liveliness().declare_token(key(keys::CONNECTION));
    let _token = token.wait().map_err(z)?;
    tracing::info!("fleet link {} on {:?}", fc.serial, fc.connect);

    let mut send = |o: Out| -> Result<()> {
        match o {
            Out::Request(r) => requests.publish(*r)?,
            Out::Operator(c) => operator.publish(c)?,
            Out::Connection(c) => connection.put(transport::json(&c)?).wait().map_err(z)?,
            Out::Factsheet(f) => factsheet.put(transport::json(&f)?).wait().map_err(z)?,
            Out::State(s) => state.put(transport::json(&s)?).wait().map_err(z)?,
            Out::Checkpoint(r) => {
                if let Err(e) = checkpoint.save(&r) {
                    tracing::warn!("checkpoint {}: {e}", checkpoint.path().display());
                }
            }
        }
        Ok(())
    };
    while mesh.sleep(Duration::from_millis(50)) {
        let inputs = Inputs {
            orders: transport::drain(&orders)?,
            instant_actions: transport::drain(&instant)?,
            pose: poses.latest()?,
            vehicle: vehicle.latest()?,
            plan: plans.latest()?,
            sequencer: sequencer.drain()?,
        };
        for o in core.step(inputs, shared::clock::now_ns(), wall_ms())? {
            send(o)?;
        }
    }
    send(core.stop(wall_ms()))
}
