//! Layer: tools. The recorder (every topic of a domain into an MCAP file:
//! raw `#[repr(C)]` payloads for replay, Foxglove channels to look at) and
//! the replay that publishes a recording back into a domain. Reads every
//! topic of [`shared::topics`]; the replay writes the topics it is given.

pub mod catalog;
pub mod foxglove;
pub mod record;
pub mod replay;
