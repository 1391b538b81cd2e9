//! Payloads that travel through shared memory. Plain `#[repr(C)]` structs with
//! no pointers and an explicit type name each (a default name is Rust's type
//! path, and two names for one layout give `IncompatibleTypes`). Units are in the
//! field names. They are never serialized on the data plane; the ones a
//! restarted process carries over in its checkpoint (pose, scan, vehicle,
//! action command) also derive serde for that.

use iceoryx2::prelude::{PlacementDefault, ZeroCopySend};

/// Number of measured URG-04LX steps (44..=725).
pub const SCAN_STEPS: usize = 682;

/// resource/pose: a NAV200 position fix.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, serde::Serialize, serde::Deserialize,
)]
#[type_name("forkmesh::Pose")]
#[repr(C)]
pub struct Pose {
    /// When the answer's last byte was read from the serial port.
    pub stamp_ns: u64,
    pub seq: u64,
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
    /// NAV200 quality figure; 0xFF / 0xFE mean no valid position.
    pub quality: u8,
    pub reflectors: u8,
    pub valid: bool,
    /// Frames dropped by the driver so far (bad BCC, length, garbage).
    pub dropped_frames: u32,
}

/// Bits of [`Scan::flags`].
pub mod scan_flags {
    /// The scan carries a full set of ranges.
    pub const VALID: u16 = 1 << 0;
    /// The device answered with an error status (see `status`).
    pub const DEVICE_ERROR: u16 = 1 << 1;
    /// The driver lost the stream and is re-initialising.
    pub const RESYNC: u16 = 1 << 2;
}

/// resource/scan: one URG-04LX revolution.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, serde::Serialize, serde::Deserialize)]
#[type_name("forkmesh::Scan")]
#[repr(C)]
pub struct Scan {
    /// When the scan's last byte was read from the serial port.
    pub stamp_ns: u64,
    pub seq: u64,
    /// The sensor's own 24-bit millisecond clock.
    pub sensor_time_ms: u32,
    pub first_step: u16,
    pub count: u16,
    pub angle_min_rad: f32,
    pub angle_step_rad: f32,
    /// Range per step; values below 20 are URG error codes, not distances.
    #[serde(with = "serde_big_array::BigArray")]
    pub ranges_mm: [u16; SCAN_STEPS],
    /// Last SCIP status code as two ASCII digits packed (b'0' << 8 | b'0' = "00").
    pub status: u16,
    pub flags: u16,
    /// Lines dropped by the driver so far (bad sum, bad length, garbage).
    pub dropped_lines: u32,
}

impl Scan {
    pub const fn zeroed() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            sensor_time_ms: 0,
            first_step: 0,
            count: 0,
            angle_min_rad: 0.0,
            angle_step_rad: 0.0,
            ranges_mm: [0; SCAN_STEPS],
            status: 0,
            flags: 0,
            dropped_lines: 0,
        }
    }

    pub fn is_valid(&self) -> bool {
        self.flags & scan_flags::VALID != 0
    }

    /// Bearing of index `i` in the sensor frame.
    pub fn angle_rad(&self, i: usize) -> f32 {
        self.angle_min_rad + self.angle_step_rad * i as f32
    }
}

impl Default for Scan {
    fn default() -> Self {
        Self::zeroed()
    }
}

/// Bits of [`VehicleState::status`], as the PLC reports them (input register 4).
pub mod plc_status {
    pub const BUMPER_FRONT: u16 = 1 << 0;
    pub const BUMPER_REAR: u16 = 1 << 1;
    pub const ESTOP: u16 = 1 << 2;
    pub const WATCHDOG_TRIPPED: u16 = 1 << 3;
    pub const DRIVE_READY: u16 = 1 << 4;
    /// The fork's load sensor (a pressure switch on the lift cylinder) sees a load.
    pub const LOAD: u16 = 1 << 5;
    /// The e-stop or a bumper was pressed and the PLC holds the motors off
    /// until a fault reset at standstill with zero set-points, whatever the
    /// contact does now (bits 0-2 show the contacts themselves).
    pub const ESTOP_LATCHED: u16 = 1 << 6;
    pub const BUMPER_LATCHED: u16 = 1 << 7;
}

