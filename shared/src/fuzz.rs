//! Properties for fuzzing the boundaries: the configuration and file
//! loaders and the checks of shared-memory payloads (the device codecs' own
//! are `codecs::fuzz`).
//! Each takes arbitrary input and panics only when a property is broken.
//! `cargo test` runs them with arbtest for a time budget (stable); the
//! cargo-fuzz targets in `fuzz/` run the same functions for as long as one
//! likes (`--features fuzzing`).

use crate::config::{ConfigError, MeshConfig, Mission, Source, VehicleConfig};
use crate::map::Map;
use crate::msg::*;
use crate::validate::{Validate, from_bytes};
use arbitrary::{Result, Unstructured};
use std::mem::size_of;
use std::path::Path;

pub(crate) fn junk(u: &mut Unstructured, max: usize) -> Result<Vec<u8>> {
    let n = u.int_in_range(0..=max.min(u.len()))?;
    Ok(u.bytes(n)?.to_vec())
}

/// The shipped configuration files, by name.
pub const FILES: [(&str, &str); 6] = [
    (
        "config/vehicle.toml",
        include_str!("../../config/vehicle.toml"),
    ),
    ("config/mesh.toml", include_str!("../../config/mesh.toml")),
    (
        "config/maps/warehouse.toml",
        include_str!("../../config/maps/warehouse.toml"),
    ),
    (
        "config/missions/paper.toml",
        include_str!("../../config/missions/paper.toml"),
    ),
    (
        "config/missions/blocked.toml",
        include_str!("../../config/missions/blocked.toml"),
    ),
    (
        "config/missions/estop.toml",
        include_str!("../../config/missions/estop.toml"),
    ),
];

/// Values that broke loaders before, and values near every bound.
const NASTY: [&str; 24] = [
    "nan",
    "inf",
    "-inf",
    "-nan",
    "0",
    "0.0",
    "-0.0",
    "-1",
    "1e308",
    "-1e308",
    "5e-324",
    "9223372036854775807",
    "-9223372036854775808",
    "20000000000000",
    "\"\"",
    "\"x\"",
    "[]",
    "[nan, inf]",
    "{}",
    "true",
    "25000.0",
    "0.9",
    "1.6",
    "[[0.0, 0.0], [inf, 1.0]]",
];

/// Load `text` as the file `name` is (vehicle, mesh, map or mission).
fn load(name: &str, text: &str) -> Result<(), ConfigError> {
    let src = Source::from_text(Path::new(name), text);
    if name.ends_with("vehicle.toml") {
        let c = VehicleConfig::from_source(&src, &[])?;
        vehicle_invariants(&c);
    } else if name.ends_with("mesh.toml") {
        let c: MeshConfig = src.parse(&[])?;
        c.validate(&src)?;
    } else if name.contains("maps/") {
        let m: Map = src.parse(&[])?;
        m.validate(&src)?;
        for seg in m.segments() {
            assert!(seg.iter().all(|v| v.is_finite()));
        }
    } else {
        let m: Mission = src.parse(&[])?;
        m.validate(&src)?;
    }
    Ok(())
}

/// What every process counts on from a vehicle.toml that loaded.
fn vehicle_invariants(c: &VehicleConfig) {
    let l = &c.limits;
    assert!(l.fork_min_m < l.fork_max_m && l.fork_min_m.is_finite());
    assert!(c.control.v_min_mps < l.v_max_mps && l.v_max_mps.is_finite());
    assert!(c.mission.v_dock_mps >= c.control.v_min_mps);
    // The action step's dt clamp: [1e-4, 2 periods] must not cross.
    assert!(2.0 / c.control.rate_hz >= 1e-4);
    for ms in [
        c.control.pose_deadline_ms,
        c.control.scan_deadline_ms,
        c.bridge.command_deadline_ms,
        c.sensors.device_timeout_ms,
        c.plc.watchdog_ms,
    ] {
        assert!(ms > 0 && ms.checked_mul(1_000_000).is_some());
    }
    for hz in [
        c.bridge.rate_hz,
        c.plc.rate_hz,
        c.sim.physics_hz,
        c.sim.truth_hz,
    ] {
        assert!(hz.is_finite() && hz > 0.0);
        let _ = std::time::Duration::from_secs_f64(1.0 / hz);
    }
}

