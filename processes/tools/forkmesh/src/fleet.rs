//! `forkmesh fleet messages` and `forkmesh bench fleet`: shells around the
//! fleet crate's pure core (its scripted run, its step simulation).

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use fleet::graph::Graph;
use fleet::sim::World;
use fleet::traffic::{Outgoing, TaskStatus};
use hdrhistogram::Histogram;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

#[derive(Subcommand)]
pub enum FleetCommand {
    /// Write every kind of VDA 5050 message the fleet manager and the
    /// vehicle core produce in a scripted run, one JSON file each.
    Messages {
        #[arg(long)]
        out: PathBuf,
    },
    /// The fleet manager over Zenoh: assigns tasks, sends orders, keeps
    /// the vehicles (`forkmesh up --fleet`) out of each other's way.
    Run(fleet_link::manager::RunArgs),
    /// Give the running manager a task (move a pallet between stations).
    Task(fleet_link::manager::TaskArgs),
    /// The running manager's vehicles, their orders, the tasks and the reservations.
    Status(fleet_link::manager::StatusArgs),
    /// Put one VDA 5050 message from a JSON file on a vehicle's key (order
    /// or instantActions), as it is: the vehicle checks it.
    Send(fleet_link::manager::SendArgs),
    /// The simulator of several trucks in one world: each vehicle's
    /// devices in DIR/<serial>, its sim/truth in its own domain.
    World(crate::fleet_sim::WorldArgs),
    /// Simulate a fleet: the world, N vehicle meshes (`up --fleet`) and
    /// the manager; runs the mission's tasks and prints a summary per task
    /// and per vehicle.
    Sim(crate::fleet_sim::SimArgs),
}

pub fn run(cmd: FleetCommand) -> Result<()> {
    match cmd {
        FleetCommand::Messages { out } => messages(&out),
        FleetCommand::Run(args) => {
            shared::logging::init("fleet");
            // The manager runs no iceoryx2 node: Ctrl-C and SIGTERM stop it
            // at its next round.
            shared::stop::install();
            fleet_link::manager::run(args, shared::stop::flag())
        }
        FleetCommand::Task(args) => fleet_link::manager::task(&args),
        FleetCommand::Status(args) => fleet_link::manager::status(&args),
        FleetCommand::Send(args) => fleet_link::manager::send_file(&args),
        FleetCommand::World(args) => crate::fleet_sim::world(&args),
        FleetCommand::Sim(args) => {
            shared::logging::init("fleet-sim");
            crate::fleet_sim::sim(args)
        }
    }
}

fn messages(out: &std::path::Path) -> Result<()> {
    let sent = fleet::script::messages().map_err(|e| anyhow::anyhow!("the scripted run: {e}"))?;
    std::fs::create_dir_all(out).with_context(|| format!("create {}", out.display()))?;
    let mut kinds = std::collections::BTreeMap::<&str, usize>::new();
    for (i, m) in sent.iter().enumerate() {
        let file = out.join(format!("{:04}-{}-{}.json", i + 1, m.kind, m.serial));
        let text = serde_json::to_string_pretty(&m.json)?;
        std::fs::write(&file, text).with_context(|| format!("write {}", file.display()))?;
        *kinds.entry(m.kind).or_default() += 1;
    }
    let list: Vec<String> = kinds.iter().map(|(k, n)| format!("{n} {k}")).collect();
    println!(
        "{} messages in {}: {}",
        sent.len(),
        out.display(),
        list.join(", ")
    );
    Ok(())
}

#[derive(Args)]
pub struct BenchArgs {
    /// Fleet sizes to measure, comma-separated.
    #[arg(long, default_value = "3,20,100", value_delimiter = ',')]
    vehicles: Vec<usize>,
    /// Pallet moves per vehicle in each run.
    #[arg(long, default_value_t = 5)]
    tasks_per_vehicle: usize,
}