/// resource/vehicle: what the PLC measured, read by the bridge.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, serde::Serialize, serde::Deserialize,
)]
#[type_name("forkmesh::VehicleState")]
#[repr(C)]
pub struct VehicleState {
    /// When the input-register answer was read.
    pub stamp_ns: u64,
    pub seq: u64,
    /// From the traction encoder's change between two reads.
    pub speed_mps: f64,
    pub steer_rad: f64,
    pub fork_m: f64,
    pub traction_ticks: i32,
    /// Bit 0 front, bit 1 rear.
    pub bumpers: u8,
    pub estop: bool,
    pub watchdog_tripped: bool,
    pub ready: bool,
    /// Set-points the bridge wrote in its last cycle (after clamping / deadline).
    pub setpoint_v_mps: f64,
    pub setpoint_steer_rad: f64,
    /// Bridge counters: commands refused (malformed: NaN, infinite, unknown
    /// mode, bad bool byte), stale cycles, serial errors.
    pub refused_commands: u32,
    pub stale_cycles: u32,
    pub link_errors: u32,
    /// The last motor command written to the PLC: its seq, its stamps, and when
    /// its set-points left on the serial line. The latency tool splits the
    /// chain sensor -> action -> bridge -> wire with these.
    pub command_seq: u64,
    pub command_stamp_ns: u64,
    pub command_source_stamp_ns: u64,
    pub command_written_ns: u64,
    /// The fork carries a load (PLC status bit 5).
    pub loaded: bool,
    /// The PLC holds an e-stop or bumper latch (status bits 6-7): only an
    /// operator's reset at standstill clears it.
    pub safety_latched: bool,
    /// The bridge holds zero after a re-arm until a motor command stamped
    /// after it arrives.
    pub rearm_hold: bool,
}

byte_enum! {
    /// Who produced a motor command.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum CommandMode {
        Idle = 0 => "idle",
        Manual = 1 => "manual",
        Auto = 2 => "auto",
    }
}

/// reflexive/motor_command: set-points for the PLC.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("forkmesh::MotorCommand")]
#[repr(C)]
pub struct MotorCommand {
    /// When the command was computed.
    pub stamp_ns: u64,
    /// Stamp of the newest input the command was computed from (pose or scan).
    pub source_stamp_ns: u64,
    pub seq: u64,
    pub v_mps: f64,
    pub steer_rad: f64,
    pub fork_m: f64,
    /// [`CommandMode`] as u8.
    pub mode: u8,
    /// Ask the bridge to pulse the PLC's fault reset (after bumper, e-stop, trip).
    pub fault_reset: bool,
    /// Which input the command was computed on the arrival of (see
    /// [`source_kind`]), and when the commanding process received it: with
    /// `source_stamp_ns` and `stamp_ns` this splits the latency per hop.
    pub source_kind: u8,
    pub source_received_ns: u64,
}

/// Values of [`MotorCommand::source_kind`].
pub mod source_kind {
    /// A periodic step (or a manual command).
    pub const TICK: u8 = 0;
    pub const POSE: u8 = 1;
    pub const SCAN: u8 = 2;
}

/// sim/truth: the simulator's ground truth (tests and summaries only).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("forkmesh::SimTruth")]
#[repr(C)]
pub struct SimTruth {
    pub stamp_ns: u64,
    pub seq: u64,
    /// Simulated time since the simulator started.
    pub sim_time_s: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
    pub v_mps: f64,
    pub steer_rad: f64,
    pub fork_m: f64,
    /// Set-points the PLC holds right now (zero while tripped).
    pub plc_setpoint_v_mps: f64,
    pub plc_setpoint_steer_rad: f64,
    /// PLC status word (see [`plc_status`]).
    pub plc_status: u16,
    /// The vehicle outline touches a wall or obstacle.
    pub contact: bool,
    pub collisions: u32,
    /// Closest distance from the vehicle outline to anything in the world.
    pub clearance_m: f64,
    /// Tines that struck a pallet outside its pockets (counted in `collisions` too).
    pub pallet_strikes: u32,
    /// Distance along the way driven since the start (signed: reversing counts back).
    pub odometer_m: f64,
    /// The map's pallets, in its order (the first `pallet_count`; a map
    /// holds at most [`MAX_PALLETS`]).
    pub pallet_count: u32,
    pub pallets: [PalletTruth; MAX_PALLETS],
}

