//! VDA 5050 2.1 messages, the subset forkmesh's fleet uses: order,
//! instantActions, state, connection and factsheet. Field names and enum
//! spellings follow the official JSON schemas kept in `../schemas/` (from
//! the VDA5050 repository, tag 2.1.0); `tests/tests/fleet_schema.rs`
//! validates every message the manager and the vehicle core produce against
//! them. Optional fields the subset does not use are left out, never sent
//! empty (`None` is skipped, as the schemas forbid `null`).

use serde::{Deserialize, Serialize};

/// The protocol version every message carries (`[Major].[Minor].[Patch]`).
pub const VERSION: &str = "2.1.0";
/// The topic prefix's major version, `<interface>/v2/<manufacturer>/<serial>/<topic>`.
pub const MAJOR: &str = "v2";
/// The interface name of the topic prefix.
pub const INTERFACE: &str = "uagv";
pub const MANUFACTURER: &str = "forkmesh";
/// The map every node position refers to.
pub const MAP_ID: &str = "warehouse";

/// Action types the fleet uses (VDA 5050 2.1, "predefined actions").
pub const PICK: &str = "pick";
pub const DROP: &str = "drop";
pub const CANCEL_ORDER: &str = "cancelOrder";
pub const START_PAUSE: &str = "startPause";
pub const STOP_PAUSE: &str = "stopPause";
/// The action parameter naming the load of a pick or drop.
pub const LOAD_ID: &str = "loadId";

/// The header every message starts with; `headerId` counts per topic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Header {
    pub header_id: u32,
    /// ISO 8601, UTC (`YYYY-MM-DDTHH:mm:ss.fffZ`), see [`timestamp`].
    pub timestamp: String,
    pub version: String,
    pub manufacturer: String,
    pub serial_number: String,
}

impl Header {
    pub fn new(header_id: u32, stamp_ms: u64, serial_number: &str) -> Self {
        Self {
            header_id,
            timestamp: timestamp(stamp_ms),
            version: VERSION.into(),
            manufacturer: MANUFACTURER.into(),
            serial_number: serial_number.into(),
        }
    }
}

/// The topic of a vehicle's message kind (`order`, `state`, ...).
pub fn topic(serial_number: &str, kind: &str) -> String {
    format!("{INTERFACE}/{MAJOR}/{MANUFACTURER}/{serial_number}/{kind}")
}

