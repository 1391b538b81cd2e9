//! Resource layer: the webcam. Detects the pallet's AprilTag (tag36h11) in each
//! frame, estimates its pose and publishes the pallet configuration (x_g, y_g,
//! theta_g, z_g) in the world frame on resource/pallet; reads sim/frame (or a
//! V4L2 webcam, feature `v4l2`), resource/pose and deliberative/plan (the tag
//! of the pallet to engage). The renderer that draws sim/frame is the
//! simulator's (processes/sim/render); this crate's tests render with it.

// Pixel and cell grids read clearer with their indices.
#![allow(clippy::needless_range_loop)]

pub mod collect;
pub mod config;
pub mod core;
pub mod detect;
pub mod edges;
pub mod estimate;
pub mod geometry;
pub mod history;
pub mod pose;
pub mod process;
pub mod source;
pub mod tag36h11;
pub mod wanted;

pub use crate::core::{CameraCore, Histories};
pub use config::{CameraConfig, CameraMount};
pub use estimate::{Estimate, Measured, Measurer, Rejection, Tracker};
pub use geometry::{CameraModel, PalletPose};
pub use process::{run, run_with};
pub use source::{FrameSource, FrameView, SimFrames};
