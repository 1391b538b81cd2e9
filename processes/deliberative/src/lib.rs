//! Deliberative layer: plans tasks into series of actions ([`tasks`]), paths
//! with A* over the map's via points ([`planner`], paper section 4.1), the
//! core that takes tasks, replans on the sequencer's timeout and follows the
//! progress ([`core`]), and the process around it that publishes
//! deliberative/plan ([`process`]).

pub mod core;
#[cfg(any(test, feature = "fuzzing"))]
pub mod fuzz;
pub mod planner;
pub mod process;
pub mod tasks;

pub use process::run;
