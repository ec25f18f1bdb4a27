//! Browser tests of the web UI: the real server (port 0, fresh data directory) driven through
//! headless Debian Chromium with chromedriver and fantoccini. Real pointer and key events draw
//! in the editor; jobs run on the fixture scene with the built-in planner. Screenshots go to
//! `target/screenshots/` so anyone can see what a user sees.
//!
//! Needs the WASM bundle in `static/pkg/` (`cargo xtask test` and `cargo xtask bundle` build it)
//! and `/usr/bin/chromium` + `/usr/bin/chromedriver` (`cargo xtask setup` installs them).
//!
//! One module per page: [`editor`], [`scenes`], [`jobs`] (submitting a job and following it on
//! its page), [`job_page`] (reviewing, editing and exporting a plan), [`refinement`] (runs in
//! the simulator on the job page) and [`demo`] (a fresh
//! server's first minute); [`support`] starts the server and the browser and drives them.

mod demo;
mod editor;
mod job_page;
mod jobs;
mod refinement;
mod scenes;
mod support;
