//! One cell of the matrix: an estimator on a source with a seed, run and written as one
//! JSON file ([`CellResult`]) that holds every number of the run summary, the loop
//! closures, the per-step NEES, the step-time profile against the state dimension and the
//! configuration's hash.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use segslam_pipeline::{Registry, RunConfig, RunSummary, StepRecord};
use serde::{Deserialize, Serialize};

use crate::experiments::corridor::{Trace, trace};
use crate::experiments::{Closure, PairingLog, closures};
use crate::report::{Provenance, provenance};
use crate::run::{Outputs, RunArgs, base_config, execute_with, prepare};

/// The version of the cell format; part of every configuration hash, so that `--resume`
/// reruns cells written by an older format.
pub(crate) const CELL_FORMAT: u32 = 1;

/// Where a cell's data comes from.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub(crate) enum SourceSpec {
    /// A built-in simulated world (`segslam_sim::worlds`), seeds of the simulation.
    World {
        /// Its name.
        name: String,
    },
    /// A world file (`docs/worlds.md`), seeds of the simulation.
    WorldFile {
        /// The file.
        path: PathBuf,
    },
    /// Belgioioso: real scans, synthetic odometry, seeds of the odometry.
    Belgioioso,
    /// A real log under `$SEGSLAM_DATA`: one run, no seed.
    Dataset {
        /// The dataset's name.
        name: String,
    },
}

impl SourceSpec {
    /// The source's name in tables, file names and cell keys.
    pub(crate) fn name(&self) -> String {
        match self {
            Self::World { name } | Self::Dataset { name } => name.clone(),
            Self::WorldFile { path } => format!(
                "file-{}",
                path.file_stem().map_or_else(|| "world".into(), |s| s.to_string_lossy())
            ),
            Self::Belgioioso => "belgioioso".into(),
        }
    }

    /// Whether the source takes seeds (simulations and synthetic odometry).
    pub(crate) fn seeded(&self) -> bool {
        !matches!(self, Self::Dataset { .. })
    }

    /// Whether the source is simulated (known walls, the simulator preset).
    pub(crate) fn simulated(&self) -> bool {
        matches!(self, Self::World { .. } | Self::WorldFile { .. })
    }
}

/// What a cell runs.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub(crate) struct CellKey {
    /// The source's name ([`SourceSpec::name`]).
    pub(crate) source: String,
    /// The registered estimator.
    pub(crate) estimator: String,
    /// The seed (none for a real log).
    pub(crate) seed: Option<u64>,
}

impl CellKey {
    /// The cell's path under a matrix folder, without extension:
    /// `<source>/<estimator>/seed-<s>` (or `.../log`).
    pub(crate) fn rel_path(&self) -> PathBuf {
        let leaf = self.seed.map_or_else(|| "log".to_string(), |s| format!("seed-{s}"));
        Path::new(&self.source).join(&self.estimator).join(leaf)
    }
}

/// Everything a cell is run with but the source and the seed.
#[derive(Debug, Clone)]
pub(crate) struct CellOptions {
    /// A run configuration file for every cell (else the presets).
    pub(crate) config: Option<PathBuf>,
    /// The association for every cell (else the configuration's).
    pub(crate) assoc: Option<String>,
    /// Scans of every source to keep (`--max-scans`), none for all.
    pub(crate) max_scans: Option<usize>,
    /// Scans of a real log to keep (`--quick`), none for all.
    pub(crate) max_scans_real: Option<usize>,
}

/// A cell to run.
#[derive(Debug, Clone)]
pub(crate) struct Cell {
    /// Its key.
    pub(crate) key: CellKey,
    /// Its source.
    pub(crate) spec: SourceSpec,
}

/// The step time in one band of state dimensions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct CostBin {
    /// Median state dimension of the steps in the band.
    pub(crate) state_dim: f64,
    /// Median number of features of those steps.
    pub(crate) features: f64,
    /// Steps in the band.
    pub(crate) steps: usize,
    /// Median step time (ms).
    pub(crate) step_ms: f64,
}