/// Most pallets a map holds (the simulator's truth carries each).
pub const MAX_PALLETS: usize = 16;

/// One pallet of the simulator's truth.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("forkmesh::PalletTruth")]
#[repr(C)]
pub struct PalletTruth {
    /// Its face's centre, engaging heading, the height of its base.
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
    pub z_m: f64,
    pub tag_id: u32,
    /// It rides on the fork.
    pub carried: bool,
    /// The tines are in its pockets, within tolerance.
    pub engaged: bool,
}

impl SimTruth {
    pub fn pallets(&self) -> &[PalletTruth] {
        &self.pallets[..(self.pallet_count as usize).min(MAX_PALLETS)]
    }
}

/// Camera image size of sim/frame (the paper's webcam: 640 x 480 grey).
pub const FRAME_WIDTH: usize = 640;
pub const FRAME_HEIGHT: usize = 480;

/// sim/frame: one grey camera image, about 300 KB: the mesh's largest payload.
/// Written in place in shared memory (`shared::ipc::Pub::publish_in_place`),
/// never copied on the way.
#[derive(Debug, Clone, Copy, ZeroCopySend, PlacementDefault)]
#[type_name("forkmesh::Frame")]
#[repr(C)]
pub struct Frame {
    /// When the frame was captured (exposure end).
    pub stamp_ns: u64,
    pub seq: u64,
    pub width: u32,
    pub height: u32,
    /// Row-major, 8-bit grey.
    pub pixels: [u8; FRAME_WIDTH * FRAME_HEIGHT],
}

/// resource/pallet: the pallet configuration measured by the camera.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("forkmesh::Pallet")]
#[repr(C)]
pub struct Pallet {
    /// When the pose was published.
    pub stamp_ns: u64,
    /// Stamp of the frame it was measured in.
    pub frame_stamp_ns: u64,
    pub seq: u64,
    pub tag_id: u32,
    pub valid: bool,
    /// (x_g, y_g, theta_g, z_g) in the world frame.
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
    pub z_m: f64,
    /// 0..1: detection confidence.
    pub quality: f32,
}

/// Most processes one supervisor reports on.
pub const MAX_PROCESSES: usize = 16;

byte_enum! {
    /// What a supervised process is doing ([`ProcessStatus::state`]).
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum ProcState {
        /// Not started yet (waiting for what it depends on).
        Waiting = 0 => "waiting",
        /// Started, not ready yet.
        Starting = 1 => "starting",
        Running = 2 => "running",
        /// Exited; restarts after its back-off.
        BackingOff = 3 => "backing-off",
        /// Not restarted again (temporary, or a transient that exited cleanly).
        Stopped = 4 => "stopped",
        /// Being stopped.
        Stopping = 5 => "stopping",
    }
}

/// One row of the supervisor's table.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("forkmesh::ProcessStatus")]
#[repr(C)]
pub struct ProcessStatus {
    /// NUL-padded ASCII.
    pub name: [u8; 24],
    pub pid: u32,
    /// [`ProcState`] as u8.
    pub state: u8,
    pub ready: bool,
    pub restarts: u32,
    /// CLOCK_MONOTONIC of the current start (0: not running).
    pub started_ns: u64,
    /// Of the last exit: the code, or -1 when a signal ended it.
    pub last_exit_code: i32,
    /// The signal that ended it last, 0 if none.
    pub last_signal: i32,
    /// Since the last heartbeat; u32::MAX when none was seen.
    pub heartbeat_age_ms: u32,
    /// From the last death to ready again.
    pub last_downtime_ms: u32,
}

impl ProcessStatus {
    pub fn name(&self) -> &str {
        let end = self
            .name
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(self.name.len());
        std::str::from_utf8(&self.name[..end]).unwrap_or("?")
    }

    pub fn set_name(&mut self, name: &str) {
        self.name = [0; 24];
        let n = name.len().min(self.name.len());
        self.name[..n].copy_from_slice(&name.as_bytes()[..n]);
    }
}

