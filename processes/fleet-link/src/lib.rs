//! Fleet layer over Zenoh: the vehicle's fleet-link process (VDA 5050
//! order and instantActions in; state, connection, factsheet and a
//! liveliness token out) and the fleet manager's shell, both around the
//! pure cores of the `fleet` crate. The only crate of the workspace that
//! uses Zenoh.

pub mod bench;
pub mod config;
pub mod core;
pub mod follow;
pub mod keys;
pub mod manager;
pub mod process;
pub mod transport;

pub use config::FleetConfig;
pub use process::run;
