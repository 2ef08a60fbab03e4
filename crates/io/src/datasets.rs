//! The datasets under `$SEGSLAM_DATA` (see `../shared/datasets/README.md`): how to read each
//! one, and opening a dataset folder.
//!
//! ```no_run
//! use segslam_io::datasets::{Dataset, data_root};
//! let Some(root) = data_root() else { return Ok(()) }; // SEGSLAM_DATA unset
//! let intel = Dataset::open(&root, "intel")?;
//! println!("{} scans, {} relations", intel.log.num_scans(), intel.relations.map_or(0, |r| r.len()));
//! # Ok::<(), segslam_io::IoError>(())
//! ```
//!
//! The presets hold only reading conventions taken from the datasets README (no-return
//! values, sensor offsets, record order); the counts and time spans that the README lists
//! are checked by this crate's tests (`tests/datasets.rs`).

use std::path::{Path, PathBuf};

use segslam_eval::Relation;
use segslam_geometry::Pose2;
use serde::Serialize;

use crate::IoError;
use crate::carmen::{CarmenConfig, CarmenLog, RecordOrder};
use crate::relations::read_relations;

/// The environment variable holding the absolute path of the folder with the dataset
/// folders.
pub const DATA_ENV: &str = "SEGSLAM_DATA";

/// What a dataset may be used for (GUIDE.md: parameters are chosen on intel and mit-csail
/// only).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DatasetRole {
    /// Parameters may be tuned on it.
    Tuning,
    /// Held out: evaluation only.
    Evaluation,
    /// Its relations cannot be matched (synthetic timestamps): qualitative runs only.
    Qualitative,
    /// A SLAM output with corrected poses, no raw odometry (Belgioioso).
    CorrectedPoses,
}

/// How to read one of the datasets.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DatasetSpec {
    /// Folder name (also the dataset's name).
    pub name: &'static str,
    /// The log file in the folder.
    pub log_file: &'static str,
    /// The relations file in the folder, if any.
    pub relations_file: Option<&'static str>,
    /// False when the relations exist but cannot be matched to the log (mit-killian).
    pub relations_matchable: bool,
    /// The FLASER no-return value (m), from the README's per-dataset table.
    pub flaser_max_range: f64,
    /// The front laser's place on the robot, when the log's poses do not carry it.
    pub front_laser_offset: Option<Pose2>,
    /// Record order.
    pub order: RecordOrder,
    /// What it may be used for.
    pub role: DatasetRole,
}

impl DatasetSpec {
    /// The reader configuration of this dataset.
    #[must_use]
    pub fn config(&self) -> CarmenConfig {
        CarmenConfig {
            flaser_max_range: self.flaser_max_range,
            front_laser_offset: self.front_laser_offset,
            order: self.order,
            ..CarmenConfig::default()
        }
    }
}

/// Every dataset of `../shared/datasets/`, with the values its README gives.
pub const DATASETS: &[DatasetSpec] = &[
    DatasetSpec {
        name: "intel",
        log_file: "intel.clf.gz",
        relations_file: Some("intel.relations"),
        relations_matchable: true,
        flaser_max_range: 81.83,
        front_laser_offset: None,
        // File order: the timestamps of 631 of its 13631 scans go back in time (one 0.18 s
        // early, three scans later in the file), while their embedded odometry and their
        // beams (a rotation of 5-6° per scan in the turns) follow the file. Sorted by time,
        // such a scan landed three scans late and matched 15° behind the robot.
        order: RecordOrder::File,
        role: DatasetRole::Tuning,
    },
    DatasetSpec {
        name: "aces",
        log_file: "aces.clf.gz",
        relations_file: Some("aces.relations"),
        relations_matchable: true,
        flaser_max_range: 50.0,
        front_laser_offset: None,
        order: RecordOrder::Timestamp,
        role: DatasetRole::Evaluation,
    },
    DatasetSpec {
        name: "fr079",
        log_file: "fr079.clf.gz",
        relations_file: Some("fr079.relations"),
        relations_matchable: true,
        flaser_max_range: 81.91,
        // "laser 0.04 m ahead of the base (from the source converter's config)".
        front_laser_offset: Some(Pose2 { x: 0.04, y: 0.0, theta: 0.0 }),
        order: RecordOrder::Timestamp,
        role: DatasetRole::Evaluation,
    },
    DatasetSpec {
        name: "mit-csail",
        log_file: "mit-csail.clf",
        relations_file: Some("mit-csail.relations"),
        relations_matchable: true,
        flaser_max_range: 81.91,
        front_laser_offset: None,
        order: RecordOrder::Timestamp,
        role: DatasetRole::Tuning,
    },
    DatasetSpec {
        name: "fr-clinic",
        log_file: "fr-clinic_robotlaser.clf.gz",
        relations_file: Some("fr-clinic.relations"),
        relations_matchable: true,
        // ROBOTLASER1 carries its maximum_range (81.90); this is for FLASER lines only.
        flaser_max_range: 81.91,
        front_laser_offset: None,
        order: RecordOrder::Timestamp,
        role: DatasetRole::Evaluation,
    },
    DatasetSpec {
        name: "mit-killian",
        log_file: "mit-killian.synthetic-time.clf.gz",
        relations_file: Some("mit-killian.relations"),
        relations_matchable: false,
        // "No return" readings at about 51.06–51.1.
        flaser_max_range: 51.1,
        front_laser_offset: None,
        order: RecordOrder::Timestamp,
        role: DatasetRole::Qualitative,
    },
    DatasetSpec {
        name: "belgioioso",
        log_file: "belgioioso-corrected.log.gz",
        relations_file: None,
        relations_matchable: false,
        flaser_max_range: 81.91,
        front_laser_offset: None,
        // Timestamps are truncated to 6 digits: only the file order is left.
        order: RecordOrder::File,
        role: DatasetRole::CorrectedPoses,
    },
];