/// The manager's planning time: every planning round of the step
/// simulation is timed; a round that started new orders counts its time
/// once per order (assignment, routing, tickets, release and the message).
pub fn bench(args: BenchArgs) -> Result<()> {
    if args.vehicles.is_empty() || args.vehicles.contains(&0) {
        bail!("--vehicles: fleet sizes of 1 or more");
    }
    if cfg!(debug_assertions) {
        eprintln!("note: a debug build; the figures are for release builds (cargo run --release)");
    }
    println!(
        "{:>8} {:>9} {:>7} {:>7} {:>11} {:>11} {:>11} {:>11} {:>9}",
        "vehicles",
        "grid",
        "done",
        "orders",
        "order p50",
        "order p99",
        "round p50",
        "round p99",
        "sim s"
    );
    for &n in &args.vehicles {
        let side = ((4 * n) as f64).sqrt().ceil().max(8.0) as usize;
        let graph = Arc::new(Graph::grid(side, side, 4.0));
        let spurs: Vec<String> = (0..side * side)
            .map(|i| format!("s{}_{}", i % side, i / side))
            .collect();
        let mut order = (0..spurs.len()).collect::<Vec<_>>();
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut below = |k: usize| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed % k as u64) as usize
        };
        for i in (1..order.len()).rev() {
            order.swap(i, below(i + 1));
        }
        let homes: Vec<(String, String)> = (0..n)
            .map(|i| (format!("t{i}"), spurs[order[i]].clone()))
            .collect();
        let refs: Vec<(&str, &str)> = homes
            .iter()
            .map(|(a, b)| (a.as_str(), b.as_str()))
            .collect();
        let mut world = World::new(Arc::clone(&graph), &refs).map_err(anyhow::Error::msg)?;
        let stations: Vec<&String> = order[n..].iter().map(|&i| &spurs[i]).collect();
        let total = n * args.tasks_per_vehicle;
        // Stopped after an hour of simulated time: the figures then are of
        // the rounds until then, and "done" says how far it got.
        let mut added = 0;
        let mut per_order = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3)?;
        let mut per_round = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3)?;
        let mut orders = 0;
        let start_ms = world.now_ms;
        let limit_ms = start_ms + 3_600_000;
        loop {
            // Keep about one open task per vehicle: tasks arrive as others end.
            let mut open = world
                .manager
                .tasks()
                .filter(|(_, s)| !matches!(s, TaskStatus::Done(_)))
                .count();
            while added < total && open < n {
                open += 1;
                let a = below(stations.len());
                let b = (a + 1 + below(stations.len() - 1)) % stations.len();
                world
                    .task(
                        &format!("T{added}"),
                        &format!("P{added}"),
                        stations[a],
                        stations[b],
                    )
                    .map_err(anyhow::Error::msg)?;
                added += 1;
            }
            let mut timed = (0u64, 0usize);
            world
                .tick_with(|m, now| {
                    let t0 = Instant::now();
                    let out = m.step(now);
                    timed.0 = t0.elapsed().as_nanos() as u64;
                    timed.1 = out
                        .iter()
                        .filter(|o| matches!(o, Outgoing::Order(o) if o.order_update_id == 0))
                        .count();
                    out
                })
                .map_err(anyhow::Error::msg)?;
            per_round.record(timed.0.max(1))?;
            if timed.1 > 0 {
                orders += timed.1;
                let each = (timed.0 / timed.1 as u64).max(1);
                for _ in 0..timed.1 {
                    per_order.record(each)?;
                }
            }
            if added == total && world.manager.settled() && world.manager.at_rest() {
                break;
            }
            if world.now_ms > limit_ms {
                break;
            }
        }
        let done = world
            .manager
            .tasks()
            .filter(|(_, s)| matches!(s, TaskStatus::Done(_)))
            .count();
        if done < added {
            // Where it stands still: who waits for what, and what the rest do.
            for w in world.manager.waits().iter().take(12) {
                eprintln!("  {w}");
            }
            for line in world.manager.chain_ends().iter().take(12) {
                eprintln!("  end of a chain: {line}");
                let serial = line.split(' ').next().unwrap_or("");
                if let Some(l) = world.links.iter().find(|l| l.serial == serial) {
                    let ahead: Vec<String> = l
                        .ahead()
                        .iter()
                        .map(|n| format!("{}{}", n.node_id, if n.released { "" } else { "*" }))
                        .collect();
                    eprintln!(
                        "    its link: order {} node {} edge {:?} paused {} action {} held_up {} ahead {}",
                        l.order_id(),
                        l.node(),
                        l.on_edge(),
                        l.paused(),
                        l.action_running(),
                        l.held_up(),
                        ahead.join(" ")
                    );
                }
            }
            for line in world.manager.idle_report().iter().take(12) {
                eprintln!("  {line}");
            }
        }
        let us = |h: &Histogram<u64>, q: f64| h.value_at_quantile(q) as f64 / 1000.0;
        println!(
            "{:>8} {:>9} {:>7} {:>7} {:>9.1}us {:>9.1}us {:>9.1}us {:>9.1}us {:>9.0}",
            n,
            format!("{side}x{side}"),
            format!("{done}/{added}"),
            orders,
            us(&per_order, 0.5),
            us(&per_order, 0.99),
            us(&per_round, 0.5),
            us(&per_round, 0.99),
            (world.now_ms - start_ms) as f64 / 1000.0
        );
    }
    Ok(())
}
