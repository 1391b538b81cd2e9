//! Layer: all. The runtime every forkmesh process stands on: the monotonic
//! clock, the ports (`ipc`) and the payload checks, checkpoints, the process
//! lock, signals, real-time setup. It re-exports the crates it is built on,
//! so that a process names one: the contracts (as [`msg`] and [`topics`]),
//! the configuration with the map ([`config`], [`map`]) and [`geometry`].
//! The serial line (feature `devices`), latency statistics (`stats`), the
//! log files (`logging`) and the SVG pictures (`plot`) are compiled only by
//! the crates that turn them on; the device codecs (shared/codecs) and the
//! vehicle model (shared/model) are crates that only their users take.

pub use config::map;
pub use contracts::{msg, topics};
pub use {config, geometry};

pub mod checkpoint;
pub mod clock;
pub mod commander;
#[cfg(any(test, feature = "fuzzing"))]
pub mod fuzz;
pub mod ipc;
pub mod lock;
#[cfg(feature = "logging")]
pub mod logging;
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
