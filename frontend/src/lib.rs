//! CrossInstruct's browser app (Rust compiled to WASM). The canvas editor and review pages are
//! built on the core crate's domain types; see the frontend issue for the plan.