/// A cell's results, as written to `cells/<source>/<estimator>/<seed>.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct CellResult {
    /// What ran.
    pub(crate) key: CellKey,
    /// Its source.
    pub(crate) spec: SourceSpec,
    /// FNV-1a hash of the configuration, the source and the seed (hex).
    pub(crate) config_hash: String,
    /// The run configuration used (TOML).
    pub(crate) config: String,
    /// Scans kept of the source (`--quick` on real logs), if not all.
    pub(crate) max_scans: Option<usize>,
    /// Whether the estimator maps with shape constraints (registry capability).
    pub(crate) shape_constraints: bool,
    /// Why the cell could not run, if it could not.
    pub(crate) error: Option<String>,
    /// Every number of the run summary.
    pub(crate) summary: Option<RunSummary>,
    /// The loop closures found on the reference, with their verdicts.
    pub(crate) closures: Vec<Closure>,
    /// NEES of the robot pose at each step (none where there is no reference or no
    /// positive definite covariance).
    pub(crate) nees: Vec<Option<f64>>,
    /// The heading variance along the route (the `corridor` world: Fig. 17).
    pub(crate) heading: Option<Trace>,
    /// Step time against the state dimension.
    pub(crate) cost: Vec<CostBin>,
    /// Where and when the cell ran (skipped by `cargo xtask compare`).
    pub(crate) provenance: Option<ProvenanceRecord>,
}

/// [`Provenance`] in a form that reads back.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct ProvenanceRecord {
    /// `git rev-parse HEAD` (`+dirty` when modified).
    pub(crate) git_revision: String,
    /// The machine.
    pub(crate) host: String,
    /// Seconds since the Unix epoch.
    pub(crate) unix_time: u64,
}

impl From<Provenance> for ProvenanceRecord {
    fn from(p: Provenance) -> Self {
        Self { git_revision: p.git_revision, host: p.host, unix_time: p.unix_time }
    }
}

