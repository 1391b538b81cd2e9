//! Layer: all. The contracts every forkmesh process shares and nothing else:
//! the payload types that travel through shared memory ([`msg`]) and the
//! topic registry with its QoS ([`topics`]). Depends on iceoryx2 and serde
//! only; `shared` re-exports both modules, so `shared::msg` and
//! `shared::topics` are these.

#[macro_use]
mod byte_enum;
pub mod msg;
pub mod topics;

pub use byte_enum::Unknown;