/// The loaders (vehicle.toml, mesh.toml, maps, missions): arbitrary TOML
/// text and mutations of the shipped files never panic; a refused value
/// names its file, a line of the file and its key; an accepted vehicle.toml
/// holds what the processes count on.
pub fn config(u: &mut Unstructured) -> Result<()> {
    // vehicle.toml half of the time: it has most of the rules.
    let (name, text) = if u.arbitrary()? {
        FILES[0]
    } else {
        *u.choose(&FILES)?
    };
    let mutated = if u.ratio(1, 8)? {
        // Anything at all.
        String::from_utf8_lossy(&junk(u, 400)?).into_owned()
    } else {
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        // Edits go to lines that set a key.
        let keyed: Vec<usize> = (0..lines.len())
            .filter(|&i| lines[i].contains('=') && !lines[i].trim_start().starts_with('#'))
            .collect();
        for _ in 0..u.int_in_range(1..=3)? {
            let i = *u.choose(&keyed)?;
            if i >= lines.len() {
                break;
            }
            let old = lines[i].split_once('=').map(|(_, v)| v.trim().to_string());
            let value = match u.int_in_range(0..=3)? {
                0 => (*u.choose(&["nan", "inf", "-inf"])?).to_string(),
                1 => (*u.choose(&NASTY)?).to_string(),
                2 => String::from_utf8_lossy(&junk(u, 12)?).into_owned(),
                // The old number scaled or negated: near and past its bounds.
                _ => match old
                    .as_deref()
                    .and_then(|v| v.split('#').next()?.trim().parse::<f64>().ok())
                {
                    Some(v) => {
                        let k = *u.choose(&[-1.0, 0.0, 0.5, 2.0, 10.0, 1e3, 1e9, -1e9])?;
                        format!("{:?}", v * k)
                    }
                    None => (*u.choose(&NASTY)?).to_string(),
                },
            };
            match u.int_in_range(0..=5)? {
                // Replace a value, the commonest edit.
                0..=3 => {
                    if let Some((k, _)) = lines[i].split_once('=') {
                        lines[i] = format!("{k}= {value}");
                    }
                }
                4 => lines[i].clear(),
                _ => {
                    let l = lines[i].clone();
                    lines.insert(i, l);
                }
            }
        }
        lines.join("\n")
    };
    match load(name, &mutated) {
        Ok(()) => {}
        Err(ConfigError::Invalid {
            file, line, key, ..
        }) => {
            assert_eq!(file, Path::new(name));
            assert!(
                line >= 1 && line <= mutated.lines().count().max(1),
                "line {line}"
            );
            assert!(!key.is_empty());
        }
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.starts_with(name), "{msg}");
        }
    }
    Ok(())
}

/// A payload's bytes: all zero (a valid payload of every type) with
/// arbitrary edits (bytes, and floats and integers near their edges at
/// aligned offsets), or wholly arbitrary bytes.
pub fn payload_bytes(u: &mut Unstructured, size: usize) -> Result<Vec<u8>> {
    if size <= u.len() && u.ratio(1, 4)? {
        return Ok(u.bytes(size)?.to_vec());
    }
    let mut b = vec![0u8; size];
    for _ in 0..u.int_in_range(0..=24)? {
        match u.int_in_range(0..=3)? {
            0 => {
                let i = u.choose_index(size)?;
                b[i] = u.arbitrary()?;
            }
            1 if size >= 8 => {
                let i = u.choose_index(size / 8)? * 8;
                let v = *u.choose(&[
                    f64::NAN,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::MAX,
                    -0.0,
                    1e-310,
                    1.0,
                    -1.0,
                    0.5,
                ])?;
                b[i..i + 8].copy_from_slice(&v.to_ne_bytes());
            }
            2 if size >= 2 => {
                let i = u.choose_index(size / 2)? * 2;
                let v = *u.choose(&[u16::MAX, 1, 2, 12, 13, 32, 33, 682, 683, 769])?;
                b[i..i + 2].copy_from_slice(&v.to_ne_bytes());
            }
            _ if size >= 8 => {
                let i = u.choose_index(size / 8)? * 8;
                let v = *u.choose(&[u64::MAX, u64::MAX - 1, 1 << 63, 1])?;
                b[i..i + 8].copy_from_slice(&v.to_ne_bytes());
            }
            _ => {}
        }
    }
    Ok(b)
}

