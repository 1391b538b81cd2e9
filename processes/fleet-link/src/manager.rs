//! `forkmesh fleet run|task|status`: the fleet manager (VDA 5050's master
//! control) over Zenoh, a shell around `fleet::traffic::Manager`. It reads
//! every vehicle's state, connection and factsheet and their liveliness
//! tokens; it writes orders and instantActions, and answers the operator's
//! `fleet task` and `fleet status` as Zenoh queries.

use crate::{keys, transport};
use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use fleet::graph::{Footprint, Graph};
use fleet::traffic::{Manager, Outgoing, Resource, Task, TaskStatus};
use fleet::vda5050 as v;
use serde::{Deserialize, Serialize};
use shared::map::Map;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::sample::SampleKind;

#[derive(Args, Debug)]
pub struct RunArgs {
    /// The map whose via points, edges and stations are the roadmap.
    #[arg(long, default_value = "config/maps/warehouse.toml")]
    pub map: PathBuf,
    /// The vehicles of the fleet (their serial numbers), comma-separated;
    /// each joins at its first state, at the node it reports.
    #[arg(long, value_delimiter = ',', required = true)]
    pub vehicles: Vec<String>,
    /// A mission file whose `[[task]]`s are queued at start.
    #[arg(long)]
    pub mission: Option<PathBuf>,
    /// Where the manager listens (the vehicles' `[fleet] connect`).
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub listen: String,
    /// Write every message sent and received here, one JSON file each
    /// (the schema test validates them).
    #[arg(long)]
    pub messages: Option<PathBuf>,
    /// Stop once every task is done or failed, and this many were given.
    #[arg(long)]
    pub exit_after: Option<usize>,
    /// The trucks' vehicle.toml: their outline makes the zones of traffic
    /// control (nodes where two standing trucks would touch are one).
    /// Default: vehicle.toml of the config folder (FORKMESH_CONFIG_DIR, else
    /// config/).
    #[arg(long)]
    pub vehicle: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct TaskArgs {
    #[arg(long)]
    pub pallet: String,
    #[arg(long)]
    pub from: String,
    #[arg(long)]
    pub to: String,
    /// The manager's endpoint.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub connect: String,
}

#[derive(Args, Debug)]
pub struct StatusArgs {
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub connect: String,
    /// The status as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct SendArgs {
    /// The vehicle's serial number.
    #[arg(long)]
    pub serial: String,
    /// Its topic: order or instantActions.
    #[arg(long, default_value = keys::ORDER)]
    pub topic: String,
    /// The message, a JSON file (sent as it is: the vehicle checks it).
    pub file: PathBuf,
    /// The manager's endpoint (the vehicle is found through it).
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub connect: String,
}

/// A task as `fleet task` asks it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TaskAsk {
    pub pallet: String,
    pub from: String,
    pub to: String,
}

/// The manager's answer to `fleet task`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TaskAnswer {
    pub accepted: bool,
    pub id: String,
    pub reason: String,
}

