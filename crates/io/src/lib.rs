//! # segslam-io
//!
//! Real data in, results out.
//!
//! **Not built yet** (issue "io: CARMEN logs, the Kummerle relations benchmark, MCAP in and
//! out"). What will land here: streaming CARMEN readers (`ODOM`, `FLASER`, `RLASER`,
//! `ROBOTLASER1`, plain or gzip), the relations files of Kummerle et al. 2009, MCAP input and
//! Foxglove-ready MCAP output, TUM trajectories, and map export (JSON, SVG). Every error names
//! the file, the line, the field and what was expected.
