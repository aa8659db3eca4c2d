//! What a restarted plant resumes from, and its check against the scenario.
//!
//! Layer: protocol.

use crate::scenario::Scenario;

/// The plant at the start of step `step`, before that step's measurements go out: what a
/// restarted plant resumes from (`plant --checkpoint FILE --resume`); `step` = the last step + 1:
/// the run is complete, and a plant resumed from it only says its end. Floats round-trip exactly
/// through JSON, so a resumed run is the same computation.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlantCheckpoint {
    pub step: u64,
    /// x_{j,i}, follower by follower.
    pub x: Vec<f64>,
    /// The last control received from each follower.
    pub held: Vec<f64>,
    /// Disturbance amplitudes in force (a run-time parameter).
    pub disturbance: Vec<f64>,
    pub deadline_misses: Vec<u64>,
}

impl PlantCheckpoint {
    /// Checks a checkpoint against the scenario: the field that does not fit, and what it must be.
    pub fn check(&self, sc: &Scenario) -> Result<(), (&'static str, String)> {
        let nf = sc.followers();
        // steps() + 1: the run is complete (written before its end is said)
        if self.step > sc.timing.steps() + 1 {
            let want = format!("a step of the run (0..={}), got {}", sc.timing.steps() + 1, self.step);
            return Err(("step", want));
        }
        if self.x.len() != nf * sc.n || self.x.iter().any(|v| !v.is_finite()) {
            return Err(("x", format!("{} finite values", nf * sc.n)));
        }
        if self.held.len() != nf || self.deadline_misses.len() != nf {
            return Err(("held / deadline_misses", format!("{nf} values each")));
        }
        Ok(())
    }
}
