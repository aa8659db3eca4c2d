//! The control core of the paper, pure functions and structs with no I/O: the law's functions
//! ([`law`]: (4.1)-(4.5), the comparison law (5.2)), the fuzzy basis ([`fuzzy`]), one follower's
//! backstepping controller with its command filters and adaptive laws ([`controller`]: (4.7),
//! (4.23), (4.32)), the communication graph ([`graph`]), what a faulty link delivers
//! ([`faults`]) and what a follower's in-links give its controller ([`links`]).
//!
//! Layer: imports only `bounds` and `error` of this crate.

pub mod controller;
pub mod faults;
pub mod fuzzy;
pub mod graph;
pub mod law;
pub mod links;
