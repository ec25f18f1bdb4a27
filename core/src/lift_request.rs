//! The JSON contract of `crossinstruct lift`: cameras, a pixel sigma and per-point tracks in,
//! one Gaussian (or an error) per point out.

use nalgebra::Point2;
use serde::{Deserialize, Serialize};

use crate::camera::{Camera, CameraCalibration};
use crate::lift::{LiftMethod, LiftOptions, Lifter, Observation, RaycastOptions};

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LiftRequest {
    pub cameras: Vec<CameraCalibration>,
    /// Standard deviation of every pixel, per axis, in pixels.
    #[serde(default = "default_sigma")]
    pub pixel_sigma: f64,
    #[serde(default)]
    pub method: LiftMethod,
    #[serde(default)]
    pub raycast: Option<RaycastOptions>,
    /// `tracks[point][view]`: a pixel `[u, v]` or `null` where the point is not seen.
    pub tracks: Vec<Vec<Option<[f64; 2]>>>,
}

fn default_sigma() -> f64 {
    2.0
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum LiftedOrError {
    Point {
        mean: [f64; 3],
        cov: [[f64; 3]; 3],
        views_used: usize,
        reprojection_error_px: f64,
    },
    Error {
        error: String,
    },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LiftResponse {
    pub points: Vec<LiftedOrError>,
}

/// A request that cannot be lifted at all (as opposed to one point that fails).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LiftRequestError {
    #[error("cameras[{index}]: {message}")]
    Camera { index: usize, message: String },
    #[error("need at least 2 cameras, got {0}")]
    TooFewCameras(usize),
    #[error("pixel_sigma must be a positive number of pixels, got {0}")]
    BadSigma(f64),
    #[error("tracks[{point}] has {got} entries; expected one per camera ({expected})")]
    TrackLength {
        point: usize,
        got: usize,
        expected: usize,
    },
}

impl LiftRequest {
    pub fn run(&self) -> Result<LiftResponse, LiftRequestError> {
        if self.cameras.len() < 2 {
            return Err(LiftRequestError::TooFewCameras(self.cameras.len()));
        }
        if !(self.pixel_sigma.is_finite() && self.pixel_sigma > 0.0) {
            return Err(LiftRequestError::BadSigma(self.pixel_sigma));
        }
        let cameras = self
            .cameras
            .iter()
            .enumerate()
            .map(|(index, c)| {
                Camera::from_calibration(c).map_err(|e| LiftRequestError::Camera {
                    index,
                    message: e.to_string(),
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let options = LiftOptions {
            method: self.method,
            raycast: self.raycast.unwrap_or_default(),
            ..LiftOptions::default()
        };
        let mut lifter = Lifter::new();
        let mut points = Vec::with_capacity(self.tracks.len());
        for (index, track) in self.tracks.iter().enumerate() {
            if track.len() != cameras.len() {
                return Err(LiftRequestError::TrackLength {
                    point: index,
                    got: track.len(),
                    expected: cameras.len(),
                });
            }
            let observations: Vec<Option<Observation>> = track
                .iter()
                .map(|p| {
                    p.map(|[u, v]| Observation::isotropic(Point2::new(u, v), self.pixel_sigma))
                })
                .collect();
            points.push(
                match lifter.lift(&cameras, &observations, &options, index as u64) {
                    Ok(p) => LiftedOrError::Point {
                        mean: p.mean.coords.into(),
                        cov: std::array::from_fn(|r| std::array::from_fn(|c| p.cov[(r, c)])),
                        views_used: p.views_used,
                        reprojection_error_px: p.reprojection_error_px,
                    },
                    Err(e) => LiftedOrError::Error {
                        error: e.to_string(),
                    },
                },
            );
        }
        Ok(LiftResponse { points })
    }
}