/// supervisor/status: the supervisor's view of the mesh, a few times a second.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("forkmesh::SupervisorStatus")]
#[repr(C)]
pub struct SupervisorStatus {
    pub stamp_ns: u64,
    pub seq: u64,
    pub supervisor_pid: u32,
    pub count: u32,
    pub processes: [ProcessStatus; MAX_PROCESSES],
    /// Restarts are exhausted: motion is stopped and stays stopped.
    pub safe_stop: bool,
    /// Why (NUL-padded ASCII), e.g. "restart intensity exceeded: lrf ...".
    pub reason: [u8; 128],
    pub total_restarts: u32,
}

impl Default for SupervisorStatus {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            supervisor_pid: 0,
            count: 0,
            processes: [ProcessStatus::default(); MAX_PROCESSES],
            safe_stop: false,
            reason: [0; 128],
            total_restarts: 0,
        }
    }
}

impl SupervisorStatus {
    pub fn reason(&self) -> &str {
        let end = self
            .reason
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(self.reason.len());
        std::str::from_utf8(&self.reason[..end]).unwrap_or("?")
    }

    pub fn set_reason(&mut self, reason: &str) {
        self.reason = [0; 128];
        let n = reason.len().min(self.reason.len());
        self.reason[..n].copy_from_slice(&reason.as_bytes()[..n]);
    }

    pub fn rows(&self) -> &[ProcessStatus] {
        &self.processes[..(self.count as usize).min(MAX_PROCESSES)]
    }
}

/// Most via points an action command carries.
pub const MAX_VIA_POINTS: usize = 32;

byte_enum! {
    /// Which action module runs ([`ActionCommand::mode`], [`ActionStatus::mode`]).
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum ActionMode {
        Idle = 0 => "idle",
        Configuration = 1 => "configuration",
        Path = 2 => "path",
        Avoid = 3 => "avoid",
        /// Stand still and move the fork to `fork_m`.
        Fork = 4 => "fork",
        /// Turn nearly on the spot to face `goal_theta_rad` (a via point behind).
        Turn = 5 => "turn",
    }
}

/// Direction of motion asked for ([`ActionCommand::direction`]).
pub mod direction {
    /// Chosen by where the goal lies (the paper's rule).
    pub const AUTO: u8 = 0;
    pub const FORWARD: u8 = 1;
    pub const BACKWARD: u8 = 2;
}

/// Bits of [`ActionCommand::flags`].
pub mod action_flags {
    /// A docking move (engage, place): the protective field is muted inside
    /// the load's bay at the goal, where the pallet or the rack must be.
    pub const DOCK: u8 = 1 << 0;
}

/// Bits of [`ActionStatus::stale_inputs`]: which input is past its deadline.
pub mod stale_input {
    pub const POSE: u8 = 1 << 0;
    pub const SCAN: u8 = 1 << 1;
    pub const VEHICLE: u8 = 1 << 2;
    pub const COMMAND: u8 = 1 << 3;
    /// action/status itself (the sequencer's view: the action process is
    /// down or hung).
    pub const ACTION: u8 = 1 << 4;

    /// "pose, scan" for the bits set.
    pub fn names(bits: u8) -> String {
        let names = [
            (POSE, "pose"),
            (SCAN, "scan"),
            (VEHICLE, "vehicle"),
            (COMMAND, "command"),
            (ACTION, "action status"),
        ];
        names
            .iter()
            .filter(|(b, _)| bits & b != 0)
            .map(|(_, n)| *n)
            .collect::<Vec<_>>()
            .join(", ")
    }
}

byte_enum! {
    /// Why the action process holds a protective stop ([`ActionStatus::protective`]).
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
    pub enum ProtectiveStop {
        #[default]
        None = 0 => "none",
        /// An input is past its deadline (see [`ActionStatus::stale_inputs`]).
        Stale = 1 => "stale input",
        /// Something is in the protective field ahead.
        FieldFront = 2 => "protective field ahead",
        /// Something is in the protective field behind (remembered: the laser looks ahead).
        FieldRear = 3 => "protective field behind",
        /// Reversing into space the laser has not seen free lately.
        RearUnseen = 4 => "way behind not seen",
    }
}

