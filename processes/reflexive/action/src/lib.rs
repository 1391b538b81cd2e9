//! Layer: reflexive. The action modules of the paper (configuration control,
//! path tracking, collision avoidance) as a pure library ([`control`]), the
//! core that runs them with the protective stop ([`core`], the one
//! `forkmesh simulate` ([`offline`]) drives too), the process's decisions
//! around it ([`node`]: which command runs, the status) and the shell that
//! runs it on the mesh ([`process`]: reads resource/pose, resource/scan,
//! resource/vehicle and sequencer/action_command; writes
//! reflexive/motor_command and action/status).

pub mod carry;
pub mod control;
pub mod core;
#[cfg(any(test, feature = "fuzzing"))]
pub mod fuzz;
pub mod node;
pub mod offline;
pub mod process;
pub mod protective;
pub mod scan_synth;
