//! CrossInstruct's browser app, Rust compiled to WASM: the sketching editor, scene setup, live
//! job progress and plan review.
//!
//! Everything that can be is pure Rust and tested natively: the editor's document model
//! ([`document`]) and stroke rasteriser ([`raster`]), form parsing ([`forms`]), the 3D views'
//! geometry ([`view3d`]), the job page's state and its event reducer ([`job_page`]), the plan
//! review's hit-testing, edits and export links ([`review`]) and the API's JSON shapes
//! ([`api`]). The `web` module (wasm32 only) is the thin web-sys layer that holds the DOM
//! handles, draws these models and forwards events to them.

pub mod api;
pub mod document;
pub mod forms;
pub mod job_page;
pub mod raster;
pub mod review;
pub mod view3d;

#[cfg(target_arch = "wasm32")]
mod web;
