//! Decode, don't default: every payload read from shared memory is checked
//! before it is used. A sample that breaks a rule is refused (and counted by
//! the port, [`crate::ipc::Sub::refused`]); the subscriber keeps the previous
//! good one. The rules: enum bytes name a value, counts are within their
//! array's capacity, floats are finite where a NaN or an infinity would be
//! acted on, names are UTF-8, and every `bool` byte is 0 or 1.
//!
//! # Why bool bytes are checked raw
//!
//! The payloads keep their `bool` fields (changing them to `u8` would touch
//! every process), but a publisher that is not forkmesh (the iceoryx2 Python
//! binding, a C program, a corrupted sender) can put any byte in a bool's
//! slot, and reading a byte other than 0 or 1 as `bool` is undefined
//! behaviour in Rust: the compiler may assume it never happens. So a sample
//! is first copied as bytes (an untyped copy, which any bit pattern survives),
//! the bytes at every bool's offset (`offset_of!`, nested arrays included)
//! are checked, and only then is the copy read as the payload type. Copying
//! first also means a sender that changes the sample after the check cannot
//! slip a bad byte in. Every other field of a payload is an integer, a float
//! or an array of them, for which every bit pattern is a value; enum-valued
//! fields are `u8` on the wire and decoded with `TryFrom<u8>`.

use crate::msg::*;
use std::mem::{MaybeUninit, offset_of, size_of};

/// What is wrong with a payload, and where.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("{}{field}{}: {problem}",
    within.map(|(a, i)| format!("{a}[{i}].")).unwrap_or_default(),
    index.map(|i| format!("[{i}]")).unwrap_or_default())]
pub struct Invalid {
    /// The array element the field belongs to (`steps`, 3), if any.
    pub within: Option<(&'static str, usize)>,
    pub field: &'static str,
    /// The element of the field itself (a via point), if it is an array.
    pub index: Option<usize>,
    pub problem: Problem,
}

#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Problem {
    #[error("byte {0} is not a bool (0 or 1)")]
    NotABool(u8),
    #[error("byte {0} names no value")]
    Unknown(u8),
    #[error("unknown bits {0:#x}")]
    UnknownBits(u64),
    #[error("{count} is over the capacity {max}")]
    OverCapacity { count: usize, max: usize },
    #[error("{0} is not finite")]
    NotFinite(f64),
    #[error("{0} is out of range")]
    OutOfRange(f64),
    #[error("not UTF-8 text")]
    NotText,
    #[error("{got} bytes, the payload has {want}")]
    Size { got: usize, want: usize },
    #[error("{0}")]
    Inconsistent(&'static str),
}

impl Invalid {
    pub fn new(field: &'static str, problem: Problem) -> Self {
        Self {
            within: None,
            field,
            index: None,
            problem,
        }
    }

    fn at(mut self, index: usize) -> Self {
        self.index = Some(index);
        self
    }

    fn within(mut self, array: &'static str, index: usize) -> Self {
        self.within = Some((array, index));
        self
    }
}

/// A payload that can be checked.
///
/// # Safety
///
/// `check_bytes` must look at every byte of `Self` whose value could be
/// invalid for its type, that is every `bool` (also those in nested arrays
/// of structs), and every other field of `Self` must be valid for any bit
/// pattern (integers, floats, arrays and structs of them). Then bytes that
/// pass `check_bytes` are a valid `Self`.
pub unsafe trait Validate: Copy {
    /// Check the raw bytes of a payload before anything reads them as `Self`.
    ///
    /// # Safety
    ///
    /// `p` points to `size_of::<Self>()` readable bytes, and the bytes of the
    /// fields (not the padding) are initialised.
    unsafe fn check_bytes(p: *const u8) -> Result<(), Invalid>;

