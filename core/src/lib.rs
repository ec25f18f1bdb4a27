//! CrossInstruct's pure core: domain types, calibrated cameras, lifting of per-view pixels to 3D
//! Gaussians, and trajectory distributions. No I/O, so the server and the WASM frontend share it.

pub mod camera;
pub mod domain;
pub mod edit;
pub mod lift;
pub mod lift_request;
pub mod npy;
pub mod plan;
pub mod trajectory;

pub use camera::{CalibrationError, Camera, CameraCalibration, Convention};
pub use lift::{LiftError, LiftMethod, LiftOptions, LiftedPoint, Observation};
