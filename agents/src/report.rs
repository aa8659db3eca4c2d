//! Bridges a run to the plots.
use crate::scenario::Scenario;
use crate::sim::RunResult;
use std::path::{Path, PathBuf};

pub fn plot_run(_dir: &Path, _sc: &Scenario, _res: &RunResult) -> Result<Vec<PathBuf>, String> {
    Err("plots not built yet".into())
}