    /// The rules on the values (enum bytes, counts, floats, names).
    fn check(&self) -> Result<(), Invalid>;
}

/// Read a payload from `src` after checking it: an untyped copy first (any
/// byte survives it, and a sender changing the source afterwards changes
/// nothing), then its bool bytes, then the value.
///
/// # Safety
///
/// `src` points to `size_of::<T>()` readable bytes, aligned for `T`, whose
/// field bytes are initialised (a sample in shared memory).
pub unsafe fn read_checked<T: Validate>(src: *const T) -> Result<T, Invalid> {
    let mut copy = MaybeUninit::<T>::uninit();
    // SAFETY: the caller guarantees `src`; `copy_nonoverlapping` copies bytes
    // without reading them as `T`.
    unsafe {
        std::ptr::copy_nonoverlapping(src, copy.as_mut_ptr(), 1);
        T::check_bytes(copy.as_ptr().cast())?;
    }
    // SAFETY: every bool byte is 0 or 1 (checked above) and every other field
    // accepts any bit pattern (the contract of `Validate`).
    let v = unsafe { copy.assume_init() };
    v.check()?;
    Ok(v)
}

/// A payload from a byte slice of exactly its size (tests, fuzzing, tools).
pub fn from_bytes<T: Validate>(bytes: &[u8]) -> Result<T, Invalid> {
    if bytes.len() != size_of::<T>() {
        return Err(Invalid::new(
            "(payload)",
            Problem::Size {
                got: bytes.len(),
                want: size_of::<T>(),
            },
        ));
    }
    let mut copy = MaybeUninit::<T>::uninit();
    // SAFETY: `copy` has room for `size_of::<T>()` bytes; after the copy every
    // byte of it (padding too) is initialised, and it is read as `T` only
    // once its bool bytes are checked (the contract of `Validate`).
    let v = unsafe {
        std::ptr::copy_nonoverlapping(bytes.as_ptr(), copy.as_mut_ptr().cast(), bytes.len());
        T::check_bytes(copy.as_ptr().cast())?;
        copy.assume_init()
    };
    v.check()?;
    Ok(v)
}

/// The byte at `p + offset` is a bool.
///
/// # Safety
///
/// `p + offset` is a readable, initialised byte.
unsafe fn bool_at(p: *const u8, offset: usize, field: &'static str) -> Result<(), Invalid> {
    // SAFETY: the caller's guarantee.
    match unsafe { p.add(offset).read() } {
        0 | 1 => Ok(()),
        b => Err(Invalid::new(field, Problem::NotABool(b))),
    }
}

/// Check the raw bytes of an array of `count` payloads `E` at `p + offset`
/// (the rows of a status, the steps of a plan).
///
/// # Safety
///
/// `p + offset` starts `count` readable, initialised elements of `E`.
unsafe fn elements<E: Validate>(
    p: *const u8,
    offset: usize,
    count: usize,
    array: &'static str,
) -> Result<(), Invalid> {
    for i in 0..count {
        // SAFETY: element i lies inside the array (the caller's guarantee).
        unsafe { E::check_bytes(p.add(offset + i * size_of::<E>())) }
            .map_err(|e| e.within(array, i))?;
    }
    Ok(())
}

/// Check the named bool fields of `$t` at `$p`.
macro_rules! bools {
    ($p:expr, $t:ty: $($f:ident),+ $(,)?) => {{
        $(
            // SAFETY: the field is inside the payload at `$p` (the caller of
            // `check_bytes` guarantees its bytes).
            unsafe { bool_at($p, offset_of!($t, $f), stringify!($f))? };
        )+
        Ok::<(), Invalid>(())
    }};
}

fn finite(field: &'static str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(Invalid::new(field, Problem::NotFinite(v)))
    }
}

