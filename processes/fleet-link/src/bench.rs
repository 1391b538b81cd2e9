//! `forkmesh bench fleet-link`: what Zenoh costs the fleet's messages on
//! loopback. Two sessions in one process, the manager's listening and the
//! vehicle's connecting over TCP (as `fleet run` and the fleet link do);
//! the order is the manager core's own, the vehicle side the link core
//! (`Link::on_order`, then its state). One clock for both ends, so:
//!
//! - order -> accepted: the manager's put, to the vehicle's core having
//!   read the JSON and accepted the order;
//! - state -> seen: the vehicle's put of its state, to the manager having
//!   read it.
//!
//! Not in it: the vehicle's mesh (the task's way through iceoryx2 to the
//! deliberative layer) and the link's 50 ms loop, which adds up to 50 ms
//! to both in the process.

use crate::{keys, transport};
use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use fleet::graph::Graph;
use fleet::link::{Link, Verdict};
use fleet::traffic::{Manager, Outgoing, Task};
use fleet::vda5050 as v;
use hdrhistogram::Histogram;
use shared::map::Map;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc;
use std::time::{Duration, Instant};
use zenoh::Wait;

#[derive(Args, Debug)]
pub struct BenchArgs {
    #[arg(long, default_value = "config/maps/warehouse.toml")]
    pub map: PathBuf,
    /// Orders sent, one at a time.
    #[arg(long, default_value_t = 1000)]
    pub orders: usize,
    /// Between two orders, ms.
    #[arg(long, default_value_t = 10)]
    pub period_ms: u64,
    /// The manager's endpoint.
    #[arg(long, default_value = "tcp/127.0.0.1:7448")]
    pub listen: String,
}

fn z(e: zenoh::Error) -> anyhow::Error {
    anyhow!("zenoh: {e}")
}

pub fn bench(args: &BenchArgs) -> Result<()> {
    let map = Map::load(&args.map)?;
    let graph = Arc::new(
        Graph::from_map_with_stations(&map)
            .with_context(|| format!("the roadmap of {}", args.map.display()))?,
    );
    let serial = "bench1";
    let home = graph.nodes[0].name.clone();
    // The order: the manager core's own, for the map's first pallet.
    let mut mgr = Manager::new(Arc::clone(&graph));
    mgr.go_home = false;
    mgr.add_vehicle(serial, &home).map_err(|e| anyhow!(e))?;
    let p = map
        .pallets
        .first()
        .ok_or_else(|| anyhow!("{}: no pallet", args.map.display()))?;
    let to = map
        .stations
        .iter()
        .find(|s| s.name != p.station)
        .ok_or_else(|| anyhow!("{}: one station only", args.map.display()))?;
    mgr.add_task(Task {
        id: "t1".into(),
        pallet: p.name.clone(),
        from: p.station.clone(),
        to: to.name.clone(),
    })
    .map_err(|e| anyhow!(e))?;
    let order = mgr
        .step(crate::process::wall_ms())
        .into_iter()
        .find_map(|o| match o {
            Outgoing::Order(o) => Some(o),
            _ => None,
        })
        .ok_or_else(|| anyhow!("the manager made no order"))?;

    let manager = transport::open(std::slice::from_ref(&args.listen), &[])?;
    let vehicle = transport::open(&[], std::slice::from_ref(&args.listen))?;
    let epoch = Instant::now();
    let ns = move || epoch.elapsed().as_nanos() as u64;
    let orders_pub = manager
        .declare_publisher(keys::vehicle(serial, keys::ORDER))
        .wait()
        .map_err(z)?;
    let states = manager
        .declare_subscriber(keys::every_vehicle(keys::STATE))
        .wait()
        .map_err(z)?;
    let orders_sub = vehicle
        .declare_subscriber(keys::vehicle(serial, keys::ORDER))
        .wait()
        .map_err(z)?;
    let state_pub = vehicle
        .declare_publisher(keys::vehicle(serial, keys::STATE))
        .wait()
        .map_err(z)?;
    let deadline = Instant::now() + Duration::from_secs(10);
    while !orders_pub.matching_status().wait().map_err(z)?.matching()
        || !state_pub.matching_status().wait().map_err(z)?.matching()
    {
        if Instant::now() > deadline {
            bail!(
                "the two sessions did not meet on {} within 10 s",
                args.listen
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }

    // The vehicle: each order to a fresh link core at the order's start
    // (every order is a new one), then its state; (accepted, state put).
    let (times_tx, times_rx) = mpsc::channel::<(u64, u64)>();
    let g = Arc::clone(&graph);
    let start = g
        .node(&order.nodes[0].node_id)
        .ok_or_else(|| anyhow!("the order starts off the map"))?;
    let n = args.orders;
    let side = std::thread::spawn(move || -> Result<()> {
        for _ in 0..n {
            let sample = orders_sub.recv().map_err(z)?;
            let o: v::Order = serde_json::from_slice(&sample.payload().to_bytes())?;
            let mut link = Link::new(serial, Arc::clone(&g), start);
            if link.on_order(&o) != Verdict::Accepted {
                bail!("order {} not accepted: {:?}", o.order_id, link.errors());
            }
            let accepted = ns();
            let s = link.state(crate::process::wall_ms());
            let published = ns();
            state_pub.put(transport::json(&s)?).wait().map_err(z)?;
            let _ = times_tx.send((accepted, published));
        }
        Ok(())
    });
    let mut to_accept = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3)?;
    let mut to_seen = to_accept.clone();
    for i in 0..n {
        let mut o = order.clone();
        o.order_id = format!("bench-{i}");
        o.header.header_id = i as u32;
        let bytes = transport::json(&o)?;
        let sent = ns();
        orders_pub.put(bytes).wait().map_err(z)?;
        let sample = states
            .recv_timeout(Duration::from_secs(5))
            .map_err(z)?
            .ok_or_else(|| anyhow!("no state for order {i} within 5 s"))?;
        let _: v::State = serde_json::from_slice(&sample.payload().to_bytes())?;
        let seen = ns();
        let (accepted, published) = times_rx.recv_timeout(Duration::from_secs(5))?;
        to_accept.record(accepted.saturating_sub(sent).max(1))?;
        to_seen.record(seen.saturating_sub(published).max(1))?;
        std::thread::sleep(Duration::from_millis(args.period_ms));
    }
    side.join()
        .map_err(|_| anyhow!("the vehicle side panicked"))??;
    let us = |h: &Histogram<u64>, q: f64| h.value_at_quantile(q) as f64 / 1e3;
    println!(
        "{} orders over Zenoh on {} (order {} bytes, state {} bytes)",
        n,
        args.listen,
        transport::json(&order)?.len(),
        transport::json(&Link::new(serial, Arc::clone(&graph), start).state(0))?.len()
    );
    for (what, h) in [
        ("order -> accepted", &to_accept),
        ("state -> seen", &to_seen),
    ] {
        println!(
            "{what:<18} p50 {:>7.0} us  p99 {:>7.0} us  max {:>7.0} us",
            us(h, 0.5),
            us(h, 0.99),
            h.max() as f64 / 1e3
        );
    }
    manager.close().wait().map_err(z)?;
    vehicle.close().wait().map_err(z)?;
    Ok(())
}