/// sequencer/action_command: what the action process is to do now.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, serde::Serialize, serde::Deserialize)]
#[type_name("forkmesh::ActionCommand")]
#[repr(C)]
pub struct ActionCommand {
    pub stamp_ns: u64,
    /// A new seq replaces the running action at once.
    pub seq: u64,
    pub step_id: u32,
    /// [`ActionMode`] as u8.
    pub mode: u8,
    /// See [`direction`].
    pub direction: u8,
    pub via_count: u16,
    /// See [`action_flags`].
    pub flags: u8,
    /// Configuration control's goal; avoidance's goal (the next via point).
    pub goal_x_m: f64,
    pub goal_y_m: f64,
    pub goal_theta_rad: f64,
    /// Path tracking's polyline (the first via_count entries).
    pub via_x_m: [f64; MAX_VIA_POINTS],
    pub via_y_m: [f64; MAX_VIA_POINTS],
    /// Speed limit of this action (0: the vehicle's limit).
    pub v_max_mps: f64,
    /// Fork set-point during the action (NaN: hold the fork where it is).
    pub fork_m: f64,
    /// CLOCK_MONOTONIC after which the action process brings the truck to a
    /// protective stop unless a refresh (the same seq, a later stamp and
    /// deadline) has come; the sequencer refreshes its command every
    /// safety.command_refresh_ms. 0: stamp_ns + safety.command_deadline_ms.
    pub deadline_ns: u64,
}

impl Default for ActionCommand {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            step_id: 0,
            mode: ActionMode::Idle as u8,
            direction: direction::AUTO,
            via_count: 0,
            flags: 0,
            goal_x_m: 0.0,
            goal_y_m: 0.0,
            goal_theta_rad: 0.0,
            via_x_m: [0.0; MAX_VIA_POINTS],
            via_y_m: [0.0; MAX_VIA_POINTS],
            v_max_mps: 0.0,
            fork_m: f64::NAN,
            deadline_ns: 0,
        }
    }
}

/// action/status: what the running action module found in its last step.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("forkmesh::ActionStatus")]
#[repr(C)]
pub struct ActionStatus {
    pub stamp_ns: u64,
    pub seq: u64,
    /// The action command being run.
    pub command_seq: u64,
    pub step_id: u32,
    /// [`ActionMode`] as u8.
    pub mode: u8,
    /// Goal (configuration), end of path (path) or via point (avoid) reached.
    pub reached: bool,
    /// The next via point was reached (VP) / the final one (FVP).
    pub vp: bool,
    pub fvp: bool,
    /// Obstacle on the way to the next point (OB).
    pub ob: bool,
    /// Collision avoidance is stuck in a local minimum of (16) (its descent
    /// stalled): the FSM's timeout need not wait for the timer.
    pub blocked: bool,
    pub stale_pose: bool,
    pub stale_scan: bool,
    /// Every input past its deadline ([`stale_input`] bits).
    pub stale_inputs: u8,
    /// [`ProtectiveStop`] as u8: why the truck is being stopped, if it is.
    pub protective: u8,
    pub next_via: u16,
    /// Eq. (16) while avoiding, NaN otherwise.
    pub v_value: f64,
    /// To the goal or the next via point.
    pub distance_m: f64,
}

/// The bytes of a [`Name`].
pub const NAME_LEN: usize = 24;

/// A fixed-size name (station, pallet, process) in a message.
pub type Name = [u8; NAME_LEN];

/// `s` as a [`Name`] (cut at [`NAME_LEN`] bytes).
pub fn name(s: &str) -> Name {
    let mut n = [0; NAME_LEN];
    let k = s.len().min(n.len());
    n[..k].copy_from_slice(&s.as_bytes()[..k]);
    n
}

/// The text of a [`Name`] or of a reason buffer.
pub fn text(b: &[u8]) -> &str {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    std::str::from_utf8(&b[..end]).unwrap_or("?")
}

/// Copy `s` into a reason buffer (cut to fit).
pub fn set_text(b: &mut [u8], s: &str) {
    b.fill(0);
    let mut k = s.len().min(b.len());
    while !s.is_char_boundary(k) {
        k -= 1;
    }
    b[..k].copy_from_slice(&s.as_bytes()[..k]);
}

/// deliberative/task: a task asked of the deliberative layer (`forkmesh task`).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("forkmesh::TaskRequest")]
#[repr(C)]
pub struct TaskRequest {
    pub stamp_ns: u64,
    /// A new seq is a new request; the plan that answers carries it.
    pub seq: u64,
    /// Cancel the running task instead.
    pub cancel: bool,
    pub pallet: Name,
    pub from: Name,
    pub to: Name,
    /// The way to follow, when a fleet manager gives it (VDA 5050's order:
    /// its nodes, via points and stations by name, from where the truck
    /// stands through `from` to `to`): the first `route_len` names. None
    /// (0): the deliberative layer's own A* finds the way.
    pub route_len: u8,
    pub route: [Name; MAX_ROUTE],
}

