//! The error type of the pipeline crate.

use segslam_association::AssociationError;
use segslam_estimators::EstimatorError;
use segslam_eval::EvalError;
use segslam_extraction::ExtractionError;
use segslam_io::IoError;
use segslam_sim::SimError;

/// Everything that can go wrong in a run. Each variant says where and why.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PipelineError {
    /// A configuration value outside its valid range.
    #[error("run config: {what} = {value} is invalid ({why})")]
    Config {
        /// Which parameter.
        what: &'static str,
        /// The offending value, printed.
        value: String,
        /// Why it is refused.
        why: &'static str,
    },
    /// A run configuration that does not parse (TOML), with the parser's message.
    #[error("run config: {0}")]
    ConfigParse(String),
    /// Bad input from a source: a non-finite odometry reading, a malformed message.
    #[error("source {source_name}: {why}")]
    Source {
        /// The source (dataset or file name).
        source_name: String,
        /// What is wrong, and where (message index, timestamp).
        why: String,
    },
    /// A step of the run failed.
    #[error("step {step} (scan at t = {timestamp} s): {error}")]
    Step {
        /// Index of the scan in the run (0-based).
        step: usize,
        /// The scan's timestamp (s).
        timestamp: f64,
        /// What failed.
        error: Box<PipelineError>,
    },
    /// A per-step hook (progress, recording) failed.
    #[error("hook `{hook}`: {why}")]
    Hook {
        /// The hook's name.
        hook: String,
        /// Its error, printed.
        why: String,
    },
    /// From the estimator.
    #[error(transparent)]
    Estimator(#[from] EstimatorError),
    /// From the extraction (only its configuration can fail).
    #[error(transparent)]
    Extraction(#[from] ExtractionError),
    /// From the associator.
    #[error(transparent)]
    Association(#[from] AssociationError),
    /// From io (reading logs, writing maps).
    #[error(transparent)]
    Io(#[from] IoError),
    /// From the simulator.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// From the evaluation (relations, ATE).
    #[error(transparent)]
    Eval(#[from] EvalError),
}

impl PipelineError {
    /// The error at the bottom of a [`PipelineError::Step`] chain (the error itself
    /// otherwise).
    #[must_use]
    pub fn root(&self) -> &PipelineError {
        match self {
            Self::Step { error, .. } => error.root(),
            other => other,
        }
    }
}

impl PipelineError {
    /// The kind of the error at the bottom of the chain ([`root`](Self::root)), in a few
    /// words: `estimator/<kind>` ([`EstimatorError::kind`]) for an estimator's error,
    /// otherwise the variant (`source`, `association`, `config`, ...). What
    /// [`StopReason::kind`](crate::StopReason::kind) holds and a batch of runs counts its
    /// errors by.
    #[must_use]
    pub fn kind(&self) -> String {
        match self.root() {
            Self::Estimator(e) => format!("estimator/{}", e.kind()),
            Self::Config { .. } => "config".into(),
            Self::ConfigParse(_) => "config-parse".into(),
            Self::Source { .. } => "source".into(),
            Self::Step { .. } => "step".into(),
            Self::Hook { .. } => "hook".into(),
            Self::Extraction(_) => "extraction".into(),
            Self::Association(_) => "association".into(),
            Self::Io(_) => "io".into(),
            Self::Sim(_) => "sim".into(),
            Self::Eval(_) => "eval".into(),
        }
    }
}
