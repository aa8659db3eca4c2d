//! mas-consensus: adaptive fuzzy predefined-time consensus tracking of strict-feedback
//! multi-agent systems (Zhu & Li, AIMS Mathematics 2025).
//!
//! The pure core (no I/O): [`law`], [`fuzzy`], [`controller`], [`graph`], [`plant`],
//! [`scenario`], and the in-process simulator [`sim`].

pub mod bag;
pub mod controller;
pub mod error;
pub mod faults;
pub mod fuzzy;
pub mod graph;
pub mod law;
pub mod node;
pub mod output;
pub mod plant;
pub mod plot;
pub mod report;
pub mod scenario;
pub mod sim;
pub mod study;