fn all_finite(fields: &[(&'static str, f64)]) -> Result<(), Invalid> {
    fields.iter().try_for_each(|&(f, v)| finite(f, v))
}

/// NaN is the field's "none"; an infinity is refused.
fn finite_or_nan(field: &'static str, v: f64) -> Result<(), Invalid> {
    if v.is_infinite() {
        Err(Invalid::new(field, Problem::NotFinite(v)))
    } else {
        Ok(())
    }
}

/// A distance: >= 0, NaN (none) or +inf (unknown) allowed.
fn distance(field: &'static str, v: f64) -> Result<(), Invalid> {
    if v < 0.0 {
        Err(Invalid::new(field, Problem::OutOfRange(v)))
    } else {
        Ok(())
    }
}

fn known<E: TryFrom<u8>>(field: &'static str, v: u8) -> Result<E, Invalid> {
    E::try_from(v).map_err(|_| Invalid::new(field, Problem::Unknown(v)))
}

fn one_of(field: &'static str, v: u8, values: &[u8]) -> Result<(), Invalid> {
    if values.contains(&v) {
        Ok(())
    } else {
        Err(Invalid::new(field, Problem::Unknown(v)))
    }
}

fn bits(field: &'static str, v: u64, mask: u64) -> Result<(), Invalid> {
    match v & !mask {
        0 => Ok(()),
        extra => Err(Invalid::new(field, Problem::UnknownBits(extra))),
    }
}

fn capacity(field: &'static str, count: usize, max: usize) -> Result<usize, Invalid> {
    if count <= max {
        Ok(count)
    } else {
        Err(Invalid::new(field, Problem::OverCapacity { count, max }))
    }
}

/// What an action command and a plan step both carry: a direction, flags
/// and via points within capacity, each finite.
fn route(
    direction: u8,
    flags: u8,
    via_count: u16,
    via_x_m: &[f64; MAX_VIA_POINTS],
    via_y_m: &[f64; MAX_VIA_POINTS],
) -> Result<(), Invalid> {
    one_of("direction", direction, &DIRECTIONS)?;
    bits("flags", flags.into(), action_flags::DOCK.into())?;
    let n = capacity("via_count", usize::from(via_count), MAX_VIA_POINTS)?;
    for i in 0..n {
        finite("via_x_m", via_x_m[i]).map_err(|e| e.at(i))?;
        finite("via_y_m", via_y_m[i]).map_err(|e| e.at(i))?;
    }
    Ok(())
}

/// A NUL-padded name or reason: UTF-8 up to the first NUL.
fn text(field: &'static str, b: &[u8]) -> Result<(), Invalid> {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    std::str::from_utf8(&b[..end])
        .map(|_| ())
        .map_err(|_| Invalid::new(field, Problem::NotText))
}

const DIRECTIONS: [u8; 3] = [direction::AUTO, direction::FORWARD, direction::BACKWARD];

/// The URG-04LX's steps are 0..=768.
const URG_STEPS: usize = 769;

unsafe impl Validate for Pose {
    unsafe fn check_bytes(p: *const u8) -> Result<(), Invalid> {
        bools!(p, Pose: valid)
    }

    fn check(&self) -> Result<(), Invalid> {
        all_finite(&[
            ("x_m", self.x_m),
            ("y_m", self.y_m),
            ("theta_rad", self.theta_rad),
        ])
    }
}

unsafe impl Validate for Scan {
    unsafe fn check_bytes(_: *const u8) -> Result<(), Invalid> {
        Ok(())
    }

    fn check(&self) -> Result<(), Invalid> {
        let count = capacity("count", usize::from(self.count), SCAN_STEPS)?;
        capacity(
            "first_step",
            usize::from(self.first_step) + count,
            URG_STEPS,
        )?;
        use scan_flags::*;
        bits(
            "flags",
            self.flags.into(),
            (VALID | DEVICE_ERROR | RESYNC).into(),
        )?;
        all_finite(&[
            ("angle_min_rad", self.angle_min_rad.into()),
            ("angle_step_rad", self.angle_step_rad.into()),
        ])
    }
}

unsafe impl Validate for VehicleState {
    unsafe fn check_bytes(p: *const u8) -> Result<(), Invalid> {
        bools!(
            p,
            VehicleState: estop,
            watchdog_tripped,
            ready,
            loaded,
            safety_latched,
            rearm_hold
        )
    }

    fn check(&self) -> Result<(), Invalid> {
        use plc_status::*;
        bits(
            "bumpers",
            self.bumpers.into(),
            (BUMPER_FRONT | BUMPER_REAR).into(),
        )?;
        all_finite(&[
            ("speed_mps", self.speed_mps),
            ("steer_rad", self.steer_rad),
            ("fork_m", self.fork_m),
            ("setpoint_v_mps", self.setpoint_v_mps),
            ("setpoint_steer_rad", self.setpoint_steer_rad),
        ])
    }
}

unsafe impl Validate for MotorCommand {
    unsafe fn check_bytes(p: *const u8) -> Result<(), Invalid> {
        bools!(p, MotorCommand: fault_reset)
    }

    fn check(&self) -> Result<(), Invalid> {
        known::<CommandMode>("mode", self.mode)?;
        use source_kind::*;
        one_of("source_kind", self.source_kind, &[TICK, POSE, SCAN])?;
        all_finite(&[
            ("v_mps", self.v_mps),
            ("steer_rad", self.steer_rad),
            ("fork_m", self.fork_m),
        ])
    }
}

unsafe impl Validate for SimTruth {
    unsafe fn check_bytes(p: *const u8) -> Result<(), Invalid> {
        bools!(p, SimTruth: contact)?;
        // SAFETY: the pallets lie inside the payload at `p`.
        unsafe { elements::<PalletTruth>(p, offset_of!(SimTruth, pallets), MAX_PALLETS, "pallets") }
    }

    fn check(&self) -> Result<(), Invalid> {
        bits("plc_status", self.plc_status.into(), 0xff)?;
        let n = capacity("pallet_count", self.pallet_count as usize, MAX_PALLETS)?;
        for (i, p) in self.pallets[..n].iter().enumerate() {
            p.check().map_err(|e| e.within("pallets", i))?;
        }
        distance("clearance_m", self.clearance_m)?;
        all_finite(&[
            ("sim_time_s", self.sim_time_s),
            ("x_m", self.x_m),
            ("y_m", self.y_m),
            ("theta_rad", self.theta_rad),
            ("v_mps", self.v_mps),
            ("steer_rad", self.steer_rad),
            ("fork_m", self.fork_m),
            ("plc_setpoint_v_mps", self.plc_setpoint_v_mps),
            ("plc_setpoint_steer_rad", self.plc_setpoint_steer_rad),
            ("odometer_m", self.odometer_m),
        ])
    }
}

unsafe impl Validate for PalletTruth {
    unsafe fn check_bytes(p: *const u8) -> Result<(), Invalid> {
        bools!(p, PalletTruth: carried, engaged)
    }

    fn check(&self) -> Result<(), Invalid> {
        all_finite(&[
            ("x_m", self.x_m),
            ("y_m", self.y_m),
            ("theta_rad", self.theta_rad),
            ("z_m", self.z_m),
        ])
    }
}

unsafe impl Validate for Frame {
    unsafe fn check_bytes(_: *const u8) -> Result<(), Invalid> {
        Ok(())
    }

    fn check(&self) -> Result<(), Invalid> {
        if self.width as usize != FRAME_WIDTH || self.height as usize != FRAME_HEIGHT {
            return Err(Invalid::new(
                "width",
                Problem::Inconsistent("the frame is not 640 x 480"),
            ));
        }
        Ok(())
    }
}

unsafe impl Validate for Pallet {
    unsafe fn check_bytes(p: *const u8) -> Result<(), Invalid> {
        bools!(p, Pallet: valid)
    }

    fn check(&self) -> Result<(), Invalid> {
        let q = f64::from(self.quality);
        if !(0.0..=1.0).contains(&q) {
            return Err(Invalid::new("quality", Problem::OutOfRange(q)));
        }
        if self.valid {
            all_finite(&[
                ("x_m", self.x_m),
                ("y_m", self.y_m),
                ("theta_rad", self.theta_rad),
                ("z_m", self.z_m),
            ])?;
        }
        Ok(())
    }
}

unsafe impl Validate for ProcessStatus {
    unsafe fn check_bytes(p: *const u8) -> Result<(), Invalid> {
        bools!(p, ProcessStatus: ready)
    }

    fn check(&self) -> Result<(), Invalid> {
        text("name", &self.name)?;
        known::<ProcState>("state", self.state)?;
        Ok(())
    }
}

unsafe impl Validate for SupervisorStatus {
    unsafe fn check_bytes(p: *const u8) -> Result<(), Invalid> {
        bools!(p, SupervisorStatus: safe_stop)?;
        // SAFETY: the rows lie inside the payload at `p`.
        unsafe {
            elements::<ProcessStatus>(
                p,
                offset_of!(SupervisorStatus, processes),
                MAX_PROCESSES,
                "processes",
            )
        }
    }

    fn check(&self) -> Result<(), Invalid> {
        let n = capacity("count", self.count as usize, MAX_PROCESSES)?;
        for (i, r) in self.processes[..n].iter().enumerate() {
            r.check().map_err(|e| e.within("processes", i))?;
        }
        text("reason", &self.reason)
    }
}

unsafe impl Validate for ActionCommand {
    unsafe fn check_bytes(_: *const u8) -> Result<(), Invalid> {
        Ok(())
    }

    fn check(&self) -> Result<(), Invalid> {
        known::<ActionMode>("mode", self.mode)?;
        route(
            self.direction,
            self.flags,
            self.via_count,
            &self.via_x_m,
            &self.via_y_m,
        )?;
        all_finite(&[
            ("goal_x_m", self.goal_x_m),
            ("goal_y_m", self.goal_y_m),
            ("goal_theta_rad", self.goal_theta_rad),
            ("v_max_mps", self.v_max_mps),
        ])?;
        if self.v_max_mps < 0.0 {
            return Err(Invalid::new(
                "v_max_mps",
                Problem::OutOfRange(self.v_max_mps),
            ));
        }
        finite_or_nan("fork_m", self.fork_m)
    }
}

unsafe impl Validate for ActionStatus {
    unsafe fn check_bytes(p: *const u8) -> Result<(), Invalid> {
        bools!(p, ActionStatus: reached, vp, fvp, ob, blocked, stale_pose, stale_scan)
    }

    fn check(&self) -> Result<(), Invalid> {
        known::<ActionMode>("mode", self.mode)?;
        known::<ProtectiveStop>("protective", self.protective)?;
        use stale_input::*;
        bits(
            "stale_inputs",
            self.stale_inputs.into(),
            (POSE | SCAN | VEHICLE | COMMAND | ACTION).into(),
        )?;
        finite_or_nan("v_value", self.v_value)?;
        distance("distance_m", self.distance_m)
    }
}

unsafe impl Validate for TaskRequest {
    unsafe fn check_bytes(p: *const u8) -> Result<(), Invalid> {
        bools!(p, TaskRequest: cancel)
    }

    fn check(&self) -> Result<(), Invalid> {
        text("pallet", &self.pallet)?;
        text("from", &self.from)?;
        text("to", &self.to)?;
        capacity("route_len", usize::from(self.route_len), MAX_ROUTE)?;
        for n in &self.route[..usize::from(self.route_len)] {
            text("route", n)?;
        }
        Ok(())
    }
}

unsafe impl Validate for PlanStep {
    unsafe fn check_bytes(p: *const u8) -> Result<(), Invalid> {
        bools!(p, PlanStep: loaded_after)
    }

    fn check(&self) -> Result<(), Invalid> {
        known::<StepKind>("kind", self.kind)?;
        route(
            self.direction,
            self.flags,
            self.via_count,
            &self.via_x_m,
            &self.via_y_m,
        )?;
        all_finite(&[
            ("goal_x_m", self.goal_x_m),
            ("goal_y_m", self.goal_y_m),
            ("goal_theta_rad", self.goal_theta_rad),
            ("length_m", self.length_m),
        ])?;
        finite_or_nan("fork_m", self.fork_m)
    }
}

unsafe impl Validate for Plan {
    unsafe fn check_bytes(p: *const u8) -> Result<(), Invalid> {
        bools!(p, Plan: request_accepted)?;
        // SAFETY: the steps lie inside the payload at `p`.
        unsafe { elements::<PlanStep>(p, offset_of!(Plan, steps), MAX_STEPS, "steps") }
    }

    fn check(&self) -> Result<(), Invalid> {
        known::<PlanStatus>("status", self.status)?;
        let n = capacity("step_count", usize::from(self.step_count), MAX_STEPS)?;
        if n > 0 && usize::from(self.resume_step) >= n {
            return Err(Invalid::new(
                "resume_step",
                Problem::Inconsistent("not one of the plan's steps"),
            ));
        }
        for (i, s) in self.steps[..n].iter().enumerate() {
            s.check().map_err(|e| e.within("steps", i))?;
        }
        text("pallet", &self.pallet)?;
        text("from", &self.from)?;
        text("to", &self.to)?;
        text("reason", &self.reason)?;
        all_finite(&[
            ("path_length_m", self.path_length_m),
            ("lower_bound_s", self.lower_bound_s),
        ])
    }
}

unsafe impl Validate for SequencerState {
    unsafe fn check_bytes(p: *const u8) -> Result<(), Invalid> {
        bools!(p, SequencerState: fvp, vp, to, ob)
    }

    fn check(&self) -> Result<(), Invalid> {
        known::<SeqState>("state", self.state)?;
        known::<SeqState>("previous", self.previous)?;
        known::<StepKind>("step_kind", self.step_kind)?;
        distance("distance_left_m", self.distance_left_m)?;
        text("reason", &self.reason)
    }
}

unsafe impl Validate for OperatorCommand {
    unsafe fn check_bytes(p: *const u8) -> Result<(), Invalid> {
        bools!(p, OperatorCommand: reset, pause, resume)
    }

    fn check(&self) -> Result<(), Invalid> {
        Ok(())
    }
}

unsafe impl Validate for SimControl {
    unsafe fn check_bytes(_: *const u8) -> Result<(), Invalid> {
        Ok(())
    }

    fn check(&self) -> Result<(), Invalid> {
        use sim_control::*;
        one_of("kind", self.kind, &[ESTOP_PRESS, ESTOP_RELEASE, CUT, DISK])?;
        one_of("device", self.device, &[NAV200, LRF, PLC])?;
        all_finite(&[("x_m", self.x_m), ("y_m", self.y_m), ("r_m", self.r_m)])?;
        if self.kind == DISK && !(self.r_m > 0.0 && self.r_m <= 10.0) {
            return Err(Invalid::new("r_m", Problem::OutOfRange(self.r_m)));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
