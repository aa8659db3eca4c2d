//! mas-consensus: adaptive fuzzy predefined-time consensus tracking of strict-feedback
//! multi-agent systems (Zhu & Li, AIMS Mathematics 2025).
//!
//! Layers, each a folder, from the bottom; a module imports only layers below its own (the test
//! `layers::imports_go_down_only` checks it):
//!
//! | layer | holds |
//! |---|---|
//! | [`bounds`], [`error`] | value bounds; field errors |
//! | [`control`] | the pure control core: law, fuzzy basis, controller, graph, link faults |
//! | [`plant`] | follower dynamics (the plant models) |
//! | [`scenario`] | a scenario file, validated and resolved |
//! | [`record`] | the run record: row layout, metrics, CSV / summary / MCAP writers |
//! | [`sim`] | the in-process simulator and its studies (convergence, sweep) |
//! | [`protocol`] | the node protocols as sans-IO machines (above `sim`, which its tests hold them against) |
//! | [`report`] | plots and comparison tables of records |
//! | [`dst`] | deterministic simulation of whole runs over the protocol machines |
//! | [`node`] | the node runtime over DDS (follower, plant, recorder) |
//!
//! The binaries (`src/bin`) sit on top.

pub mod bounds;
pub mod control;
pub mod dst;
pub mod error;
pub mod node;
pub mod plant;
pub mod protocol;
pub mod record;
pub mod report;
pub mod scenario;
pub mod sim;

#[cfg(test)]
mod layers;
