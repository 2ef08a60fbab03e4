//! Shrinking a run that did not end clean to a small reproduction, and writing it out as
//! the files `cargo xtask run` reads.

use std::path::Path;

use anyhow::{Context, Result};
use segslam_pipeline::Registry;
use serde::{Deserialize, Serialize};

use super::case::{Case, Outcome, execute, setup};
use crate::report::write_json;

/// A reproduction: the case with simpler settings where they keep the outcome, and the
/// fewest scans that still give it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Shrunk {
    /// The case after simplification (its seed, world and estimator are the original's).
    pub(crate) case: Case,
    /// The fewest scans that give the outcome.
    pub(crate) max_scans: usize,
    /// The outcome of the reproduction (same class and kind as the original's).
    pub(crate) outcome: Outcome,
    /// Runs the shrinking took.
    pub(crate) runs: usize,
}

/// Shrinks `case`, whose full run gave `outcome`: bisects the scan count (the smallest `n`
/// found whose run gives the same class and kind; the run at `n` is checked, so the
/// reproduction holds even where the outcome is not monotone in `n`), then tries simpler
/// settings one at a time (calibrated noise, 180 beams), keeping each that still gives the
/// outcome, and bisects again if one was kept.
pub(crate) fn shrink(case: &Case, outcome: &Outcome, registry: &Registry) -> Shrunk {
    let mut runs = 0;
    let mut fails = |c: &Case, n: usize| {
        runs += 1;
        let o = execute(c, registry, n);
        o.same_as(outcome).then_some(o)
    };
    let mut best = case.clone();
    let (mut n, mut found) = bisect(&best, case.steps, outcome.clone(), &mut fails);
    let simpler: [fn(&Case) -> Case; 2] =
        [|c| Case { noise_scale: 1.0, ..c.clone() }, |c| Case { beams: 180, ..c.clone() }];
    let mut changed = false;
    for simplify in simpler {
        let candidate = simplify(&best);
        if candidate == best {
            continue;
        }
        if let Some(o) = fails(&candidate, n) {
            best = candidate;
            found = o;
            changed = true;
        }
    }
    if changed {
        (n, found) = bisect(&best, n, found, &mut fails);
    }
    Shrunk { case: best, max_scans: n, outcome: found, runs }
}

/// The smallest scan count in `1..=hi` found by bisection whose run `fails`, given that the
/// run of `hi` scans gave `at_hi`.
fn bisect(
    case: &Case,
    hi: usize,
    at_hi: Outcome,
    fails: &mut impl FnMut(&Case, usize) -> Option<Outcome>,
) -> (usize, Outcome) {
    let (mut lo, mut hi, mut found) = (0, hi, at_hi);
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        match fails(case, mid) {
            Some(o) => {
                hi = mid;
                found = o;
            }
            None => lo = mid,
        }
    }
    (hi, found)
}

/// What `failure.json` holds.
#[derive(Debug, Serialize)]
struct FailureFile<'a> {
    /// The run as the soak drew it.
    original: &'a Case,
    /// How it ended.
    outcome: &'a Outcome,
    /// The reproduction.
    shrunk: &'a Shrunk,
    /// The seed of the world and the simulation.
    seed: u64,
    /// The command that reproduces it.
    command: &'a str,
}

/// The `cargo xtask run` command that reproduces `shrunk` from the files in `dir`.
pub(crate) fn command(dir: &Path, shrunk: &Shrunk) -> String {
    let c = &shrunk.case;
    format!(
        "cargo xtask run --world {world} --config {config} --seed {} --max-scans {} --beams {} \
         --noise-scale {} --no-mcap --no-plots --out {out}",
        c.seed,
        shrunk.max_scans,
        c.beams,
        c.noise_scale,
        world = dir.join("world.json").display(),
        config = dir.join("config.toml").display(),
        out = dir.join("run").display(),
    )
}

/// Writes the reproduction of `shrunk` into `dir`: `world.json`, `config.toml`,
/// `command.txt` and `failure.json` (the original case and outcome, the reproduction, the
/// seed, the command).
///
/// # Errors
/// A setup that fails (it did not when the case ran) or a file that cannot be written.
pub(crate) fn write(
    dir: &Path,
    original: &Case,
    outcome: &Outcome,
    shrunk: &Shrunk,
    registry: &Registry,
) -> Result<()> {
    let s = setup(&shrunk.case, registry)
        .map_err(|(stage, e)| e.context(format!("setting up the reproduction ({stage})")))?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let file = |name: &str, text: &str| {
        let path = dir.join(name);
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
    };
    file("world.json", &s.world_json)?;
    file("config.toml", &s.config_toml)?;
    let command = command(dir, shrunk);
    file("command.txt", &format!("{command}\n"))?;
    write_json(
        &dir.join("failure.json"),
        &FailureFile { original, outcome, shrunk, seed: shrunk.case.seed, command: &command },
    )
}