/// `fleet status`: the vehicles, their orders, the tasks and the reservations.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Status {
    pub vehicles: Vec<VehicleLine>,
    pub tasks: Vec<TaskLine>,
    /// (resource, vehicle): `v4` or `v3-v4`.
    pub reservations: Vec<(String, String)>,
    pub events: Vec<String>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct VehicleLine {
    pub serial: String,
    /// Not seen yet (no state), online, or lost.
    pub connection: String,
    pub node: String,
    pub load: Option<String>,
    pub order: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TaskLine {
    pub id: String,
    pub pallet: String,
    pub from: String,
    pub to: String,
    pub status: String,
}

fn z(e: zenoh::Error) -> anyhow::Error {
    anyhow!("zenoh: {e}")
}

/// The manager's core and what the shell knows of the vehicles.
struct Fleet {
    mgr: Manager,
    expected: Vec<String>,
    joined: Vec<String>,
    lost: Vec<String>,
    /// The order last sent per vehicle.
    orders: std::collections::HashMap<String, String>,
    next_task: usize,
    events_seen: usize,
}

impl Fleet {
    fn status(&self) -> Status {
        let g = self.mgr.graph();
        let mut s = Status::default();
        for serial in &self.expected {
            let view = self.mgr.vehicles().iter().find(|v| &v.serial == serial);
            s.vehicles.push(VehicleLine {
                serial: serial.clone(),
                connection: if self.lost.contains(serial) {
                    "lost".into()
                } else if view.is_some() {
                    "online".into()
                } else {
                    "not seen".into()
                },
                node: view.map_or(String::new(), |v| g.nodes[v.node].name.clone()),
                load: view.and_then(|v| v.load.clone()),
                order: self.orders.get(serial).cloned().unwrap_or_default(),
            });
        }
        for (t, st) in self.mgr.tasks() {
            s.tasks.push(TaskLine {
                id: t.id.clone(),
                pallet: t.pallet.clone(),
                from: t.from.clone(),
                to: t.to.clone(),
                status: status_text(st),
            });
        }
        for (r, serial) in self.mgr.reservations() {
            let name = match r {
                Resource::Node(n) => g.nodes[n].name.clone(),
                Resource::Edge(e) => g.edges[e].name.clone(),
            };
            s.reservations.push((name, serial.to_string()));
        }
        s.events = self
            .mgr
            .events
            .iter()
            .rev()
            .take(20)
            .rev()
            .map(|e| e.text.clone())
            .collect();
        s
    }

    fn add(&mut self, ask: &TaskAsk) -> TaskAnswer {
        self.next_task += 1;
        let id = format!("t{}", self.next_task);
        match self.mgr.add_task(Task {
            id: id.clone(),
            pallet: ask.pallet.clone(),
            from: ask.from.clone(),
            to: ask.to.clone(),
        }) {
            Ok(_) => TaskAnswer {
                accepted: true,
                id,
                reason: "queued".into(),
            },
            Err(reason) => TaskAnswer {
                accepted: false,
                id,
                reason,
            },
        }
    }

    /// Every task has ended (done, failed, stranded, cut off, cancelled).
    fn finished(&self) -> bool {
        self.mgr.tasks().all(|(_, s)| {
            !matches!(
                s,
                TaskStatus::Queued
                    | TaskStatus::Assigned(_)
                    | TaskStatus::Running(_)
                    | TaskStatus::Carrying(_)
            )
        })
    }
}

pub fn status_text(s: &TaskStatus) -> String {
    match s {
        TaskStatus::Queued => "queued".into(),
        TaskStatus::Assigned(v) => format!("assigned to {v}"),
        TaskStatus::Running(v) => format!("running on {v}"),
        TaskStatus::Carrying(v) => format!("carried by {v}"),
        TaskStatus::Done(v) => format!("done by {v}"),
        TaskStatus::Stranded(v) => format!("stranded on {v}"),
        TaskStatus::Failed(why) => format!("failed: {why}"),
        TaskStatus::Cancelled => "cancelled".into(),
        TaskStatus::CutOff(v) => format!("cut off by {v}"),
    }
}

/// Writes every message into a folder, numbered in the order seen.
struct Wire {
    dir: Option<PathBuf>,
    n: usize,
}

impl Wire {
    fn keep(&mut self, kind: &str, serial: &str, json: &[u8]) {
        let Some(dir) = &self.dir else { return };
        self.n += 1;
        let file = dir.join(format!("{:05}-{kind}-{serial}.json", self.n));
        if let Err(e) = std::fs::write(&file, json) {
            tracing::warn!("{}: {e}", file.display());
        }
    }
}

pub fn run(args: RunArgs, stop: &AtomicBool) -> Result<()> {
    let map = Map::load(&args.map)?;
    let truck = match &args.vehicle {
        Some(f) => shared::config::VehicleConfig::load(f)?,
        None => shared::config::VehicleConfig::load_default()?,
    };
    let footprint = Footprint::of(&truck.geometry, truck.mission.approach_m);
    let graph = Arc::new(
        Graph::from_map_with_stations(&map)
            .with_context(|| format!("the roadmap of {}", args.map.display()))?
            .zoned(&map, &footprint),
    );
    for z in graph.zones() {
        println!("zone (one truck at a time): {}", z.join(" "));
    }
    let mut mgr = Manager::new(graph);
    // The vehicles' layers take pallet moves, not bare drives: no drive home.
    mgr.go_home = false;
    let mut fleet = Fleet {
        mgr,
        expected: args.vehicles.clone(),
        joined: Vec::new(),
        lost: Vec::new(),
        orders: Default::default(),
        next_task: 0,
        events_seen: 0,
    };
    if let Some(m) = &args.mission {
        let mission = shared::config::Mission::load(m)?;
        for t in &mission.tasks {
            let a = fleet.add(&TaskAsk {
                pallet: t.pallet.clone(),
                from: t.from.clone(),
                to: t.to.clone(),
            });
            if !a.accepted {
                bail!("{}: task {}: {}", m.display(), a.id, a.reason);
            }
        }
    }
    let mut wire = Wire {
        dir: args.messages.clone(),
        n: 0,
    };
    if let Some(d) = &args.messages {
        std::fs::create_dir_all(d).with_context(|| format!("create {}", d.display()))?;
    }
    let session = transport::open(std::slice::from_ref(&args.listen), &[])?;
    let states = session
        .declare_subscriber(keys::every_vehicle(keys::STATE))
        .wait()
        .map_err(z)?;
    let connections = session
        .declare_subscriber(keys::every_vehicle(keys::CONNECTION))
        .wait()
        .map_err(z)?;
    let factsheets = session
        .declare_subscriber(keys::every_vehicle(keys::FACTSHEET))
        .wait()
        .map_err(z)?;
    let alive = session
        .liveliness()
        .declare_subscriber(keys::every_vehicle(keys::CONNECTION))
        .history(true)
        .wait()
        .map_err(z)?;
    let task_q = session
        .declare_queryable(keys::MANAGER_TASK)
        .wait()
        .map_err(z)?;
    let status_q = session
        .declare_queryable(keys::MANAGER_STATUS)
        .wait()
        .map_err(z)?;
    println!(
        "fleet manager on {}: {} vehicle(s), {} task(s) queued",
        args.listen,
        args.vehicles.len(),
        fleet.mgr.tasks().count()
    );
    let mut given = fleet.mgr.tasks().count();
    let mut corrupt = 0u64;
    let start = Instant::now();
    let mut last_state_at: std::collections::HashMap<String, Instant> = Default::default();
    while !stop.load(Ordering::Relaxed) {
        let now_ms = crate::process::wall_ms();
        while let Some(s) = alive.try_recv().map_err(z)? {
            let key = s.key_expr().as_str().to_string();
            let Some(serial) = keys::serial_of(&key, keys::CONNECTION) else {
                continue;
            };
            if s.kind() == SampleKind::Delete && fleet.joined.iter().any(|j| j == serial) {
                let since = last_state_at
                    .get(serial)
                    .map_or(f64::NAN, |t| t.elapsed().as_secs_f64() * 1e3);
                println!("{serial} lost (liveliness token gone; last state {since:.0} ms ago)");
                fleet.lost.push(serial.to_string());
                let out = fleet.mgr.vehicle_lost(serial, now_ms);
                // The broker's last will in MQTT; here the manager says it.
                let c = v::Connection {
                    header: v::Header::new(0, now_ms, serial),
                    connection_state: v::ConnectionState::Connectionbroken,
                };
                let bytes = transport::json(&c)?;
                wire.keep("connection", serial, &bytes);
                session
                    .put(keys::vehicle(serial, keys::CONNECTION), bytes)
                    .wait()
                    .map_err(z)?;
                send(&session, &mut wire, &mut fleet, out)?;
            }
        }
        for (sub, kind) in [
            (&connections, keys::CONNECTION),
            (&factsheets, keys::FACTSHEET),
        ] {
            while let Some(s) = sub.try_recv().map_err(z)? {
                let key = s.key_expr().as_str().to_string();
                let serial = keys::serial_of(&key, kind).unwrap_or("unknown");
                wire.keep(kind, serial, &s.payload().to_bytes());
            }
        }
        while let Some(s) = states.try_recv().map_err(z)? {
            let bytes = s.payload().to_bytes();
            let state: v::State = match serde_json::from_slice(&bytes) {
                Ok(st) => st,
                Err(e) => {
                    corrupt += 1;
                    tracing::warn!("state {corrupt} not read, dropped: {e}");
                    continue;
                }
            };
            let serial = state.header.serial_number.clone();
            if !fleet.expected.contains(&serial) || fleet.lost.contains(&serial) {
                continue;
            }
            wire.keep("state", &serial, &bytes);
            last_state_at.insert(serial.clone(), Instant::now());
            if !fleet.joined.contains(&serial) {
                match fleet.mgr.add_vehicle(&serial, &state.last_node_id) {
                    Ok(()) => {
                        println!("{serial} joined at {}", state.last_node_id);
                        fleet.joined.push(serial.clone());
                    }
                    Err(e) => {
                        tracing::warn!("{e}");
                        continue;
                    }
                }
            }
            fleet.mgr.on_state(&state);
        }
        while let Some(q) = task_q.try_recv().map_err(z)? {
            let answer = match q
                .payload()
                .map(|p| serde_json::from_slice::<TaskAsk>(&p.to_bytes()))
            {
                Some(Ok(ask)) => {
                    let a = fleet.add(&ask);
                    given += usize::from(a.accepted);
                    println!(
                        "task {} {} from {} to {}: {}",
                        a.id, ask.pallet, ask.from, ask.to, a.reason
                    );
                    a
                }
                _ => TaskAnswer {
                    accepted: false,
                    id: String::new(),
                    reason: "not a task (JSON pallet, from, to)".into(),
                },
            };
            q.reply(keys::MANAGER_TASK, transport::json(&answer)?)
                .wait()
                .map_err(z)?;
        }
        while let Some(q) = status_q.try_recv().map_err(z)? {
            q.reply(keys::MANAGER_STATUS, transport::json(&fleet.status())?)
                .wait()
                .map_err(z)?;
        }
        let out = fleet.mgr.step(now_ms);
        send(&session, &mut wire, &mut fleet, out)?;
        for e in &fleet.mgr.events[fleet.events_seen..] {
            println!("{:.1} s: {}", start.elapsed().as_secs_f64(), e.text);
        }
        fleet.events_seen = fleet.mgr.events.len();
        if args.exit_after.is_some_and(|n| given >= n) && fleet.finished() {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let s = fleet.status();
    print_status(&s);
    let failed = s
        .tasks
        .iter()
        .filter(|t| !t.status.starts_with("done"))
        .count();
    if args.exit_after.is_some() && failed > 0 {
        bail!("{failed} task(s) not done");
    }
    Ok(())
}

fn send(
    session: &zenoh::Session,
    wire: &mut Wire,
    fleet: &mut Fleet,
    out: Vec<Outgoing>,
) -> Result<()> {
    for o in out {
        let serial = o.serial().to_string();
        let (topic, bytes) = match &o {
            Outgoing::Order(order) => {
                fleet.orders.insert(
                    serial.clone(),
                    format!("{} #{}", order.order_id, order.order_update_id),
                );
                (keys::ORDER, transport::json(order)?)
            }
            Outgoing::InstantActions(ia) => (keys::INSTANT_ACTIONS, transport::json(ia)?),
        };
        wire.keep(topic, &serial, &bytes);
        session
            .put(keys::vehicle(&serial, topic), bytes)
            .wait()
            .map_err(z)?;
    }
    Ok(())
}

/// One query to the manager and its answer.
fn ask<T: for<'de> Deserialize<'de>>(connect: &str, key: &str, payload: Vec<u8>) -> Result<T> {
    let session = transport::open(&[], &[connect.to_string()])?;
    ask_on(&session, connect, key, payload)
}

/// A tool's one session with the manager (`forkmesh fleet sim`): status and
/// task queries, and every vehicle's state as it goes by.
pub struct Client {
    session: zenoh::Session,
    connect: String,
    states: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
}

impl Client {
    pub fn open(connect: &str) -> Result<Self> {
        let session = transport::open(&[], &[connect.to_string()])?;
        let states = session
            .declare_subscriber(keys::every_vehicle(keys::STATE))
            .wait()
            .map_err(z)?;
        Ok(Self {
            session,
            connect: connect.to_string(),
            states,
        })
    }

    pub fn status(&self) -> Result<Status> {
        ask_on(
            &self.session,
            &self.connect,
            keys::MANAGER_STATUS,
            Vec::new(),
        )
    }

    pub fn task(&self, ask: &TaskAsk) -> Result<TaskAnswer> {
        ask_on(
            &self.session,
            &self.connect,
            keys::MANAGER_TASK,
            transport::json(ask)?,
        )
    }

    /// The vehicles' states received since the last call (serial, state);
    /// one that does not read is skipped.
    pub fn states(&self) -> Vec<(String, v::State)> {
        let mut out = Vec::new();
        while let Ok(Some(sample)) = self.states.try_recv() {
            let key = sample.key_expr().as_str();
            let Some(serial) = keys::serial_of(key, keys::STATE) else {
                continue;
            };
            if let Ok(s) = serde_json::from_slice(&sample.payload().to_bytes()) {
                out.push((serial.to_string(), s));
            }
        }
        out
    }

    pub fn close(self) {
        let _ = self.session.close().wait();
    }
}

fn ask_on<T: for<'de> Deserialize<'de>>(
    session: &zenoh::Session,
    connect: &str,
    key: &str,
    payload: Vec<u8>,
) -> Result<T> {
    // The connection comes up in the background: ask again until it answers.
    let deadline = Instant::now() + Duration::from_secs(5);
    while Instant::now() < deadline {
        let replies = session
            .get(key)
            .payload(payload.clone())
            .timeout(Duration::from_millis(500))
            .wait()
            .map_err(z)?;
        while let Ok(reply) = replies.recv() {
            if let Ok(sample) = reply.result() {
                return serde_json::from_slice(&sample.payload().to_bytes())
                    .with_context(|| format!("the manager's answer on {key}"));
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    bail!("no fleet manager answered on {connect} within 5 s")
}

pub fn task(args: &TaskArgs) -> Result<()> {
    let a: TaskAnswer = ask(
        &args.connect,
        keys::MANAGER_TASK,
        transport::json(&TaskAsk {
            pallet: args.pallet.clone(),
            from: args.from.clone(),
            to: args.to.clone(),
        })?,
    )?;
    if !a.accepted {
        bail!("task refused: {}", a.reason);
    }
    println!("task {} {}", a.id, a.reason);
    Ok(())
}

/// `fleet send`: one message, as written in the file, on the vehicle's
/// key, once the vehicle's subscriber is reached (a test's bad order, an
/// operator's instantActions by hand).
pub fn send_file(args: &SendArgs) -> Result<()> {
    if ![keys::ORDER, keys::INSTANT_ACTIONS].contains(&args.topic.as_str()) {
        bail!("--topic {}: order or instantActions", args.topic);
    }
    let bytes =
        std::fs::read(&args.file).with_context(|| format!("read {}", args.file.display()))?;
    serde_json::from_slice::<serde_json::Value>(&bytes)
        .with_context(|| format!("{}: not JSON", args.file.display()))?;
    let session = transport::open(&[], std::slice::from_ref(&args.connect))?;
    let key = keys::vehicle(&args.serial, &args.topic);
    let publisher = session.declare_publisher(&key).wait().map_err(z)?;
    // The vehicle is found through the manager (gossip) in the background.
    let deadline = Instant::now() + Duration::from_secs(5);
    while !publisher.matching_status().wait().map_err(z)?.matching() {
        if Instant::now() > deadline {
            bail!("no subscriber on {key} within 5 s (via {})", args.connect);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    publisher.put(bytes).wait().map_err(z)?;
    // Flushed before the session closes.
    session.close().wait().map_err(z)?;
    println!("sent {} on {key}", args.file.display());
    Ok(())
}

pub fn status(args: &StatusArgs) -> Result<()> {
    let s: Status = ask(&args.connect, keys::MANAGER_STATUS, Vec::new())?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        print_status(&s);
    }
    Ok(())
}

pub fn print_status(s: &Status) {
    println!(
        "{:<12} {:<10} {:<10} {:<8} order",
        "vehicle", "connection", "node", "load"
    );
    for v in &s.vehicles {
        println!(
            "{:<12} {:<10} {:<10} {:<8} {}",
            v.serial,
            v.connection,
            v.node,
            v.load.as_deref().unwrap_or("-"),
            v.order
        );
    }
    println!(
        "{:<6} {:<8} {:<10} {:<10} status",
        "task", "pallet", "from", "to"
    );
    for t in &s.tasks {
        println!(
            "{:<6} {:<8} {:<10} {:<10} {}",
            t.id, t.pallet, t.from, t.to, t.status
        );
    }
    let r: Vec<String> = s
        .reservations
        .iter()
        .map(|(r, v)| format!("{r}:{v}"))
        .collect();
    println!("reservations: {}", r.join(" "));
}