/// An arbitrary payload of type `T` that passes its check, if the bytes
/// drawn give one (most do not: then `None`).
pub fn valid_payload<T: Validate>(u: &mut Unstructured) -> Result<Option<T>> {
    let b = payload_bytes(u, size_of::<T>())?;
    Ok(from_bytes::<T>(&b).ok())
}

fn one<T: Validate>(u: &mut Unstructured, uses: impl FnOnce(&T)) -> Result<()> {
    let b = payload_bytes(u, size_of::<T>())?;
    if let Ok(v) = from_bytes::<T>(&b) {
        v.check()
            .expect("a value from_bytes accepted passes its check");
        uses(&v);
    }
    Ok(())
}

/// Message validation: arbitrary payload bytes of every type never panic
/// the check, and what it accepts is safe for the readers in this crate
/// (names, a plan's steps, a supervisor's rows).
pub fn payloads(u: &mut Unstructured) -> Result<()> {
    match u.int_in_range(0..=15)? {
        0 => one::<Pose>(u, |_| {}),
        1 => one::<Scan>(u, |s| {
            assert!(usize::from(s.count) <= SCAN_STEPS);
            let _ = s.angle_rad(usize::from(s.count));
        }),
        2 => one::<VehicleState>(u, |_| {}),
        3 => one::<MotorCommand>(u, |c| {
            assert!(CommandMode::try_from(c.mode).is_ok());
        }),
        4 => one::<SimTruth>(u, |t| {
            assert!(
                t.pallets()
                    .iter()
                    .all(|p| p.x_m.is_finite() && p.z_m.is_finite())
            );
        }),
        5 => one::<Pallet>(u, |_| {}),
        6 => one::<SupervisorStatus>(u, |s| {
            for r in s.rows() {
                let _ = (r.name(), ProcState::label_of(r.state));
            }
            let _ = s.reason();
        }),
        7 => one::<ActionCommand>(u, |c| {
            let n = usize::from(c.via_count);
            assert!(c.via_x_m[..n].iter().all(|v| v.is_finite()));
        }),
        8 => one::<ActionStatus>(u, |s| {
            let _ = ProtectiveStop::try_from(s.protective)
                .expect("a checked protective stop names a cause")
                .label();
            let _ = stale_input::names(s.stale_inputs);
        }),
        9 => one::<TaskRequest>(u, |t| {
            let _ = (text(&t.pallet), text(&t.from), text(&t.to));
        }),
        10 => one::<Plan>(u, |p| {
            for s in p.steps() {
                let n = usize::from(s.via_count);
                assert!(
                    s.via_x_m[..n]
                        .iter()
                        .chain(&s.via_y_m[..n])
                        .all(|v| v.is_finite())
                );
                let _ = StepKind::label_of(s.kind);
            }
            let _ = (text(&p.reason), PlanStatus::label_of(p.status));
        }),
        11 => one::<SequencerState>(u, |s| {
            let _ = (SeqState::label_of(s.state), text(&s.reason));
        }),
        12 => one::<OperatorCommand>(u, |_| {}),
        13 => one::<PlanStep>(u, |_| {}),
        14 => one::<SimControl>(u, |c| {
            if c.kind == sim_control::DISK {
                assert!(c.r_m > 0.0 && c.r_m.is_finite());
            }
        }),
        _ => one::<ProcessStatus>(u, |r| {
            let _ = r.name();
        }),
    }
}

/// The bytes of a checkpoint to load: now and then up to `max_raw`
/// arbitrary bytes, else the process's own checkpoint (`own`) encoded, then
/// a few bytes of either overwritten with edge values.
pub fn checkpoint_bytes<T: serde::Serialize>(
    u: &mut Unstructured,
    max_raw: usize,
    own: impl FnOnce(&mut Unstructured) -> Result<T>,
) -> Result<Vec<u8>> {
    let mut bytes = if u.ratio(1, 4)? {
        let n = u.int_in_range(0..=u.len().min(max_raw))?;
        u.bytes(n)?.to_vec()
    } else {
        crate::checkpoint::encode(&own(u)?).expect("a checkpoint encodes")
    };
    for _ in 0..u.int_in_range(0..=4)? {
        if bytes.is_empty() {
            break;
        }
        let i = u.choose_index(bytes.len())?;
        bytes[i] = *u.choose(&[0x00, 0x01, 0x7f, 0x80, 0xff, 0xfe, 0x10])?;
    }
    Ok(bytes)
}