/// FNV-1a, 64 bits: a hash that is the same on every machine and toolchain.
pub(crate) fn fnv1a(parts: &[&[u8]]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for part in parts {
        for &b in *part {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        // A separator, so that ("ab", "c") and ("a", "bc") differ.
        h ^= 0xff;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

impl Cell {
    /// The arguments of `cargo xtask run` for this cell.
    fn run_args(&self, options: &CellOptions) -> RunArgs {
        let mut a = RunArgs::sim("loop");
        a.sim = None;
        match &self.spec {
            SourceSpec::World { name } => a.sim = Some(name.clone()),
            SourceSpec::WorldFile { path } => a.world = Some(path.clone()),
            SourceSpec::Belgioioso => a.dataset = Some("belgioioso".into()),
            SourceSpec::Dataset { name } => {
                a.dataset = Some(name.clone());
                a.max_scans = options.max_scans_real;
            }
        }
        if let Some(m) = options.max_scans {
            a.max_scans = Some(a.max_scans.map_or(m, |q| q.min(m)));
        }
        a.seed = self.key.seed;
        a.estimator = Some(self.key.estimator.clone());
        a.config.clone_from(&options.config);
        a.assoc.clone_from(&options.assoc);
        a.quiet = true;
        a.no_mcap = true;
        a.no_plots = true;
        a
    }

    /// The configuration the cell runs with and its hash, without running (for
    /// `--resume`).
    pub(crate) fn configuration(
        &self,
        options: &CellOptions,
        registry: &Registry,
    ) -> Result<(String, String)> {
        let args = self.run_args(options);
        let preset = match &self.spec {
            s if s.simulated() => RunConfig::simulator(),
            SourceSpec::Belgioioso => RunConfig::real_wheels(),
            _ => RunConfig::real(),
        };
        let config = base_config(&args, preset, registry)?.to_toml()?;
        let world = match &self.spec {
            SourceSpec::WorldFile { path } => std::fs::read(path)
                .with_context(|| format!("reading the world file {}", path.display()))?,
            _ => Vec::new(),
        };
        let spec = serde_json::to_string(&self.spec)?;
        let seed = format!("{:?}", self.key.seed);
        let max_scans = format!("{:?}", args.max_scans);
        let format = CELL_FORMAT.to_string();
        let hash = fnv1a(&[
            format.as_bytes(),
            config.as_bytes(),
            spec.as_bytes(),
            &world,
            seed.as_bytes(),
            max_scans.as_bytes(),
        ]);
        Ok((config, hash))
    }

    /// Runs the cell (its run's files under `runs`), or records why it could not.
    pub(crate) fn run(
        &self,
        options: &CellOptions,
        registry: &Registry,
        runs: &Path,
    ) -> CellResult {
        let shape_constraints =
            registry.get(&self.key.estimator).is_ok_and(|r| r.capabilities().shape_constraints);
        let args = self.run_args(options);
        let mut result = CellResult {
            key: self.key.clone(),
            spec: self.spec.clone(),
            config_hash: String::new(),
            config: String::new(),
            max_scans: args.max_scans,
            shape_constraints,
            error: None,
            summary: None,
            closures: Vec::new(),
            nees: Vec::new(),
            heading: None,
            cost: Vec::new(),
            provenance: Some(provenance("cargo xtask matrix").into()),
        };
        if let Err(e) = self.run_into(&args, options, registry, runs, &mut result) {
            result.error = Some(format!("{e:#}"));
        }
        result
    }

    fn run_into(
        &self,
        args: &RunArgs,
        options: &CellOptions,
        registry: &Registry,
        runs: &Path,
        result: &mut CellResult,
    ) -> Result<()> {
        let (config, hash) = self.configuration(options, registry)?;
        result.config = config;
        result.config_hash = hash;
        let prepared = prepare(args, registry)?;
        let outputs = Outputs {
            mcap: false,
            ros2_out: None,
            plots: false,
            progress: false,
            map_every: 0,
            max_scans: args.max_scans,
            interruptible: false,
        };
        let mut log = PairingLog::default();
        let finished =
            execute_with(prepared, outputs, &runs.join(self.key.rel_path()), &mut [&mut log])?;
        result.closures = closures(&finished, &log, self.spec.simulated())?;
        result.nees = finished.records.iter().map(|r| r.nees).collect();
        if matches!(&self.spec, SourceSpec::World { name } if name == "corridor") {
            result.heading =
                Some(trace(&self.key.estimator, &finished.records, finished.summary.anees)?);
        }
        result.cost = cost_profile(&finished.records);
        result.summary = Some(finished.summary);
        Ok(())
    }
}

/// Bands per doubling of the state dimension in [`cost_profile`].
const BANDS_PER_OCTAVE: f64 = 4.0;

/// The median step time in bands of the state dimension, a quarter of an octave wide.
pub(crate) fn cost_profile(records: &[StepRecord]) -> Vec<CostBin> {
    let mut bands: std::collections::BTreeMap<i64, Vec<&StepRecord>> = Default::default();
    for r in records.iter().filter(|r| r.state_dim > 0 && r.step_ms.is_finite()) {
        let band = ((r.state_dim as f64).log2() * BANDS_PER_OCTAVE).floor() as i64;
        bands.entry(band).or_default().push(r);
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        segslam_eval::nees::median(&v)
    };
    bands
        .into_values()
        .map(|steps| CostBin {
            state_dim: median(steps.iter().map(|r| r.state_dim as f64).collect()),
            features: median(steps.iter().map(|r| r.features as f64).collect()),
            steps: steps.len(),
            step_ms: median(steps.iter().map(|r| r.step_ms).collect()),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hash_is_fixed_and_separates_its_parts() {
        // No part at all: the FNV-1a offset basis.
        let empty = fnv1a(&[]);
        assert_eq!(empty, "cbf29ce484222325");
        assert_ne!(fnv1a(&[b"ab", b"c"]), fnv1a(&[b"a", b"bc"]));
        assert_eq!(fnv1a(&[b"config"]), fnv1a(&[b"config"]));
        assert_ne!(fnv1a(&[b"config"]), fnv1a(&[b"config "]));
    }

    #[test]
    fn cell_paths_name_the_source_the_estimator_and_the_seed() {
        let key = CellKey { source: "loop".into(), estimator: "ekf".into(), seed: Some(3) };
        assert_eq!(key.rel_path(), Path::new("loop/ekf/seed-3"));
        let key = CellKey { seed: None, source: "intel".into(), ..key };
        assert_eq!(key.rel_path(), Path::new("intel/ekf/log"));
        let file = SourceSpec::WorldFile { path: "fixtures/world-files/lab.json".into() };
        assert_eq!(file.name(), "file-lab");
        assert!(file.simulated() && file.seeded());
        assert!(!SourceSpec::Dataset { name: "intel".into() }.seeded());
    }
}
