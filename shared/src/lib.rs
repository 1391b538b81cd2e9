//! Layer: all. The contracts that two or more forkmesh processes share: message
//! types and their topics, configuration, the monotonic clock, geometry, the
//! vehicle model and the device protocol codecs (used by drivers and emulators).

pub mod checkpoint;
pub mod clock;
pub mod commander;
pub mod config;
#[cfg(any(test, feature = "fuzzing"))]
pub mod fuzz;
pub mod geometry;
pub mod ipc;
pub mod lock;
pub mod logging;
pub mod map;
pub mod model;
pub mod msg;
pub mod protocol;
pub mod rt;
pub mod serial;
pub mod stats;
pub mod topics;
pub mod validate;