/// The most nodes of a route in a [`TaskRequest`].
pub const MAX_ROUTE: usize = 32;

impl TaskRequest {
    /// The route's names.
    pub fn route(&self) -> impl Iterator<Item = &str> {
        self.route[..usize::from(self.route_len).min(MAX_ROUTE)]
            .iter()
            .map(|n| text(n))
    }
}

pub const MAX_STEPS: usize = 12;
/// A via point that is not a node of the map's graph (the start, an approach pose).
pub const NOT_A_NODE: u16 = u16::MAX;

byte_enum! {
    /// The paper's series of actions for one pallet move.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum StepKind {
        None = 0 => "none",
        /// Travel through via points (path tracking / collision avoidance, Figure 7)
        /// and end in the goal configuration with configuration control.
        Travel = 1 => "travel",
        /// Engage the pallet: configuration control to the pose the camera measures.
        Engage = 2 => "engage",
        /// Raise the fork to take the load.
        Lift = 3 => "lift",
        /// Back out to the goal configuration.
        Retreat = 4 => "retreat",
        /// Drive the load into the drop configuration.
        Place = 5 => "place",
        /// Lower the fork to set the load down.
        Lower = 6 => "lower",
    }
}

/// One step of a plan (serde for the sequencer's checkpoint).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, serde::Serialize, serde::Deserialize)]
#[type_name("forkmesh::PlanStep")]
#[repr(C)]
pub struct PlanStep {
    /// [`StepKind`] as u8.
    pub kind: u8,
    /// See [`direction`].
    pub direction: u8,
    pub via_count: u16,
    /// See [`action_flags`].
    pub flags: u8,
    /// Graph node of each via point ([`NOT_A_NODE`] for others).
    pub via_node: [u16; MAX_VIA_POINTS],
    pub via_x_m: [f64; MAX_VIA_POINTS],
    pub via_y_m: [f64; MAX_VIA_POINTS],
    /// The goal configuration at the end of the step.
    pub goal_x_m: f64,
    pub goal_y_m: f64,
    pub goal_theta_rad: f64,
    /// Fork set-point during the step (NaN: hold).
    pub fork_m: f64,
    /// The pallet's tag (engage).
    pub tag_id: u32,
    /// Whether the fork should carry the load at the end of the step.
    pub loaded_after: bool,
    /// Planned length of the motion, m (0 for fork steps).
    pub length_m: f64,
}

impl Default for PlanStep {
    fn default() -> Self {
        Self {
            kind: StepKind::None as u8,
            direction: direction::AUTO,
            via_count: 0,
            flags: 0,
            via_node: [NOT_A_NODE; MAX_VIA_POINTS],
            via_x_m: [0.0; MAX_VIA_POINTS],
            via_y_m: [0.0; MAX_VIA_POINTS],
            goal_x_m: 0.0,
            goal_y_m: 0.0,
            goal_theta_rad: 0.0,
            fork_m: f64::NAN,
            tag_id: 0,
            loaded_after: false,
            length_m: 0.0,
        }
    }
}

byte_enum! {
    /// What a plan is.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum PlanStatus {
        /// No task yet.
        Idle = 0 => "idle",
        /// Run it.
        Active = 1 => "active",
        /// The task was cancelled: stop where you are.
        Cancelled = 2 => "cancelled",
        /// Every task is done.
        Done = 3 => "done",
        /// The task failed while running (no route left, engagement failed).
        Failed = 4 => "failed",
    }
}

