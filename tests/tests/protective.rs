//! The protective stop on the live mesh (docs/safety.md): real processes,
//! real pseudo-terminals, real iceoryx2. Each test names the hole of the
//! protective-stop issue it closes: what happened before, what happens now.
//!
//! The figures they print (time from the last fresh sample to standstill,
//! metres driven after the input went stale) are single runs in a debug
//! build; `forkmesh latency` measures them in release over many runs.

use harness::{TestMesh, vehicle_config, warehouse_with_start};
use shared::commander::Commander;
use shared::config::VehicleConfig;
use shared::geometry::Pose2;
use shared::ipc::{Mesh, Pub, Sub};
use shared::msg::{
    ActionCommand, ActionMode, ActionStatus, ProtectiveStop, SeqState, SequencerState, SimControl,
    SimTruth, VehicleState, direction, sim_control, stale_input,
};
use shared::topics;
use std::time::{Duration, Instant};

/// The reflexive layer and the action process; the test plays the sequencer.
fn reflexive(t: &mut TestMesh) {
    t.start_sim()
        .spawn("plc-bridge")
        .spawn("nav200")
        .spawn("lrf")
        .spawn("action");
}

/// The ports a test watches the mesh through.
struct Watch {
    _obs: Mesh,
    truth: Sub<SimTruth>,
    status: Sub<ActionStatus>,
    vehicle: Sub<VehicleState>,
    scans: Sub<shared::msg::Scan>,
    control: Pub<SimControl>,
    last_truth: Option<SimTruth>,
    last_status: Option<ActionStatus>,
    last_vehicle: Option<VehicleState>,
    last_scan_ns: u64,
    control_seq: u64,
}

impl Watch {
    fn new(t: &TestMesh) -> Self {
        let obs = t.observer();
        Self {
            truth: obs.subscriber(topics::SIM_TRUTH).unwrap(),
            status: obs.subscriber(topics::ACTION_STATUS).unwrap(),
            vehicle: obs.subscriber(topics::VEHICLE).unwrap(),
            scans: obs.subscriber(topics::SCAN).unwrap(),
            control: obs.publisher(topics::SIM_CONTROL).unwrap(),
            _obs: obs,
            last_truth: None,
            last_status: None,
            last_vehicle: None,
            last_scan_ns: 0,
            control_seq: 0,
        }
    }

    fn poll(&mut self) {
        if let Some(s) = self.truth.latest().unwrap() {
            self.last_truth = Some(s);
        }
        if let Some(s) = self.status.latest().unwrap() {
            self.last_status = Some(s);
        }
        if let Some(v) = self.vehicle.latest().unwrap() {
            self.last_vehicle = Some(v);
        }
        if let Some(s) = self.scans.latest().unwrap() {
            self.last_scan_ns = s.stamp_ns;
        }
    }

    fn truth(&self) -> SimTruth {
        self.last_truth.expect("no sim/truth yet")
    }

