//! Black-box tests of `crossinstruct serve`: each test starts the real binary on port 0 with a
//! fresh data directory and talks to it over HTTP.

mod helpers;

mod auth;
mod backends;
mod demo;
mod exports;
mod hardening;
mod images;
mod instructions;
mod jobs;
mod limits;
mod misc;
mod refinements;
mod restart;
mod reviews;
mod scenes;
mod sim;