/// The preset of a dataset by name.
#[must_use]
pub fn spec(name: &str) -> Option<&'static DatasetSpec> {
    DATASETS.iter().find(|d| d.name == name)
}

/// `$SEGSLAM_DATA` as a path, or `None` when it is unset or empty.
#[must_use]
pub fn data_root() -> Option<PathBuf> {
    std::env::var_os(DATA_ENV).filter(|v| !v.is_empty()).map(PathBuf::from)
}

/// The dataset `name` under [`data_root`], for the tests and tools that need real data:
/// `Ok(None)` after printing why when `SEGSLAM_DATA` is unset (they skip), the dataset, or
/// the error of [`Dataset::open`] when it is set (missing or broken data fails them).
///
/// # Errors
/// As [`Dataset::open`].
pub fn open_if_configured(name: &str) -> Result<Option<Dataset>, IoError> {
    let Some(root) = data_root() else {
        println!("skipped: {DATA_ENV} is unset (the folder holding the dataset folders)");
        return Ok(None);
    };
    Dataset::open(root, name).map(Some)
}

/// A dataset read into memory.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The dataset's name (its folder's name).
    pub name: String,
    /// Its folder.
    pub dir: PathBuf,
    /// The preset it was read with, for a known dataset.
    pub spec: Option<&'static DatasetSpec>,
    /// The log.
    pub log: CarmenLog,
    /// The relations, if the folder has a relations file.
    pub relations: Option<Vec<Relation>>,
}

impl Dataset {
    /// Opens dataset `name` under `root` (`root/name/`).
    ///
    /// # Errors
    /// As [`Dataset::open_dir`].
    pub fn open(root: impl AsRef<Path>, name: &str) -> Result<Self, IoError> {
        Self::open_dir(root.as_ref().join(name))
    }

    /// Opens the dataset `name` under `$SEGSLAM_DATA`; `Ok(None)` when the variable is unset.
    ///
    /// # Errors
    /// As [`Dataset::open_dir`] (the variable is set but the data is missing or broken).
    pub fn from_env(name: &str) -> Result<Option<Self>, IoError> {
        data_root().map(|root| Self::open(root, name)).transpose()
    }

    /// Opens a dataset folder. A folder named after a known dataset ([`DATASETS`]) is read
    /// with its preset; any other folder must hold exactly one log (`*.clf`, `*.log`, plain
    /// or `.gz`) and at most one `*.relations` file, and is read with the default
    /// configuration.
    ///
    /// # Errors
    /// [`IoError::Dataset`] if the folder or its files are missing; the reading errors of
    /// [`CarmenLog::load`] and [`read_relations`].
    pub fn open_dir(dir: impl AsRef<Path>) -> Result<Self, IoError> {
        let dir = dir.as_ref().to_path_buf();
        let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        if !dir.is_dir() {
            return Err(IoError::Dataset {
                name,
                why: format!("{} is not a folder (is {DATA_ENV} right?)", dir.display()),
            });
        }
        if let Some(spec) = spec(&name) {
            let log_path = dir.join(spec.log_file);
            if !log_path.is_file() {
                return Err(IoError::Dataset {
                    name,
                    why: format!("log file {} is missing", log_path.display()),
                });
            }
            let log = CarmenLog::load(&log_path, spec.config())?;
            let relations = match spec.relations_file {
                Some(f) => {
                    let p = dir.join(f);
                    if !p.is_file() {
                        return Err(IoError::Dataset {
                            name,
                            why: format!("relations file {} is missing", p.display()),
                        });
                    }
                    Some(read_relations(p)?)
                }
                None => None,
            };
            return Ok(Self { name, dir, spec: Some(spec), log, relations });
        }
        let (logs, relations) = discover(&dir, &name)?;
        let [log_path] = logs.as_slice() else {
            return Err(IoError::Dataset {
                name,
                why: format!(
                    "expected exactly one log (*.clf, *.log, plain or .gz) in {}, found {}",
                    dir.display(),
                    logs.len()
                ),
            });
        };
        let log = CarmenLog::load(log_path, CarmenConfig::default())?;
        let relations = match relations.as_slice() {
            [] => None,
            [p] => Some(read_relations(p)?),
            many => {
                return Err(IoError::Dataset {
                    name,
                    why: format!("{} relations files in {}", many.len(), dir.display()),
                });
            }
        };
        Ok(Self { name, dir, spec: None, log, relations })
    }

    /// True when the relations can be matched to the log's scans.
    #[must_use]
    pub fn relations_matchable(&self) -> bool {
        self.relations.is_some() && self.spec.is_none_or(|s| s.relations_matchable)
    }
}

type Found = (Vec<PathBuf>, Vec<PathBuf>);

fn discover(dir: &Path, name: &str) -> Result<Found, IoError> {
    let entries = std::fs::read_dir(dir).map_err(|source| IoError::File {
        file: dir.to_path_buf(),
        action: "list",
        source,
    })?;
    let (mut logs, mut relations) = (Vec::new(), Vec::new());
    for e in entries {
        let e = e.map_err(|e| IoError::Dataset { name: name.into(), why: e.to_string() })?;
        let p = e.path();
        let f = e.file_name().to_string_lossy().into_owned();
        let base = f.strip_suffix(".gz").unwrap_or(&f);
        if base.ends_with(".clf") || base.ends_with(".log") {
            logs.push(p);
        } else if base.ends_with(".relations") {
            relations.push(p);
        }
    }
    logs.sort();
    relations.sort();
    Ok((logs, relations))
}