/// deliberative/plan: the plan of the current task.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("forkmesh::Plan")]
#[repr(C)]
pub struct Plan {
    pub stamp_ns: u64,
    pub seq: u64,
    /// Numbered from 1 per task.
    pub task_id: u32,
    /// A new revision replaces the running plan at once.
    pub revision: u32,
    /// [`PlanStatus`] as u8.
    pub status: u8,
    pub step_count: u8,
    /// The step to run first: 0 for a new task, the replanned step after a
    /// timeout.
    pub resume_step: u8,
    /// The last [`TaskRequest::seq`] answered, whether it was accepted
    /// (queued or run) and why not in `reason`.
    pub request_seq: u64,
    pub request_accepted: bool,
    /// Tasks waiting behind this one.
    pub queued: u32,
    pub tasks_total: u32,
    pub tasks_done: u32,
    pub replans: u32,
    pub pallet: Name,
    pub from: Name,
    pub to: Name,
    pub steps: [PlanStep; MAX_STEPS],
    /// Planned motion (sum of the steps) and the lower bound of the task's
    /// time: length / v_max plus the fork's travel / its speed.
    pub path_length_m: f64,
    pub lower_bound_s: f64,
    pub reason: [u8; 96],
}

impl Default for Plan {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            task_id: 0,
            revision: 0,
            status: PlanStatus::Idle as u8,
            step_count: 0,
            resume_step: 0,
            request_seq: 0,
            request_accepted: false,
            queued: 0,
            tasks_total: 0,
            tasks_done: 0,
            replans: 0,
            pallet: [0; 24],
            from: [0; 24],
            to: [0; 24],
            steps: [PlanStep::default(); MAX_STEPS],
            path_length_m: 0.0,
            lower_bound_s: 0.0,
            reason: [0; 96],
        }
    }
}

impl Plan {
    pub fn steps(&self) -> &[PlanStep] {
        &self.steps[..usize::from(self.step_count).min(MAX_STEPS)]
    }
}

byte_enum! {
    /// The sequencer's states: Figure 7's four, the pick-and-place steps and the
    /// states around them.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub enum SeqState {
        Planning = 0 => "planning",
        PathTracking = 1 => "path-tracking",
        CollisionAvoidance = 2 => "collision-avoidance",
        ConfigurationControl = 3 => "configuration-control",
        /// No plan to run.
        Idle = 4 => "idle",
        /// Waiting at the approach pose for the camera's estimate.
        Measuring = 5 => "measuring",
        ForkUp = 6 => "fork-up",
        ForkDown = 7 => "fork-down",
        Engaging = 8 => "engaging",
        Retreating = 9 => "retreating",
        Placing = 10 => "placing",
        /// Bumper, e-stop or PLC trip: held until an operator's reset.
        Fault = 11 => "fault",
        /// Held by the operator or the supervisor's safe stop.
        Paused = 12 => "paused",
        /// Every task done.
        Done = 13 => "done",
        /// The task cannot go on (see the reason).
        Failed = 14 => "failed",
        /// Turning to face a via point behind before path tracking.
        Turning = 15 => "turning",
    }
}

/// sequencer/state: published on every transition (with its cause) and
/// periodically.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("forkmesh::SequencerState")]
#[repr(C)]
pub struct SequencerState {
    pub stamp_ns: u64,
    pub seq: u64,
    /// Transitions so far; a sample with a new count is a transition.
    pub transitions: u64,
    /// [`SeqState`] as u8, and the one before the last transition.
    pub state: u8,
    pub previous: u8,
    /// The events of the last step (Figure 7).
    pub fvp: bool,
    pub vp: bool,
    pub to: bool,
    pub ob: bool,
    pub task_id: u32,
    pub plan_revision: u32,
    pub step_index: u8,
    /// [`StepKind`] as u8.
    pub step_kind: u8,
    pub via_index: u16,
    /// Asks the deliberative layer for a new plan: a new count is a request.
    pub replan_requests: u32,
    /// The edge that failed (graph nodes), for the replan.
    pub failed_from: u16,
    pub failed_to: u16,
    pub tasks_completed: u32,
    pub engage_attempts: u32,
    pub missed_engagements: u32,
    /// Distance left in the current step (m).
    pub distance_left_m: f64,
    pub reason: [u8; 96],
}

impl Default for SequencerState {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            transitions: 0,
            state: SeqState::Idle as u8,
            previous: SeqState::Idle as u8,
            fvp: false,
            vp: false,
            to: false,
            ob: false,
            task_id: 0,
            plan_revision: 0,
            step_index: 0,
            step_kind: 0,
            via_index: 0,
            replan_requests: 0,
            failed_from: NOT_A_NODE,
            failed_to: NOT_A_NODE,
            tasks_completed: 0,
            engage_attempts: 0,
            missed_engagements: 0,
            distance_left_m: 0.0,
            reason: [0; 96],
        }
    }
}

