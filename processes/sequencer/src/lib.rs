//! Sequencing layer: the finite state machine of the paper's Figure 7 that
//! regulates planning, path tracking, collision avoidance and configuration
//! control ([`fsm`], pure), extended with the pick-and-place steps, Fault and
//! Paused ([`core`], pure), and the process around them ([`process`]).

pub mod core;
pub mod fsm;
#[cfg(any(test, feature = "fuzzing"))]
pub mod fuzz;
pub mod process;
pub mod resume;

pub use process::run;