/// Run `property` with arbtest for `budget_ms` (a `cargo test` of the
/// property) and report on stderr how many inputs it tried: the figures of
/// docs/validation.md (`cargo test ... -- --nocapture`).
pub fn run_for(
    name: &str,
    budget_ms: u64,
    mut property: impl FnMut(&mut Unstructured) -> Result<()>,
) {
    let mut count = 0u64;
    let start = std::time::Instant::now();
    arbtest::arbtest(|u| {
        count += 1;
        property(u)
    })
    .budget_ms(budget_ms)
    .run();
    let s = start.elapsed().as_secs_f64();
    eprintln!(
        "fuzz {name}: {count} inputs in {s:.1} s ({:.0}/s)",
        count as f64 / s
    );
}

// Valid messages with arbitrary content, for the properties of the
// processes' cores (sequencer, deliberative, action, bridge): structured, so
// that they reach the logic behind the checks.

/// A number in [lo, hi] (1001 steps), now and then an edge.
pub fn num(u: &mut Unstructured, lo: f64, hi: f64) -> Result<f64> {
    Ok(match u.int_in_range(0..=20)? {
        0 => lo,
        1 => hi,
        2 => 0.0_f64.clamp(lo, hi),
        _ => lo + (hi - lo) * f64::from(u.int_in_range(0..=1000u32)?) / 1000.0,
    })
}

/// A fork set-point: NaN (hold) or a height.
fn fork(u: &mut Unstructured) -> Result<f64> {
    Ok(if u.ratio(1, 3)? {
        f64::NAN
    } else {
        num(u, 0.0, 2.0)?
    })
}

fn direction(u: &mut Unstructured) -> Result<u8> {
    Ok(*u.choose(&[direction::AUTO, direction::FORWARD, direction::BACKWARD])?)
}

fn checked<T: Validate + std::fmt::Debug>(v: T) -> T {
    if let Err(e) = v.check() {
        panic!("generator made an invalid message ({e}): {v:?}");
    }
    v
}

/// A plan step with arbitrary via points and goal in a 60 m square.
pub fn plan_step(u: &mut Unstructured) -> Result<PlanStep> {
    let mut s = PlanStep {
        kind: u.int_in_range(0..=6)?,
        direction: direction(u)?,
        via_count: u.int_in_range(0..=MAX_VIA_POINTS as u16)?,
        goal_x_m: num(u, -30.0, 30.0)?,
        goal_y_m: num(u, -30.0, 30.0)?,
        goal_theta_rad: num(u, -7.0, 7.0)?,
        fork_m: fork(u)?,
        tag_id: u.arbitrary()?,
        loaded_after: u.arbitrary()?,
        length_m: num(u, 0.0, 100.0)?,
        ..Default::default()
    };
    for i in 0..usize::from(s.via_count) {
        s.via_node[i] = if u.arbitrary()? {
            NOT_A_NODE
        } else {
            u.int_in_range(0..=9)?
        };
        s.via_x_m[i] = num(u, -30.0, 30.0)?;
        s.via_y_m[i] = num(u, -30.0, 30.0)?;
    }
    Ok(checked(s))
}

/// A plan of any status, with up to 12 arbitrary steps.
pub fn plan(u: &mut Unstructured, revision: u32) -> Result<Plan> {
    let mut p = Plan {
        stamp_ns: u.arbitrary()?,
        seq: u.arbitrary()?,
        task_id: u.int_in_range(0..=3)?,
        revision,
        status: u.int_in_range(0..=4)?,
        step_count: u.int_in_range(0..=MAX_STEPS as u8)?,
        request_seq: u.arbitrary()?,
        request_accepted: u.arbitrary()?,
        queued: u.int_in_range(0..=3)?,
        tasks_total: u.int_in_range(0..=5)?,
        tasks_done: u.int_in_range(0..=5)?,
        replans: u.int_in_range(0..=5)?,
        pallet: name("P1"),
        from: name("pickup"),
        to: name("drop"),
        path_length_m: num(u, 0.0, 100.0)?,
        lower_bound_s: num(u, 0.0, 300.0)?,
        ..Default::default()
    };
    for i in 0..usize::from(p.step_count) {
        p.steps[i] = plan_step(u)?;
    }
    if p.step_count > 0 {
        p.resume_step = u.int_in_range(0..=p.step_count - 1)?;
    }
    Ok(checked(p))
}

