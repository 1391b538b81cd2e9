//! The fleet's key expressions: VDA 5050's topic layout
//! `<interface>/<majorVersion>/<manufacturer>/<serialNumber>/<topic>`
//! (`fleet::vda5050::topic`, e.g. `uagv/v2/forkmesh/truck1/order`), and the
//! manager's own queryables for the operator's commands.

use fleet::vda5050 as v;

pub const ORDER: &str = "order";
pub const INSTANT_ACTIONS: &str = "instantActions";
pub const STATE: &str = "state";
pub const CONNECTION: &str = "connection";
pub const FACTSHEET: &str = "factsheet";

/// One vehicle's key for `topic`.
pub fn vehicle(serial: &str, topic: &str) -> String {
    v::topic(serial, topic)
}

/// Every vehicle's key for `topic` (the manager's subscriptions).
pub fn every_vehicle(topic: &str) -> String {
    v::topic("*", topic)
}

/// The serial number in a vehicle key of `topic`.
pub fn serial_of<'a>(key: &'a str, topic: &str) -> Option<&'a str> {
    // `uagv/v2/<manufacturer>/`: the topic of no serial, less its last `/`.
    let prefix = v::topic("", "");
    let rest = key.strip_prefix(&prefix[..prefix.len() - 1])?;
    let (serial, t) = rest.split_once('/')?;
    (t == topic && !serial.is_empty() && !serial.contains('/')).then_some(serial)
}

/// The manager's queryables for `forkmesh fleet task` and `fleet status`
/// (not VDA 5050: the operator's side of master control).
pub const MANAGER_TASK: &str = "forkmesh/fleet/task";
pub const MANAGER_STATUS: &str = "forkmesh/fleet/status";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_follow_the_vda5050_layout() {
        assert_eq!(vehicle("truck1", ORDER), "uagv/v2/forkmesh/truck1/order");
        assert_eq!(every_vehicle(STATE), "uagv/v2/forkmesh/*/state");
        let k = vehicle("truck1", STATE);
        assert_eq!(serial_of(&k, STATE), Some("truck1"));
        assert_eq!(serial_of(&k, ORDER), None);
        assert_eq!(serial_of("uagv/v2/other/truck1/state", STATE), None);
        assert_eq!(serial_of("uagv/v2/forkmesh//state", STATE), None);
        assert_eq!(serial_of("uagv/v1/forkmesh/a/state", STATE), None);
    }
}