/// Master control -> vehicle: the route (nodes and edges, alternating,
/// sequence ids 0, 1, 2, ...), the released base and the unreleased horizon.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Order {
    #[serde(flatten)]
    pub header: Header,
    pub order_id: String,
    pub order_update_id: u32,
    pub nodes: Vec<Node>,
    pub edges: Vec<Edge>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Node {
    pub node_id: String,
    pub sequence_id: u32,
    pub released: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub node_position: Option<NodePosition>,
    pub actions: Vec<Action>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct NodePosition {
    pub x: f64,
    pub y: f64,
    pub map_id: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Edge {
    pub edge_id: String,
    pub sequence_id: u32,
    pub released: bool,
    pub start_node_id: String,
    pub end_node_id: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_speed: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length: Option<f64>,
    pub actions: Vec<Action>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Action {
    pub action_type: String,
    pub action_id: String,
    pub blocking_type: BlockingType,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub action_parameters: Vec<ActionParameter>,
}

impl Action {
    /// The value of a string parameter.
    pub fn param(&self, key: &str) -> Option<&str> {
        self.action_parameters
            .iter()
            .find(|p| p.key == key)
            .and_then(|p| p.value.as_str())
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionParameter {
    pub key: String,
    /// The schema allows an array, a boolean, a number, a string or an object.
    pub value: serde_json::Value,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum BlockingType {
    None,
    Soft,
    Hard,
}

/// Master control -> vehicle: actions to run now (cancelOrder, startPause, ...).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct InstantActions {
    #[serde(flatten)]
    pub header: Header,
    pub actions: Vec<Action>,
}

/// Vehicle -> master control: where it is, what is left of its order, the
/// actions' status, its errors and its load.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct State {
    #[serde(flatten)]
    pub header: Header,
    pub order_id: String,
    pub order_update_id: u32,
    pub last_node_id: String,
    pub last_node_sequence_id: u32,
    pub driving: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paused: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distance_since_last_node: Option<f64>,
    pub operating_mode: OperatingMode,
    pub node_states: Vec<NodeState>,
    pub edge_states: Vec<EdgeState>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub agv_position: Option<AgvPosition>,
    #[serde(default)]
    pub loads: Vec<Load>,
    pub action_states: Vec<ActionState>,
    pub battery_state: BatteryState,
    pub errors: Vec<Error>,
    pub safety_state: SafetyState,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum OperatingMode {
    Automatic,
    Semiautomatic,
    Manual,
    Service,
    Teachin,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct NodeState {
    pub node_id: String,
    pub sequence_id: u32,
    pub released: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub node_position: Option<NodePosition>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct EdgeState {
    pub edge_id: String,
    pub sequence_id: u32,
    pub released: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct AgvPosition {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub map_id: String,
    pub position_initialized: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Load {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load_id: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load_type: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load_position: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct ActionState {
    pub action_id: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_type: Option<String>,
    pub action_status: ActionStatus,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub result_description: Option<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum ActionStatus {
    Waiting,
    Initializing,
    Running,
    Finished,
    Failed,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct BatteryState {
    /// State of charge, %.
    pub battery_charge: f64,
    pub charging: bool,
}

/// An error the vehicle reports, with references to what caused it (the
/// rejected order's `orderId`, `orderUpdateId`, a `nodeId`, ...).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Error {
    pub error_type: String,
    pub error_references: Vec<ErrorReference>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error_description: Option<String>,
    pub error_level: ErrorLevel,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct ErrorReference {
    pub reference_key: String,
    pub reference_value: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum ErrorLevel {
    Warning,
    Fatal,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct SafetyState {
    pub e_stop: EStop,
    pub field_violation: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum EStop {
    Autoack,
    Manual,
    Remote,
    None,
}

/// Vehicle -> master control (retained, and the broker's last will):
/// whether the vehicle is online.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Connection {
    #[serde(flatten)]
    pub header: Header,
    pub connection_state: ConnectionState,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum ConnectionState {
    Online,
    Offline,
    Connectionbroken,
}

/// Vehicle -> master control: what the vehicle is and what it can do.
/// The sub-objects forkmesh does not describe yet (geometry, load sets) are
/// sent as the empty objects the schema allows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Factsheet {
    #[serde(flatten)]
    pub header: Header,
    pub type_specification: TypeSpecification,
    pub physical_parameters: PhysicalParameters,
    pub protocol_limits: ProtocolLimits,
    pub protocol_features: ProtocolFeatures,
    pub agv_geometry: serde_json::Map<String, serde_json::Value>,
    pub load_specification: serde_json::Map<String, serde_json::Value>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct TypeSpecification {
    pub series_name: String,
    /// `THREEWHEEL`: two casters and one driven, steered wheel.
    pub agv_kinematic: String,
    pub agv_class: String,
    pub max_load_mass: f64,
    pub localization_types: Vec<String>,
    pub navigation_types: Vec<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct PhysicalParameters {
    pub speed_min: f64,
    pub speed_max: f64,
    pub acceleration_max: f64,
    pub deceleration_max: f64,
    pub height_max: f64,
    pub width: f64,
    pub length: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct ProtocolLimits {
    pub max_string_lens: serde_json::Map<String, serde_json::Value>,
    pub max_array_lens: serde_json::Map<String, serde_json::Value>,
    pub timing: Timing,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Timing {
    /// s
    pub min_order_interval: f64,
    /// s
    pub min_state_interval: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct ProtocolFeatures {
    pub optional_parameters: Vec<serde_json::Value>,
    pub agv_actions: Vec<AgvAction>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct AgvAction {
    pub action_type: String,
    pub action_scopes: Vec<String>,
}

/// `stamp_ms` (ms since the Unix epoch) as ISO 8601 UTC, `1991-03-11T11:40:03.120Z`.
pub fn timestamp(stamp_ms: u64) -> String {
    let (secs, ms) = (stamp_ms / 1000, stamp_ms % 1000);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Days to a civil date (H. Hinnant's algorithm), for days >= 0.
    let z = days as i64 + 719_468;
    let era = z / 146_097;
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{ms:03}Z",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps_are_iso8601_utc() {
        assert_eq!(timestamp(0), "1970-01-01T00:00:00.000Z");
        // The schema's own example, 1991-03-11T11:40:03.12Z.
        assert_eq!(timestamp(668_691_603_120), "1991-03-11T11:40:03.120Z");
        assert_eq!(timestamp(1_709_251_199_999), "2024-02-29T23:59:59.999Z");
    }

    #[test]
    fn field_names_and_enums_are_spelled_as_in_the_schemas() {
        let s = SafetyState {
            e_stop: EStop::Autoack,
            field_violation: false,
        };
        assert_eq!(
            serde_json::to_string(&s).unwrap(),
            r#"{"eStop":"AUTOACK","fieldViolation":false}"#
        );
        let c = Connection {
            header: Header::new(7, 0, "t1"),
            connection_state: ConnectionState::Connectionbroken,
        };
        let j = serde_json::to_value(&c).unwrap();
        assert_eq!(j["headerId"], 7);
        assert_eq!(j["serialNumber"], "t1");
        assert_eq!(j["connectionState"], "CONNECTIONBROKEN");
        let back: Connection = serde_json::from_value(j).unwrap();
        assert_eq!(back, c);
        assert_eq!(topic("t1", "order"), "uagv/v2/forkmesh/t1/order");
    }
}