/// A pose within the 60 m square (or an invalid fix).
pub fn pose(u: &mut Unstructured, stamp_ns: u64) -> Result<Pose> {
    Ok(checked(Pose {
        stamp_ns,
        seq: u.arbitrary()?,
        x_m: num(u, -30.0, 30.0)?,
        y_m: num(u, -30.0, 30.0)?,
        theta_rad: num(u, -7.0, 7.0)?,
        quality: u.arbitrary()?,
        reflectors: u.arbitrary()?,
        valid: u.ratio(7, 8)?,
        dropped_frames: u.arbitrary()?,
    }))
}

/// What the PLC reports: speeds, steering, fork, and every flag.
pub fn vehicle_state(u: &mut Unstructured, stamp_ns: u64) -> Result<VehicleState> {
    Ok(checked(VehicleState {
        stamp_ns,
        seq: u.arbitrary()?,
        speed_mps: num(u, -2.0, 2.0)?,
        steer_rad: num(u, -1.6, 1.6)?,
        fork_m: num(u, -0.1, 2.0)?,
        traction_ticks: u.arbitrary()?,
        bumpers: if u.ratio(1, 8)? {
            u.int_in_range(1..=3)?
        } else {
            0
        },
        estop: u.ratio(1, 8)?,
        watchdog_tripped: u.ratio(1, 8)?,
        ready: u.ratio(7, 8)?,
        loaded: u.arbitrary()?,
        ..Default::default()
    }))
}

/// The status of `cmd` (or of another command now and then).
pub fn action_status(
    u: &mut Unstructured,
    cmd: &ActionCommand,
    stamp_ns: u64,
) -> Result<ActionStatus> {
    Ok(checked(ActionStatus {
        stamp_ns,
        seq: u.arbitrary()?,
        command_seq: if u.ratio(7, 8)? {
            cmd.seq
        } else {
            u.arbitrary()?
        },
        step_id: cmd.step_id,
        mode: if u.ratio(7, 8)? {
            cmd.mode
        } else {
            u.int_in_range(0..=5)?
        },
        reached: u.arbitrary()?,
        vp: u.arbitrary()?,
        fvp: u.arbitrary()?,
        ob: u.ratio(1, 4)?,
        blocked: u.ratio(1, 8)?,
        stale_pose: u.ratio(1, 8)?,
        stale_scan: u.ratio(1, 8)?,
        stale_inputs: if u.ratio(1, 8)? {
            u.int_in_range(1..=0x1f)?
        } else {
            0
        },
        protective: if u.ratio(1, 8)? {
            u.int_in_range(1..=4)?
        } else {
            0
        },
        next_via: u.int_in_range(0..=40)?,
        v_value: if u.arbitrary()? {
            f64::NAN
        } else {
            num(u, 0.0, 1.0)?
        },
        distance_m: *u.choose(&[f64::NAN, f64::INFINITY, 0.0, 0.01, 0.5, 3.0])?,
    }))
}

/// A camera estimate near (x, y), or an invalid one.
pub fn pallet(u: &mut Unstructured, stamp_ns: u64) -> Result<Pallet> {
    Ok(checked(Pallet {
        stamp_ns,
        frame_stamp_ns: stamp_ns,
        seq: u.arbitrary()?,
        tag_id: u.int_in_range(0..=3)?,
        valid: u.arbitrary()?,
        x_m: num(u, -30.0, 30.0)?,
        y_m: num(u, -30.0, 30.0)?,
        theta_rad: num(u, -7.0, 7.0)?,
        z_m: num(u, 0.0, 2.0)?,
        quality: num(u, 0.0, 1.0)? as f32,
    }))
}

/// An operator's press.
pub fn operator(u: &mut Unstructured) -> Result<OperatorCommand> {
    Ok(checked(OperatorCommand {
        stamp_ns: u.arbitrary()?,
        seq: u.int_in_range(0..=5)?,
        reset: u.arbitrary()?,
        pause: u.ratio(1, 4)?,
        resume: u.arbitrary()?,
    }))
}

