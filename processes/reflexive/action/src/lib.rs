//! Layer: reflexive. The action modules of the paper (configuration control,
//! path tracking, collision avoidance) as a pure library ([`control`]), the
//! action process that runs them on the mesh ([`process`]: reads
//! resource/pose, resource/scan, resource/vehicle; writes
//! reflexive/motor_command), and `forkmesh simulate` ([`offline`]).

pub mod carry;
pub mod control;
#[cfg(any(test, feature = "fuzzing"))]
pub mod fuzz;
pub mod offline;
pub mod process;
pub mod protective;
pub mod scan_synth;
