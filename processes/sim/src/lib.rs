//! Simulator: emulates the vehicle and every device at the protocol level.
//! A physics loop steps the vehicle model (1)-(7) under the PLC's logic; one
//! thread per device serves its protocol on a pseudo-terminal (NAV200, URG-04LX,
//! PLC over Modbus RTU), so the real drivers run unchanged. Publishes sim/truth.
//! Pallets ride on the fork (pallet.rs); a mission's events play (events.rs).
//! [`run_world`] serves several trucks in one world (each its own domain and
//! devices, one set of pallets, each sees the others' bodies).

pub mod camera;
pub mod devices;
pub mod events;
pub mod pallet;
pub mod plc;
pub mod pty;
pub mod world;

use anyhow::{Context, Result};
use codecs::plc::{Inputs, PlcRegisters, cdeg_from_rad, mm_from_m};
use events::{Change, Events, What};
use model::{ModelParams, PlantState, Setpoints, Vehicle};
use pallet::{Fork, Happened, Pallets, Truck};
use plc::{PlcLogic, PlcOutput};
use shared::config::{EventSpec, Mission, VehicleConfig};
use shared::geometry::Pose2;
use shared::ipc::{Domain, Mesh};
use shared::map::Map;
use shared::msg::SimTruth;
use shared::topics;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use world::{Bodies, Contact, Outline, World};

/// Contacts closer together than this are one collision.
const CONTACT_GAP_S: f64 = 0.5;

/// Everything the physics loop and the device threads share.
pub struct SimState {
    pub vehicle: Vehicle,
    pub plc: PlcLogic,
    /// The PLC's Modbus registers: holding as the bridge last wrote them,
    /// inputs as the PLC last measured.
    pub regs: PlcRegisters,
    /// What the PLC decided in its last cycle.
    pub plc_out: PlcOutput,
    pub estop: bool,
    pub contact: Contact,
    /// Wall and obstacle contacts, and pallet strikes.
    pub collisions: u32,
    /// When the body last touched something (sim time).
    pub last_contact_s: f64,
    pub sim_time_s: f64,
    /// Contacts with another truck's body (in `collisions` too).
    pub truck_collisions: u32,
    /// Tines that struck a pallet outside its pockets.
    pub pallet_strikes: u32,
    /// A strike presses the front bumper for one step only (the vehicle is put
    /// back at once): held here until the PLC's next cycle has seen it.
    pub bumper_pulse: bool,
    pub events: Events,
    /// sim/control: the e-stop pressed by a test, and the link cuts (the sim
    /// time each ends, per device: NAV200, LRF, PLC).
    pub control_estop: bool,
    pub cut_until_s: [f64; 3],
    /// Disks placed by sim/control that go again: (world id, sim time).
    pub control_disks: Vec<(usize, f64)>,
    pub control_disks_made: usize,
}

/// Read-only context of the device threads.
pub struct Sim {
    pub cfg: VehicleConfig,
    pub world: World,
    pub state: Mutex<SimState>,
    /// The world's pallets, shared by every truck of it. Locked after
    /// `state`, never before.
    pub pallets: Arc<Mutex<Pallets>>,
    /// This truck's index in its world (0 alone).
    pub truck: Truck,
    pub start: Instant,
    pub stop: AtomicBool,
}

impl Sim {
    pub fn new(cfg: VehicleConfig, map: Map) -> Self {
        let start_pose = Pose2::new(map.start.x_m, map.start.y_m, map.start.theta_rad);
        let pallets = Pallets::from_map(&map, Fork::from_geometry(&cfg.geometry));
        let world = World::new(map);
        Self::with_world(cfg, world, start_pose, 0, Arc::new(Mutex::new(pallets)))
    }