    /// Poll until `f` holds (or panic with the logs after `secs`).
    fn until(&mut self, t: &TestMesh, secs: u64, what: &str, mut f: impl FnMut(&Self) -> bool) {
        let deadline = Instant::now() + Duration::from_secs(secs);
        loop {
            self.poll();
            if self.last_truth.is_some() && f(self) {
                return;
            }
            assert!(
                Instant::now() < deadline,
                "{what}: not within {secs} s; truth {:?}; action {:?}\n{}",
                self.last_truth,
                self.last_status,
                t.logs()
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn send(&mut self, kind: u8, f: impl FnOnce(&mut SimControl)) {
        self.control_seq += 1;
        let mut c = SimControl {
            stamp_ns: shared::clock::now_ns(),
            seq: self.control_seq,
            kind,
            ..Default::default()
        };
        f(&mut c);
        self.control.publish(c).unwrap();
    }

    /// Standstill after an input went stale: (seconds from `since_ns` to
    /// standstill, metres driven after `from_m` of odometer).
    fn until_standstill(&mut self, t: &TestMesh, since_ns: u64, from_m: f64) -> (f64, f64) {
        self.until(t, 10, "standstill", |w| w.truth().v_mps.abs() < 1e-3);
        let s = self.truth();
        (
            (s.stamp_ns.saturating_sub(since_ns)) as f64 * 1e-9,
            (s.odometer_m - from_m).abs(),
        )
    }
}

/// The worst case the rule allows from the last fresh sample: the deadline,
/// a control period, then a ramp from `v` at the stop deceleration (the law
/// may still speed up until the deadline), and slack for a loaded machine.
fn allowed(cfg: &VehicleConfig, deadline_ms: u64, v: f64) -> (f64, f64) {
    let d = deadline_ms as f64 / 1000.0 + 1.0 / cfg.control.rate_hz;
    let v = v.abs() + d * cfg.limits.accel_max_mps2;
    let a = cfg.safety.stop_decel_mps2;
    let secs = d + v / a + 0.4;
    let metres = v * (d + 0.4) + v * v / (2.0 * a);
    (secs, metres)
}

fn command(seq: u64, mode: ActionMode, f: impl FnOnce(&mut ActionCommand)) -> ActionCommand {
    let mut c = ActionCommand {
        stamp_ns: shared::clock::now_ns(),
        seq,
        step_id: seq as u32,
        mode: mode as u8,
        v_max_mps: 0.8,
        ..Default::default()
    };
    f(&mut c);
    c
}

/// Hole 1: a stale laser scan was only checked in collision avoidance; with
/// the laser frozen during path tracking the truck drove on at 0.61 m/s,
/// 4.74 m blind in 9 s. Now path tracking, configuration control and
/// turning each come to a standstill within the scan deadline plus the
/// stopping distance, with the laser frozen (SIGSTOP) or dead (SIGKILL), and
/// go on when scans are fresh again.
#[test]
fn a_frozen_or_killed_laser_stops_every_moving_mode_and_it_goes_on_after() {
    let cfg = vehicle_config();
    let mut t = TestMesh::new("protective_lrf");
    reflexive(&mut t);
    let mut w = Watch::new(&t);
    let commander = Commander::with_defaults(&t.domain).unwrap();
    w.until(&t, 60, "a pose and a scan", |w| {
        w.last_scan_ns > 0 && w.last_status.is_some_and(|s| s.stale_inputs == 0)
    });
    let stale_scan = |w: &Watch| {
        w.last_status.is_some_and(|s| {
            s.stale_inputs & stale_input::SCAN != 0 && s.protective == ProtectiveStop::Stale as u8
        })
    };
    let check = |w: &mut Watch, t: &mut TestMesh, what: &str, how: &str| {
        let v = w.truth().v_mps;
        let (scan_ns, odo) = (w.last_scan_ns, w.truth().odometer_m);
        match how {
            "stop" => t.signal("lrf", libc::SIGSTOP),
            _ => t.kill("lrf"),
        }
        w.until(t, 10, "stale scan reported", stale_scan);
        let (secs, metres) = w.until_standstill(t, scan_ns, odo);
        let (max_s, max_m) = allowed(&cfg, cfg.control.scan_deadline_ms, v);
        eprintln!(
            "protective: {what}, laser {how} at {v:.2} m/s: standstill {secs:.2} s after the last scan (allowed {max_s:.2}), {metres:.2} m driven after it (allowed {max_m:.2})"
        );
        assert!(
            secs <= max_s && metres <= max_m,
            "{what}: {secs} s, {metres} m"
        );
        assert_eq!(w.truth().collisions, 0);
        // Still while the laser is out.
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_millis(600) {
            w.poll();
            assert!(w.truth().v_mps.abs() < 0.02, "{what}: moved while blind");
        }
        match how {
            "stop" => t.signal("lrf", libc::SIGCONT),
            _ => {
                t.spawn("lrf");
            }
        }
    };

    // Path tracking along the south aisle.
    commander.send(command(1, ActionMode::Path, |c| {
        c.via_count = 2;
        (c.via_x_m[0], c.via_y_m[0]) = (3.0, 3.0);
        (c.via_x_m[1], c.via_y_m[1]) = (22.0, 3.0);
        c.direction = direction::FORWARD;
    }));
    w.until(&t, 60, "path tracking at speed", |w| w.truth().v_mps > 0.5);
    check(&mut w, &mut t, "path tracking", "stop");
    w.until(&t, 30, "path tracking goes on", |w| w.truth().v_mps > 0.3);
    w.until(&t, 30, "path tracking at speed again", |w| {
        w.truth().v_mps > 0.5
    });
    check(&mut w, &mut t, "path tracking", "kill");
    w.until(&t, 60, "path tracking goes on after a restart", |w| {
        w.truth().v_mps > 0.3
    });

    // Configuration control to a goal 4 m on.
    w.poll();
    let here = w.truth();
    commander.send(command(2, ActionMode::Configuration, |c| {
        (c.goal_x_m, c.goal_y_m, c.goal_theta_rad) = (here.x_m + 4.5, 3.0, 0.0);
    }));
    w.until(&t, 30, "configuration control under way", |w| {
        w.last_status.is_some_and(|s| s.command_seq == 2) && w.truth().v_mps > 0.3
    });
    check(&mut w, &mut t, "configuration control", "stop");
    w.until(&t, 60, "configuration goal reached", |w| {
        w.last_status
            .is_some_and(|s| s.command_seq == 2 && s.reached)
    });

    // Turning nearly on the spot to face north.
    commander.send(command(3, ActionMode::Turn, |c| {
        c.goal_theta_rad = std::f64::consts::FRAC_PI_2;
    }));
    w.until(&t, 30, "turning", |w| {
        let s = w.truth();
        s.v_mps.abs() > 0.05 && s.steer_rad.abs() > 0.5
    });
    check(&mut w, &mut t, "turning", "stop");
    w.until(&t, 60, "the turn completes", |w| {
        w.last_status
            .is_some_and(|s| s.command_seq == 3 && s.reached)
    });
    assert_eq!(w.truth().collisions, 0);
    drop(commander);
}

/// A map like the warehouse with the truck starting at (5.5, 4.5) facing east
/// and a box 3.3 m behind it, which the laser (looking ahead) cannot see;
/// out of the circle the rear sweeps when the truck turns on the spot.
fn box_behind_map(t: &TestMesh) -> std::path::PathBuf {
    let map = warehouse_with_start(
        r#"start = { name = "aisle", x_m = 5.5, y_m = 4.5, theta_rad = 0.0 }"#,
    );
    let column = map.lines().find(|l| l.contains("a column")).unwrap();
    let map = map.replace(
        column,
        &format!("{column}\n  {{ x_m = 2.2, y_m = 4.5, r_m = 0.3 }},"),
    );
    t.write_map(&map)
}

/// Hole 6, reversing: reversed legs used no obstacle input at all and the
/// laser sees only the front 240 degrees. Now reversing into space the laser
/// never saw is refused; once the truck has turned and seen the box behind
/// it, reversing stops before the box (no collision), at no more than the
/// speed the rear bumper stops within its travel.
#[test]
fn reversing_is_refused_into_the_unseen_and_stops_before_what_was_seen() {
    let cfg = vehicle_config();
    let mut t = TestMesh::new("protective_reverse");
    let map = box_behind_map(&t);
    t.set(&format!("site.map=\"{}\"", map.display()));
    reflexive(&mut t);
    let mut w = Watch::new(&t);
    let commander = Commander::with_defaults(&t.domain).unwrap();
    w.until(&t, 60, "fresh inputs", |w| {
        w.last_status.is_some_and(|s| s.stale_inputs == 0)
    });
    let back = |seq: u64, x: f64| {
        command(seq, ActionMode::Configuration, |c| {
            (c.goal_x_m, c.goal_y_m, c.goal_theta_rad) = (x, 4.5, 0.0);
            c.direction = direction::BACKWARD;
            c.v_max_mps = 0.8;
        })
    };
    // Never seen behind: refused, and the truck does not move.
    commander.send(back(1, 1.0));
    w.until(&t, 20, "the refusal", |w| {
        w.last_status
            .is_some_and(|s| s.command_seq == 1 && s.protective == ProtectiveStop::RearUnseen as u8)
    });
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(2) {
        w.poll();
        assert!(w.truth().v_mps.abs() < 0.02, "reversed into the unseen");
    }
    // Turn round (the laser sweeps the space behind and sees the box), and back.
    for (seq, heading) in [(2, std::f64::consts::PI), (3, 0.0)] {
        commander.send(command(seq, ActionMode::Turn, |c| {
            c.goal_theta_rad = heading
        }));
        w.until(&t, 90, "the turn", |w| {
            w.last_status
                .is_some_and(|s| s.command_seq == seq && s.reached)
        });
    }
    let turned = w.truth();
    commander.send(back(4, turned.x_m - 4.0));
    let mut fastest = 0.0f64;
    w.until(&t, 60, "stopped by the rear field", |w| {
        fastest = fastest.max(-w.truth().v_mps);
        w.last_status
            .is_some_and(|s| s.command_seq == 4 && s.protective == ProtectiveStop::FieldRear as u8)
    });
    w.until(&t, 10, "standstill", |w| {
        fastest = fastest.max(-w.truth().v_mps);
        w.truth().v_mps.abs() < 1e-3
    });
    let s = w.truth();
    eprintln!(
        "protective: reversing toward a box seen before: stopped {:.2} m from it (the body's clearance), after {:.2} m, at most {fastest:.2} m/s (cap {:.2})",
        s.clearance_m,
        turned.x_m - s.x_m,
        cfg.safety.reverse_max_mps()
    );
    assert_eq!(s.collisions, 0);
    assert!(s.clearance_m > 0.05, "clearance {}", s.clearance_m);
    assert!(
        s.x_m < turned.x_m - 0.3,
        "it did reverse ({} -> {})",
        turned.x_m,
        s.x_m
    );
    assert!(
        fastest <= cfg.safety.reverse_max_mps() + 0.03,
        "reversed at {fastest} m/s"
    );
    drop(commander);
}

/// Hole 5: on re-arming after a link loss the bridge sent the fault reset
/// in the same frame as the live speed set-point, so the truck could move
/// before anyone up the chain had seen the trip. Now, with the PLC's line
/// cut and restored while a motion command is live, no set-point above zero
/// reaches the PLC before a motor command stamped after the re-arm.
#[test]
fn no_motion_after_a_link_cut_before_a_command_newer_than_the_rearm() {
    let mut t = TestMesh::new("protective_link");
    reflexive(&mut t);
    let mut w = Watch::new(&t);
    let commander = Commander::with_defaults(&t.domain).unwrap();
    w.until(&t, 60, "fresh inputs", |w| {
        w.last_status.is_some_and(|s| s.stale_inputs == 0)
    });
    commander.send(command(1, ActionMode::Configuration, |c| {
        (c.goal_x_m, c.goal_y_m, c.goal_theta_rad) = (16.0, 3.0, 0.0);
    }));
    w.until(&t, 60, "moving", |w| w.truth().v_mps > 0.4);
    w.send(sim_control::CUT, |c| {
        c.device = sim_control::PLC;
        c.duration_ms = 1500;
    });
    w.until(&t, 10, "the PLC trips", |w| {
        w.truth().plc_status & shared::msg::plc_status::WATCHDOG_TRIPPED != 0
    });
    // Every bridge cycle from now on: the first one ready is the re-arm.
    let mut rearm_ns = None;
    let mut moving_writes = 0;
    let deadline = Instant::now() + Duration::from_secs(30);
    while Instant::now() < deadline && moving_writes < 20 {
        for v in w.vehicle.drain().unwrap() {
            if v.ready && rearm_ns.is_none() {
                rearm_ns = Some(v.stamp_ns);
            }
            if v.setpoint_v_mps != 0.0 {
                let r = rearm_ns.expect("a set-point before the PLC was armed");
                assert!(
                    v.command_stamp_ns > r,
                    "set-point {} from a command stamped {} ns before the re-arm",
                    v.setpoint_v_mps,
                    r - v.command_stamp_ns
                );
                moving_writes += 1;
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(
        moving_writes >= 20,
        "did not move again after the re-arm\n{}",
        t.logs()
    );
    w.poll();
    assert_eq!(w.truth().collisions, 0);
    drop(commander);
}

/// The paper's task from home, no events: a long first travel.
fn long_mission(t: &TestMesh) -> std::path::PathBuf {
    let file = t.dir.join("long.toml");
    std::fs::write(
        &file,
        "name = \"long\"\n\n[[task]]\npallet = \"P1\"\nfrom = \"pickup\"\nto = \"drop\"\n",
    )
    .unwrap();
    file
}

/// The whole vehicle as separate processes, no supervisor (so that a
/// frozen process stays frozen), on the short mission (with the camera) or
/// the long one.
fn vehicle(t: &mut TestMesh, camera: bool) {
    let mission = if camera {
        t.short_mission()
    } else {
        long_mission(t)
    };
    t.set(&format!("site.mission=\"{}\"", mission.display()));
    if camera {
        t.set("sim.render_camera=true");
    }
    reflexive(t);
    if camera {
        t.spawn("camera");
    }
    t.spawn("deliberative").spawn("sequencer");
}

fn sequencer_state(sub: &Sub<SequencerState>, last: &mut Option<SequencerState>) {
    for s in sub.drain().unwrap() {
        *last = Some(s);
    }
}

/// Hole 2: the action process ran the last sequencer command for ever
/// (`deadline_ns` was neither set nor read): a hung sequencer left the truck
/// driving with nobody deciding about obstacles. Now the sequencer refreshes
/// its command and the action ramps to a standstill once the refreshes stop
/// (sequencer SIGSTOPped while driving); after SIGCONT it goes on.
///
/// Hole 4 (and the e-stop test of the issue): a restarted bridge re-armed
/// the PLC by itself, so an e-stop pressed and released while the bridge was
/// down or hung was cleared with no operator reset and the mission drove on
/// (seen: 0.78 m/s). Now, the bridge frozen and then killed in turn, an
/// e-stop pressed and released meanwhile: the truck stays still and the
/// sequencer in Fault until `forkmesh reset`.
#[test]
fn a_hung_sequencer_stops_the_truck_and_an_estop_while_the_bridge_was_out_needs_a_reset() {
    let cfg = vehicle_config();
    let mut t = TestMesh::new("protective_seq");
    vehicle(&mut t, false);
    let mut w = Watch::new(&t);
    let states = w._obs.subscriber(topics::SEQUENCER_STATE).unwrap();
    let mut state = None;
    w.until(&t, 120, "path tracking at speed", |w| {
        sequencer_state(&states, &mut state);
        state.is_some_and(|s| s.state == SeqState::PathTracking as u8) && w.truth().v_mps > 0.4
    });
    // The sequencer hangs.
    let (v, odo) = (w.truth().v_mps, w.truth().odometer_m);
    let frozen = shared::clock::now_ns();
    t.signal("sequencer", libc::SIGSTOP);
    w.until(&t, 10, "stale command reported", |w| {
        w.last_status
            .is_some_and(|s| s.stale_inputs & stale_input::COMMAND != 0)
    });
    let (secs, metres) = w.until_standstill(&t, frozen, odo);
    let (max_s, max_m) = allowed(&cfg, cfg.safety.command_deadline_ms, v);
    eprintln!(
        "protective: sequencer frozen at {v:.2} m/s: standstill {secs:.2} s after (allowed {max_s:.2}), {metres:.2} m (allowed {max_m:.2})"
    );
    assert!(secs <= max_s && metres <= max_m);
    t.signal("sequencer", libc::SIGCONT);
    w.until(&t, 30, "the truck goes on", |w| w.truth().v_mps > 0.2);

    // E-stop while the bridge is out: frozen, then killed.
    let reset = |t: &mut TestMesh| {
        let out = t
            .command(&["reset"], "reset")
            .status()
            .expect("forkmesh reset");
        assert!(out.success(), "forkmesh reset failed\n{}", t.log("reset"));
    };
    for how in ["frozen", "killed"] {
        match how {
            "frozen" => t.signal("plc-bridge", libc::SIGSTOP),
            _ => t.kill("plc-bridge"),
        }
        w.until(&t, 10, "the PLC trips", |w| {
            w.truth().plc_status & shared::msg::plc_status::WATCHDOG_TRIPPED != 0
        });
        w.until(&t, 10, "standstill", |w| w.truth().v_mps.abs() < 1e-3);
        w.send(sim_control::ESTOP_PRESS, |_| {});
        std::thread::sleep(Duration::from_millis(300));
        w.send(sim_control::ESTOP_RELEASE, |_| {});
        std::thread::sleep(Duration::from_millis(300));
        match how {
            "frozen" => t.signal("plc-bridge", libc::SIGCONT),
            _ => {
                t.spawn("plc-bridge");
            }
        }
        w.until(&t, 30, "the bridge back, reporting the latch", |w| {
            w.last_vehicle.is_some_and(|v| {
                v.safety_latched
                    && shared::clock::age_ns(v.stamp_ns, shared::clock::now_ns()) < 100_000_000
            })
        });
        // Held: still, and in Fault, for a good while.
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(3) {
            w.poll();
            sequencer_state(&states, &mut state);
            let s = w.truth();
            assert!(
                s.v_mps.abs() < 0.01 && s.plc_setpoint_v_mps == 0.0,
                "bridge {how}: moved without a reset\n{}",
                t.logs()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        let st = state.expect("sequencer state");
        assert_eq!(
            st.state,
            SeqState::Fault as u8,
            "bridge {how}: {}",
            shared::msg::text(&st.reason)
        );
        reset(&mut t);
        w.until(&t, 30, "moving after the reset", |w| {
            sequencer_state(&states, &mut state);
            w.truth().v_mps > 0.1
        });
    }
    assert_eq!(w.truth().collisions, 0);
}

/// Hole 6, docking: the protective field is muted only in the bay of the
/// pallet the camera measured. A box that appears beside the pocket, in the
/// way of the body, while the truck engages: the truck stops before it (no
/// collision), and engages once it is gone.
#[test]
fn a_box_beside_the_pallet_pocket_stops_the_engagement_until_it_is_gone() {
    let mut t = TestMesh::new("protective_dock");
    vehicle(&mut t, true);
    let mut w = Watch::new(&t);
    let states = w._obs.subscriber(topics::SEQUENCER_STATE).unwrap();
    let mut state = None;
    w.until(&t, 240, "engaging", |_| {
        sequencer_state(&states, &mut state);
        state.is_some_and(|s| s.state == SeqState::Engaging as u8)
    });
    // The pick-up's face is at (27.5, 11.8), the fork enters along +x: a box
    // 0.6 m before it, 0.55 m to the left (in the body's way, not the bay's).
    let face = Pose2::new(27.5, 11.8, 0.0);
    let (bx, by) = face.to_world(-0.6, 0.5);
    w.send(sim_control::DISK, |c| {
        (c.x_m, c.y_m, c.r_m) = (bx, by, 0.08);
        c.duration_ms = 6000;
    });
    w.until(&t, 30, "a protective stop for the box", |w| {
        w.last_status
            .is_some_and(|s| s.protective == ProtectiveStop::FieldFront as u8)
    });
    let stopped_at = w.truth();
    w.until(&t, 120, "the fork up with the pallet", |_| {
        sequencer_state(&states, &mut state);
        state.is_some_and(|s| s.state == SeqState::ForkUp as u8)
    });
    let s = w.truth();
    eprintln!(
        "protective: box beside the pocket: stopped with the body front {:.2} m before it; engaged after it went",
        (bx - 0.08) - (stopped_at.x_m + vehicle_config().geometry.front_m)
    );
    assert_eq!(s.collisions, 0);
    assert_eq!(s.pallet_strikes, 0);
}
