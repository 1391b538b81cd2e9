//! Deliberative layer: plans tasks into series of actions ([`tasks`]), paths
//! with A* over the map's via points ([`planner`], paper section 4.1), and the
//! process that takes tasks, publishes deliberative/plan, replans on the
//! sequencer's timeout and follows the progress ([`process`]).

#[cfg(any(test, feature = "fuzzing"))]
pub mod fuzz;
pub mod planner;
pub mod process;
pub mod tasks;

pub use process::run;