    /// Truck `truck` of a world, starting at `start_pose`, with the world's
    /// pallets.
    pub fn with_world(
        cfg: VehicleConfig,
        world: World,
        start_pose: Pose2,
        truck: Truck,
        pallets: Arc<Mutex<Pallets>>,
    ) -> Self {
        let vehicle = Vehicle::new(
            ModelParams::from_config(&cfg),
            PlantState {
                x_m: start_pose.x,
                y_m: start_pose.y,
                theta_rad: start_pose.theta,
                ..Default::default()
            },
        );
        let plc = PlcLogic::new(cfg.plc.watchdog_ms);
        Self {
            state: Mutex::new(SimState {
                vehicle,
                plc,
                regs: PlcRegisters::new(),
                plc_out: PlcOutput {
                    setpoints: Setpoints::default(),
                    motors_enabled: true,
                    status: 0,
                },
                estop: false,
                contact: Contact {
                    front: false,
                    rear: false,
                    clearance_m: f64::INFINITY,
                    truck: false,
                },
                collisions: 0,
                last_contact_s: f64::NEG_INFINITY,
                sim_time_s: 0.0,
                truck_collisions: 0,
                pallet_strikes: 0,
                bumper_pulse: false,
                control_estop: false,
                cut_until_s: [0.0; 3],
                control_disks: Vec::new(),
                control_disks_made: 0,
                events: Events::default(),
            }),
            world,
            pallets,
            truck,
            cfg,
            start: Instant::now(),
            stop: AtomicBool::new(false),
        }
    }

    /// The mission's events to play.
    pub fn with_events(self, specs: Vec<EventSpec>) -> Self {
        self.lock().events = Events::new(specs);
        self
    }

    pub fn outline(&self) -> Outline {
        outline_of(&self.cfg.geometry)
    }

