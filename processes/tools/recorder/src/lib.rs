//! Layer: tools. The recorder (every topic of a domain into an MCAP file:
//! raw `#[repr(C)]` payloads for replay, Foxglove channels to look at) and
//! the replay that publishes a recording back into a domain, and the live
//! view (the same Foxglove channels over a Foxglove WebSocket server). Reads
//! every topic of [`shared::topics`]; the replay writes the topics it is given.

pub mod catalog;
pub mod foxglove;
pub mod foxglove_ws;
pub mod logs;
pub mod record;
pub mod replay;
pub mod view;