/// An action command of any mode with arbitrary goal, via points, limits.
pub fn action_command(u: &mut Unstructured, seq: u64) -> Result<ActionCommand> {
    let mut c = ActionCommand {
        stamp_ns: u.arbitrary()?,
        seq,
        step_id: u.arbitrary()?,
        mode: u.int_in_range(0..=5)?,
        direction: direction(u)?,
        via_count: u.int_in_range(0..=MAX_VIA_POINTS as u16)?,
        goal_x_m: num(u, -20.0, 20.0)?,
        goal_y_m: num(u, -20.0, 20.0)?,
        goal_theta_rad: num(u, -7.0, 7.0)?,
        v_max_mps: *u.choose(&[0.0, 0.01, 0.05, 0.2, 0.4, 0.8, 5.0])?,
        fork_m: fork(u)?,
        flags: if u.arbitrary()? {
            action_flags::DOCK
        } else {
            0
        },
        deadline_ns: 0,
        ..Default::default()
    };
    for i in 0..usize::from(c.via_count) {
        c.via_x_m[i] = num(u, -20.0, 20.0)?;
        c.via_y_m[i] = num(u, -20.0, 20.0)?;
    }
    Ok(checked(c))
}

/// A scan with arbitrary ranges (some error codes).
pub fn scan(u: &mut Unstructured, stamp_ns: u64) -> Result<Scan> {
    let mut s = Scan {
        stamp_ns,
        seq: u.arbitrary()?,
        first_step: 44,
        count: SCAN_STEPS as u16,
        angle_min_rad: (-340.0 * std::f64::consts::TAU / 1024.0) as f32,
        angle_step_rad: (std::f64::consts::TAU / 1024.0) as f32,
        flags: if u.ratio(7, 8)? {
            scan_flags::VALID
        } else {
            scan_flags::RESYNC
        },
        ..Scan::zeroed()
    };
    let far = u.arbitrary::<bool>()?;
    for r in s.ranges_mm.iter_mut() {
        *r = match u.int_in_range(0..=9)? {
            0 => u.int_in_range(0..=19)?,
            1..=3 => u.int_in_range(20..=5600)?,
            _ if far => 0,
            _ => 4000,
        };
    }
    Ok(checked(s))
}

/// A motor command: finite set-points, possibly far outside the limits.
pub fn motor_command(u: &mut Unstructured, stamp_ns: u64) -> Result<MotorCommand> {
    Ok(checked(MotorCommand {
        stamp_ns,
        source_stamp_ns: stamp_ns,
        seq: u.arbitrary()?,
        v_mps: num(u, -1e6, 1e6)?,
        steer_rad: num(u, -10.0, 10.0)?,
        fork_m: num(u, -100.0, 100.0)?,
        mode: u.int_in_range(0..=2)?,
        fault_reset: u.arbitrary()?,
        source_kind: u.int_in_range(0..=2)?,
        source_received_ns: stamp_ns,
    }))
}

/// The shipped vehicle.toml, validated (parsed once per process).
pub fn vehicle_config() -> VehicleConfig {
    static CONFIG: std::sync::OnceLock<VehicleConfig> = std::sync::OnceLock::new();
    CONFIG
        .get_or_init(|| {
            let (name, text) = FILES[0];
            let src = Source::from_text(Path::new(name), text);
            VehicleConfig::from_source(&src, &[]).expect("the shipped vehicle.toml is valid")
        })
        .clone()
}

/// The shipped map, validated (parsed once per process).
pub fn map() -> Map {
    static MAP: std::sync::OnceLock<Map> = std::sync::OnceLock::new();
    MAP.get_or_init(|| {
        let (name, text) = FILES[2];
        let src = Source::from_text(Path::new(name), text);
        let m: Map = src.parse(&[]).expect("the shipped map parses");
        m.validate(&src).expect("the shipped map is valid");
        m
    })
    .clone()
}

#[cfg(test)]
mod tests {
    use super::*;

    // Budgets: the whole set runs in a few seconds of a debug build.
    #[test]
    fn config_loader_properties() {
        run_for("config", 3000, config);
    }

    #[test]
    fn payload_validation_properties() {
        run_for("payloads", 2000, payloads);
    }
}