    pub fn lock(&self) -> std::sync::MutexGuard<'_, SimState> {
        // A device thread that panicked must not take the physics down with it.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The world's pallets (take `lock` first when both are needed).
    pub fn pallets(&self) -> std::sync::MutexGuard<'_, Pallets> {
        self.pallets.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub fn elapsed_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    pub fn stopping(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// One physics step of `dt` at simulated time `t`: the mission's events,
    /// PLC cycle when due, model step, collision check (a collision, a pallet
    /// struck by the tines included, stops the vehicle where it is), pallets.
    pub fn step(&self, t: f64, dt: f64, plc_due: bool) {
        let outline = self.outline();
        let mut s = self.lock();
        let at = pose_of(&s.vehicle.state);
        let changes = s.events.step(t, &at, &outline);
        for c in changes {
            self.apply(&mut s, c);
        }
        if !s.control_disks.is_empty() {
            let world = &self.world;
            s.control_disks.retain(|&(id, end)| {
                let keep = t < end;
                if !keep {
                    world.remove(id);
                    tracing::info!("control: disk {id} gone");
                }
                keep
            });
        }
        let fork = s.vehicle.state.fork_m;
        if plc_due {
            let bumpers = (s.contact.front || s.bumper_pulse, s.contact.rear);
            s.bumper_pulse = false;
            let inputs = plc::PlcInputs {
                bumpers,
                estop: s.estop,
                fork_m: fork,
                load: self.pallets().load_of(self.truck),
                speed_mps: s.vehicle.state.v_mps,
            };
            let holding = s.regs.holding();
            s.plc_out = s.plc.cycle(t, &holding, &inputs);
            s.vehicle.motors_enabled = s.plc_out.motors_enabled;
        }
        let before = s.vehicle.state;
        let sp = s.plc_out.setpoints;
        s.vehicle.step(sp, dt);
        let pose = pose_of(&s.vehicle.state);
        let mut contact = self.world.contact(&outline, &pose, t);
        // One collision per contact: the pose is put back each step, so the
        // contact flickers while the vehicle keeps pressing (until the PLC's
        // bumper latch stops it); it counts again only after 0.5 s clear.
        let touching = contact.front || contact.rear;
        if touching && t - s.last_contact_s > CONTACT_GAP_S {
            s.collisions += 1;
            if contact.truck {
                s.truck_collisions += 1;
            }
            tracing::warn!(
                "collision{} at ({:.2}, {:.2}) speed {:.2} m/s",
                if contact.truck { " with a truck" } else { "" },
                pose.x,
                pose.y,
                before.v_mps
            );
        }
        // A wall contact puts the vehicle back: the pallets stay as they were.
        if !(contact.front || contact.rear) {
            let fork_now = s.vehicle.state.fork_m;
            let out = self.pallets().step_truck(self.truck, &pose, fork_now);
            if out.refused {
                contact.front = true;
                contact.clearance_m = 0.0;
            }
            for h in out.happened {
                self.report(&mut s, h, before.v_mps);
            }
        }
        if contact.front || contact.rear {
            // The body cannot pass through: restore the pose, keep the steering.
            let steer = s.vehicle.state.steer_rad;
            s.vehicle.state = PlantState {
                steer_rad: steer,
                v_mps: 0.0,
                ..before
            };
            s.vehicle.halt();
        }
        if contact.front || contact.rear {
            s.last_contact_s = t;
        }
        s.contact = contact;
        if let Some((bodies, me)) = self.world.bodies() {
            bodies.set(me, pose_of(&s.vehicle.state));
        }
        s.sim_time_s = t;
        // The encoders are counted in hardware: the registers are always current.
        let v = s.vehicle.state;
        let inputs = Inputs {
            // The traction counter wraps like the PLC's 32-bit register.
            traction_ticks: (v.odometer_m * self.cfg.plc.ticks_per_m).round() as i64 as i32,
            steer_cdeg: cdeg_from_rad(v.steer_rad),
            fork_mm: mm_from_m(v.fork_m),
            status: s.plc_out.status,
            heartbeat_echo: s.regs.holding().heartbeat,
        };
        s.regs.set_inputs(&inputs);
    }

    /// A mission event's change, into the world or onto the e-stop.
    fn apply(&self, s: &mut SimState, c: Change) {
        tracing::info!("{c}");
        match c.what {
            What::Obstacle(disk, _) => self.world.add_disk(c.id, disk),
            What::Walls(segments, _) => self.world.add_segments(c.id, &segments),
            What::Gone(_) => self.world.remove(c.id),
            What::EstopPressed(_) | What::EstopReleased => {
                s.estop = s.events.estop() || s.control_estop
            }
            What::Held => {}
        }
    }

    /// A sim/control action at sim time `t`.
    pub fn control(&self, c: &shared::msg::SimControl, t: f64) {
        use shared::msg::sim_control as k;
        let mut s = self.lock();
        let secs = f64::from(c.duration_ms) / 1000.0;
        match c.kind {
            k::ESTOP_PRESS | k::ESTOP_RELEASE => {
                s.control_estop = c.kind == k::ESTOP_PRESS;
                s.estop = s.events.estop() || s.control_estop;
                tracing::info!(
                    "control: e-stop {}",
                    if s.control_estop {
                        "pressed"
                    } else {
                        "released"
                    }
                );
            }
            k::CUT if usize::from(c.device) < 3 => {
                s.cut_until_s[usize::from(c.device)] = t + secs;
                tracing::info!("control: link {} cut for {secs} s", c.device);
            }
            k::DISK if [c.x_m, c.y_m, c.r_m].iter().all(|v| v.is_finite()) && c.r_m > 0.0 => {
                // Ids above the mission's events.
                s.control_disks_made += 1;
                let id = 1_000_000 + s.control_disks_made;
                self.world.add_disk(id, (c.x_m, c.y_m, c.r_m));
                if c.duration_ms > 0 {
                    s.control_disks.push((id, t + secs));
                }
                tracing::info!("control: disk ({}, {}, {})", c.x_m, c.y_m, c.r_m);
            }
            other => tracing::warn!("control: unknown action {other} refused"),
        }
    }

    /// The device's line is cut (sim/control) at sim time `t`.
    pub fn cut(&self, device: shared::config::Device, t: f64) -> bool {
        let i = match device {
            shared::config::Device::Nav200 => 0,
            shared::config::Device::Lrf => 1,
            shared::config::Device::Plc => 2,
        };
        t < self.lock().cut_until_s[i]
    }

    /// What a pallet step did, into the counters and the log.
    fn report(&self, s: &mut SimState, h: Happened, v_mps: f64) {
        let name = |i: usize| self.pallets().items[i].name.clone();
        match h {
            Happened::Strike(i) => {
                tracing::warn!("the tines struck pallet {} at {v_mps:.2} m/s", name(i));
                s.collisions += 1;
                s.pallet_strikes += 1;
                s.bumper_pulse = true;
            }
            Happened::Attached(i) => tracing::info!("pallet {} on the fork", name(i)),
            Happened::SetDown(i, z) => tracing::info!("pallet {} set down at z {z:.3} m", name(i)),
        }
    }

    pub fn truth(&self, seq: u64) -> SimTruth {
        let s = self.lock();
        let v = &s.vehicle.state;
        let mut truth = SimTruth {
            stamp_ns: shared::clock::now_ns(),
            seq,
            sim_time_s: s.sim_time_s,
            x_m: v.x_m,
            y_m: v.y_m,
            theta_rad: v.theta_rad,
            v_mps: v.v_mps,
            steer_rad: v.steer_rad,
            fork_m: v.fork_m,
            odometer_m: v.odometer_m,
            plc_setpoint_v_mps: s.plc_out.setpoints.v_mps,
            plc_setpoint_steer_rad: s.plc_out.setpoints.steer_rad,
            plc_status: s.plc_out.status,
            contact: s.contact.front || s.contact.rear,
            collisions: s.collisions,
            clearance_m: s.contact.clearance_m,
            ..Default::default()
        };
        let pallets = self.pallets();
        for (slot, p) in truth.pallets.iter_mut().zip(&pallets.items) {
            *slot = shared::msg::PalletTruth {
                x_m: p.pose.x_m,
                y_m: p.pose.y_m,
                theta_rad: p.pose.theta_rad,
                z_m: p.pose.z_m,
                tag_id: p.tag_id,
                carried: p.carried(),
                engaged: p.engaged(),
            };
        }
        truth.pallet_count = pallets.items.len().min(shared::msg::MAX_PALLETS) as u32;
        truth.pallet_strikes = s.pallet_strikes;
        truth
    }
}

pub fn pose_of(s: &PlantState) -> Pose2 {
    Pose2::new(s.x_m, s.y_m, s.theta_rad)
}

/// Run the simulator until SIGINT / SIGTERM.
pub fn run(cfg: &VehicleConfig, domain: &Domain) -> Result<()> {
    let mission = if cfg.site.mission.as_os_str().is_empty() {
        None
    } else {
        Some(Mission::load(&cfg.site.mission).context("the mission (vehicle.toml site.mission)")?)
    };
    // The map the mission is written for, else vehicle.toml's: the same rule
    // as the deliberative layer's (deliberative::process::mission_and_map).
    let map_file = mission
        .as_ref()
        .and_then(|m| m.map.clone())
        .unwrap_or_else(|| cfg.site.map.clone());
    let map = Map::load(&map_file)?;
    tracing::info!("map `{}` from {}", map.name, map_file.display());
    let events = match mission {
        Some(m) => {
            tracing::info!(
                "mission `{}` from {}: {} event(s)",
                m.name,
                cfg.site.mission.display(),
                m.events.len()
            );
            m.events
        }
        None => Vec::new(),
    };
    let sim = Arc::new(Sim::new(cfg.clone(), map).with_events(events));
    serve(&sim, domain)
}

/// One truck of a world of several: its configuration (its own devices
/// folder and serial paths), its domain, where it starts.
pub struct WorldTruck {
    pub cfg: VehicleConfig,
    pub domain: Domain,
    pub start: Pose2,
}

/// The body outline of a vehicle of this geometry.
pub fn outline_of(g: &shared::config::Geometry) -> Outline {
    Outline {
        front_m: g.front_m,
        rear_m: g.rear_m,
        half_width_m: g.width_m / 2.0,
    }
}

/// Serve several trucks in one world until SIGINT / SIGTERM: each its own
/// physics loop, devices and sim/truth in its own domain, one set of
/// pallets, each seeing the others' bodies. No mission events: a fleet's
/// world is the map. When one truck's loop ends (a signal, an error), all
/// stop.
pub fn run_world(map: Map, trucks: Vec<WorldTruck>) -> Result<()> {
    let first = trucks.first().context("a world needs a truck")?;
    let fork = Fork::from_geometry(&first.cfg.geometry);
    let pallets = Arc::new(Mutex::new(Pallets::from_map(&map, fork)));
    let bodies = Arc::new(Bodies::new(
        trucks
            .iter()
            .map(|t| (outline_of(&t.cfg.geometry), t.start))
            .collect(),
    ));
    let mut sims = Vec::new();
    for (i, t) in trucks.iter().enumerate() {
        let world = World::shared(map.clone(), bodies.clone(), i);
        let sim = Sim::with_world(t.cfg.clone(), world, t.start, i, pallets.clone());
        sims.push(Arc::new(sim));
    }
    let all = Arc::new(sims.clone());
    let mut threads = Vec::new();
    for (i, (sim, t)) in sims.into_iter().zip(trucks).enumerate() {
        let all = all.clone();
        let th = std::thread::Builder::new()
            .name(format!("truck{i}"))
            .spawn(move || {
                let result = serve(&sim, &t.domain);
                if let Err(e) = &result {
                    tracing::error!("truck {i} (domain {}): {e:#}", t.domain.prefix);
                }
                for s in all.iter() {
                    s.stop.store(true, Ordering::Relaxed);
                }
                result
            })?;
        threads.push(th);
    }
    let mut result = Ok(());
    for th in threads {
        let r = th
            .join()
            .unwrap_or_else(|_| Err(anyhow::anyhow!("a truck's loop panicked")));
        if result.is_ok() {
            result = r;
        }
    }
    result
}

/// One truck's physics loop, its device emulators and camera view, until
/// a signal or its `stop`.
fn serve(sim: &Arc<Sim>, domain: &Domain) -> Result<()> {
    let cfg = &sim.cfg;
    let mesh = Mesh::open("sim", domain)?;
    let truth_pub = mesh.publisher(topics::SIM_TRUTH)?;

    let control = mesh.subscriber(topics::SIM_CONTROL)?;
    let mut threads = devices::spawn_all(sim).context("start the device emulators")?;
    threads.extend(camera::spawn(sim, domain)?);

    let dt = 1.0 / cfg.sim.physics_hz;
    let plc_period = 1.0 / cfg.plc.rate_hz;
    let truth_period = 1.0 / cfg.sim.truth_hz;
    let (mut t, mut next_plc, mut next_truth, mut seq) = (0.0, 0.0, 0.0, 0u64);
    let mut ticks = 0u64;
    while !sim.stopping() {
        // Real time: catch up in steps of dt, but never more than 50 ms at once.
        let now = sim.elapsed_s();
        let mut steps = 0;
        while t + dt <= now && steps < 50 {
            let plc_due = t >= next_plc;
            if plc_due {
                next_plc += plc_period;
            }
            sim.step(t, dt, plc_due);
            t += dt;
            steps += 1;
        }
        if now - t > 0.05 {
            t = now; // we fell behind (a stalled machine): skip rather than spin
        }
        if t >= next_truth {
            next_truth = t + truth_period;
            seq += 1;
            truth_pub.publish(sim.truth(seq))?;
        }
        ticks += 1;
        if ticks.is_multiple_of(16) {
            if !mesh.running() {
                break;
            }
            for c in control.drain()? {
                sim.control(&c, t);
            }
        }
        let wake = sim.start + Duration::from_secs_f64(t + dt);
        if let Some(d) = wake.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    tracing::info!("stopping");
    sim.stop.store(true, Ordering::Relaxed);
    for th in threads {
        let _ = th.join();
    }
    Ok(())
}

#[cfg(test)]
mod tests;
