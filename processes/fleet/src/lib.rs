//! Fleet layer (above the vehicle's mesh): VDA 5050 2.1 messages, the fleet
//! manager's task assignment and traffic control, and the vehicle side's
//! order core, all pure logic with no I/O. The transport (Zenoh) and the
//! fleet-link process are shells to come around it (docs/fleet.md).

pub mod graph;
pub mod link;
pub mod script;
pub mod sim;
pub mod traffic;
pub mod vda5050;

#[cfg(test)]
mod tests;
