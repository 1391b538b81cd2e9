//! Layer: all. What two or more forkmesh processes share: the contracts
//! (message types and their topics, from the contracts crate, re-exported as
//! [`msg`] and [`topics`]), configuration, the monotonic clock, the ports,
//! geometry and the vehicle model. The serial line (feature `devices`),
//! latency statistics (`stats`), the log files (`logging`) and the SVG
//! pictures (`plot`) are compiled only by the crates that turn them on; the
//! device codecs are a crate of their own (shared/codecs).

pub use contracts::{msg, topics};

pub mod checkpoint;
pub mod clock;
pub mod commander;
pub mod config;
#[cfg(any(test, feature = "fuzzing"))]
pub mod fuzz;
pub mod geometry;
pub mod ipc;
pub mod lock;
#[cfg(feature = "logging")]
pub mod logging;
pub mod map;
pub mod model;
#[cfg(feature = "plot")]
pub mod plot;
pub mod procfs;
pub mod rt;
#[cfg(feature = "devices")]
pub mod serial;
#[cfg(feature = "stats")]
pub mod stats;
pub mod stop;
pub mod validate;
