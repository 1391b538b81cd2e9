//! `forkmesh watch`: what arrives in shared memory, once a second: per topic
//! the rate, the age of each sample when it reached this process (stamp to
//! receipt: driver + iceoryx2 + wake-up) and the newest values. Event-driven:
//! it sleeps in a WaitSet on the topics' event services.

use anyhow::Result;
use iceoryx2::prelude::*;
use shared::clock::now_ns;
use shared::ipc::{Mesh, Sub};
use shared::stats::{Latency, human};
use shared::topics;
use std::fmt::Debug;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct WatchArgs {
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long = "for", value_parser = crate::args::seconds)]
    pub duration_s: Option<f64>,
}

struct Watched<T> {
    count: u64,
    age: Latency,
    last: Option<T>,
}

impl<T: Debug + ZeroCopySend + shared::validate::Validate + 'static> Watched<T> {
    fn new() -> Self {
        Self {
            count: 0,
            age: Latency::new(),
            last: None,
        }
    }

    fn take(&mut self, sub: &Sub<T>, stamp: impl Fn(&T) -> u64) {
        sub.drain_events();
        while let Ok(Some(v)) = sub.latest() {
            self.count += 1;
            self.age.record_between(stamp(&v), now_ns());
            self.last = Some(v);
        }
    }

    fn line(&mut self, secs: f64) -> String {
        let p = self.age.percentiles();
        let s = format!(
            "{:5.1} Hz  age p50 {:>9}  p99 {:>9}",
            self.count as f64 / secs,
            human(p.p50_ns),
            human(p.p99_ns)
        );
        self.count = 0;
        self.age.reset();
        s
    }
}

pub fn watch(args: WatchArgs) -> Result<()> {
    shared::logging::init("watch");
    let (_cfg, domain) = crate::load()?;
    let mesh = Mesh::open("watch", &domain)?;
    let (pose_sub, scan_sub) = (
        mesh.subscriber(topics::POSE)?,
        mesh.subscriber(topics::SCAN)?,
    );
    let (vehicle_sub, command_sub) = (
        mesh.subscriber(topics::VEHICLE)?,
        mesh.subscriber(topics::MOTOR_COMMAND)?,
    );
    let status_sub = mesh.subscriber(topics::ACTION_STATUS)?;
    let (mut pose, mut scan, mut vehicle, mut command, mut status) = (
        Watched::new(),
        Watched::new(),
        Watched::new(),
        Watched::new(),
        Watched::new(),
    );
    let waitset = WaitSetBuilder::new().create::<ipc::Service>()?;
    let g_pose = waitset.attach_notification(pose_sub.listener())?;
    let g_scan = waitset.attach_notification(scan_sub.listener())?;
    let g_vehicle = waitset.attach_notification(vehicle_sub.listener())?;
    let g_command = waitset.attach_notification(command_sub.listener())?;
    let g_status = waitset.attach_notification(status_sub.listener())?;
    let g_tick = waitset.attach_interval(Duration::from_secs(1))?;
    let start = Instant::now();
    let mut last_tick = Instant::now();
    println!("watching domain {} (Ctrl-C to stop)", domain.prefix);
    let on_event = |id: WaitSetAttachmentId<ipc::Service>| {
        if id.has_event_from(&g_pose) {
            pose.take(&pose_sub, |p| p.stamp_ns);
        } else if id.has_event_from(&g_scan) {
            scan.take(&scan_sub, |s| s.stamp_ns);
        } else if id.has_event_from(&g_vehicle) {
            vehicle.take(&vehicle_sub, |v| v.stamp_ns);
        } else if id.has_event_from(&g_command) {
            command.take(&command_sub, |c| c.stamp_ns);
        } else if id.has_event_from(&g_status) {
            status.take(&status_sub, |s| s.stamp_ns);
        } else if id.has_event_from(&g_tick) {
            let secs = last_tick.elapsed().as_secs_f64();
            last_tick = Instant::now();
            let p = pose.last.map_or("-".into(), |p| {
                format!(
                    "x {:.3} y {:.3} theta {:+.3} q {} refl {} {}",
                    p.x_m,
                    p.y_m,
                    p.theta_rad,
                    p.quality,
                    p.reflectors,
                    if p.valid { "valid" } else { "INVALID" }
                )
            });
            let s = scan.last.map_or("-".into(), |s| {
                let front = s.ranges_mm[(codecs::scip::FRONT_STEP - s.first_step.max(1)) as usize
                    % shared::msg::SCAN_STEPS];
                format!(
                    "t {} ms, front {} mm, status {:04x}, flags {:x}, dropped {}",
                    s.sensor_time_ms, front, s.status, s.flags, s.dropped_lines
                )
            });
            let v = vehicle.last.map_or("-".into(), |v| {
                format!(
                    "v {:+.2} steer {:+.2} fork {:.2} {} stale {} link errors {}",
                    v.speed_mps,
                    v.steer_rad,
                    v.fork_m,
                    if v.ready { "ready" } else { "NOT READY" },
                    v.stale_cycles,
                    v.link_errors
                )
            });
            println!("resource/pose     {}  {p}", pose.line(secs));
            println!("resource/scan     {}  {s}", scan.line(secs));
            println!("resource/vehicle  {}  {v}", vehicle.line(secs));
            println!("motor_command     {}", command.line(secs));
            let a = status
                .last
                .map_or("-".into(), |s: shared::msg::ActionStatus| {
                    let stop = shared::msg::ProtectiveStop::try_from(s.protective)
                        .map_or("?", |p| p.label());
                    format!(
                        "command {} {} reached {} ob {} blocked {} protective: {stop}{}",
                        s.command_seq,
                        shared::msg::ActionMode::label_of(s.mode),
                        s.reached,
                        s.ob,
                        s.blocked,
                        match s.stale_inputs {
                            0 => String::new(),
                            b => format!(" ({})", shared::msg::stale_input::names(b)),
                        }
                    )
                });
            println!("action/status     {}  {a}", status.line(secs));
            println!();
            if args
                .duration_s
                .is_some_and(|d| start.elapsed().as_secs_f64() >= d)
            {
                return CallbackProgression::Stop;
            }
        }
        CallbackProgression::Continue
    };
    waitset.wait_and_process(on_event)?;
    Ok(())
}