/// sim/control: what a test or a chaos run does to the simulated world
/// while it runs (the simulator alone reads it; a vehicle has no such topic).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("forkmesh::SimControl")]
#[repr(C)]
pub struct SimControl {
    pub stamp_ns: u64,
    /// A new seq is a new action.
    pub seq: u64,
    /// [`sim_control`] kind.
    pub kind: u8,
    /// The device of a link cut ([`sim_control::PLC`] ...).
    pub device: u8,
    /// How long a cut or a disk lasts (0: a disk stays).
    pub duration_ms: u32,
    /// A disk that appears (x, y, r).
    pub x_m: f64,
    pub y_m: f64,
    pub r_m: f64,
}

/// Values of [`SimControl::kind`] and [`SimControl::device`].
pub mod sim_control {
    pub const ESTOP_PRESS: u8 = 1;
    pub const ESTOP_RELEASE: u8 = 2;
    /// The device's line is cut: nothing it is sent arrives, nothing comes back.
    pub const CUT: u8 = 3;
    /// A disk appears in the world (seen by the laser, hit by the body).
    pub const DISK: u8 = 4;

    pub const NAV200: u8 = 0;
    pub const LRF: u8 = 1;
    pub const PLC: u8 = 2;
}

/// sequencer/operator: the operator's buttons (`forkmesh reset|pause|resume`).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("forkmesh::OperatorCommand")]
#[repr(C)]
pub struct OperatorCommand {
    pub stamp_ns: u64,
    /// A new seq is a new press.
    pub seq: u64,
    pub reset: bool,
    pub pause: bool,
    pub resume: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every byte either names a value whose byte it is, or is refused with
    /// itself as the error; the named ones are exactly `ALL`.
    fn decodes_exactly<E>(all: &[E])
    where
        E: TryFrom<u8, Error = crate::Unknown<E>> + Into<u8> + Copy + PartialEq + std::fmt::Debug,
    {
        for b in 0..=255u8 {
            match E::try_from(b) {
                Ok(e) => {
                    assert_eq!(e.into(), b);
                    assert!(all.contains(&e));
                }
                Err(u) => {
                    assert_eq!(u.byte, b);
                    assert!(all.iter().all(|&e| e.into() != b));
                }
            }
        }
        let bytes: Vec<u8> = all.iter().map(|&e| e.into()).collect();
        assert_eq!(bytes, (0..all.len() as u8).collect::<Vec<_>>());
    }

    #[test]
    fn every_enum_decodes_its_own_bytes_and_refuses_the_rest() {
        decodes_exactly(&CommandMode::ALL);
        decodes_exactly(&ProcState::ALL);
        decodes_exactly(&ActionMode::ALL);
        decodes_exactly(&ProtectiveStop::ALL);
        decodes_exactly(&StepKind::ALL);
        decodes_exactly(&PlanStatus::ALL);
        decodes_exactly(&SeqState::ALL);
    }

    #[test]
    fn an_unknown_byte_is_an_error_not_idle() {
        assert_eq!(CommandMode::try_from(3), Err(crate::Unknown::new(3)));
        assert_eq!(ActionMode::try_from(6).map_err(|u| u.byte), Err(6));
        assert_eq!(PlanStatus::try_from(5).map_err(|u| u.byte), Err(5));
        assert_eq!(SeqState::try_from(16).map_err(|u| u.byte), Err(16));
        assert_eq!(StepKind::try_from(255).map_err(|u| u.byte), Err(255));
        assert_eq!(ProcState::try_from(6).map_err(|u| u.byte), Err(6));
        assert_eq!(ProtectiveStop::try_from(5).map_err(|u| u.byte), Err(5));
        assert_eq!(
            SeqState::try_from(200).unwrap_err().to_string(),
            "byte 200 names no SeqState"
        );
    }

    #[test]
    fn labels_are_the_values_and_a_question_mark_for_an_unknown_byte() {
        assert_eq!(SeqState::label_of(1), "path-tracking");
        assert_eq!(SeqState::label_of(16), "?");
        assert_eq!(StepKind::Engage.label(), "engage");
        assert_eq!(ProtectiveStop::label_of(2), "protective field ahead");
    }
}
