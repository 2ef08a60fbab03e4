//! Loop closures: where a run returns to places it has seen before, and whether the
//! estimate closed the loop there.
//!
//! A **revisit** is found on the reference trajectory alone (ground truth, corrected poses):
//! the robot is within [`RevisitConfig::radius`] of a position it passed at least
//! [`RevisitConfig::min_gap`] metres of path earlier. Consecutive revisiting steps form one
//! episode (a gap of less than [`RevisitConfig::merge`] metres of path does not end it); an
//! episode's **window** runs from its first step over [`RevisitConfig::window`] metres of path
//! (or to the episode's end, if sooner).
//!
//! Whether a loop closed is then judged at the end of the window by the **closure error**:
//! the estimated relative pose between the old step and the window's end against the
//! reference's, `(x̂_i ⊖ x̂_j) ⊖ (x_i ⊖ x_j)`. A closed loop makes the estimate locally
//! consistent with what was mapped the first time round, so this error is at the level of the
//! local accuracy; a loop that is not closed (a doubled map) carries the whole drift of the
//! loop in it. The caller adds what it knows of the data association (pairings with old
//! features, wrong pairings) for a verdict.

use segslam_geometry::Pose2;

use crate::EvalError;
use serde::{Deserialize, Serialize};

/// How revisits are found.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RevisitConfig {
    /// Distance (m) to an old position that counts as being back.
    pub radius: f64,
    /// Path (m) that must separate the old position from the current one.
    pub min_gap: f64,
    /// Path (m) without revisiting that ends an episode.
    pub merge: f64,
    /// Path (m) over which an episode's closure is judged.
    pub window: f64,
}

impl Default for RevisitConfig {
    /// Indoor corridors: back within 1.5 m of a place passed 30 m of path earlier; episodes
    /// end after 10 m without revisiting; judged over 15 m.
    fn default() -> Self {
        Self { radius: 1.5, min_gap: 30.0, merge: 10.0, window: 15.0 }
    }
}

impl RevisitConfig {
    /// Checks that every value is finite and positive.
    ///
    /// # Errors
    /// [`EvalError::Config`] naming the field.
    pub fn validate(&self) -> Result<(), EvalError> {
        for (what, value) in [
            ("radius", self.radius),
            ("min_gap", self.min_gap),
            ("merge", self.merge),
            ("window", self.window),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(EvalError::Config { what, value, expected: "finite and > 0" });
            }
        }
        Ok(())
    }
}

/// One return to a place seen before.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Revisit {
    /// First revisiting step.
    pub start: usize,
    /// Last step of the window.
    pub end: usize,
    /// The old step nearest to `end` (at least `min_gap` of path before it).
    pub old: usize,
    /// Path length (m) at `start`.
    pub path_at_start: f64,
    /// Path length (m) at `old`.
    pub path_at_old: f64,
    /// Distance (m) between the reference positions at `old` and `end`.
    pub distance: f64,
}

/// Cumulative path length (m) of a trajectory, one value per pose.
#[must_use]
pub fn path_lengths(poses: &[Pose2]) -> Vec<f64> {
    let mut s = Vec::with_capacity(poses.len());
    let mut total = 0.0;
    for (k, p) in poses.iter().enumerate() {
        if k > 0 {
            total += (p.translation() - poses[k - 1].translation()).norm();
        }
        s.push(total);
    }
    s
}

fn check_finite(poses: &[Pose2], what: &'static str) -> Result<(), EvalError> {
    match poses.iter().position(|p| !(p.x.is_finite() && p.y.is_finite() && p.theta.is_finite())) {
        Some(index) => Err(EvalError::NonFinitePose { what, index }),
        None => Ok(()),
    }
}

/// The nearest step at least `min_gap` of path before `j`, and its distance.
fn nearest_old(poses: &[Pose2], s: &[f64], j: usize, min_gap: f64) -> Option<(usize, f64)> {
    let here = poses[j].translation();
    (0..j)
        .take_while(|&i| s[j] - s[i] >= min_gap)
        .map(|i| (i, (poses[i].translation() - here).norm()))
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// The revisits of a reference trajectory, in order.
///
/// # Errors
/// [`EvalError::Config`] for a bad configuration; [`EvalError::NonFinitePose`] for a
/// non-finite pose.
pub fn find_revisits(
    reference: &[Pose2],
    config: &RevisitConfig,
) -> Result<Vec<Revisit>, EvalError> {
    config.validate()?;
    check_finite(reference, "reference")?;
    let s = path_lengths(reference);
    let back: Vec<bool> = (0..reference.len())
        .map(|j| {
            nearest_old(reference, &s, j, config.min_gap).is_some_and(|(_, d)| d <= config.radius)
        })
        .collect();
    let mut revisits = Vec::new();
    let mut j = 0;
    while j < reference.len() {
        if !back[j] {
            j += 1;
            continue;
        }
        let start = j;
        // The episode: revisiting steps with gaps of less than `merge` metres of path.
        let mut last = j;
        let mut k = j + 1;
        while k < reference.len() && s[k] - s[last] < config.merge {
            if back[k] {
                last = k;
            }
            k += 1;
        }
        let mut end = start;
        while end < last && s[end + 1] - s[start] <= config.window {
            end += 1;
        }
        // Judge at the last revisiting step of the window.
        while end > start && !back[end] {
            end -= 1;
        }
        if let Some((old, distance)) = nearest_old(reference, &s, end, config.min_gap) {
            revisits.push(Revisit {
                start,
                end,
                old,
                path_at_start: s[start],
                path_at_old: s[old],
                distance,
            });
        }
        j = k;
    }
    Ok(revisits)
}

/// The closure error `(|t| m, |θ| rad)` of `(x̂_old ⊖ x̂_end) ⊖ (x_old ⊖ x_end)`.
///
/// # Errors
/// [`EvalError::Shape`] if the trajectories differ in length or an index is out of
/// range; [`EvalError::NonFinitePose`] for a non-finite pose involved.
pub fn closure_error(
    estimate: &[Pose2],
    reference: &[Pose2],
    revisit: &Revisit,
) -> Result<(f64, f64), EvalError> {
    if estimate.len() != reference.len() {
        return Err(EvalError::Shape(format!(
            "estimate has {} poses, reference {}",
            estimate.len(),
            reference.len()
        )));
    }
    if revisit.old >= revisit.end || revisit.end >= estimate.len() {
        return Err(EvalError::Shape(format!(
            "revisit steps old {} end {} do not fit {} poses",
            revisit.old,
            revisit.end,
            estimate.len()
        )));
    }
    let pick = |t: &[Pose2]| [t[revisit.old], t[revisit.end]];
    check_finite(&pick(estimate), "estimate")?;
    check_finite(&pick(reference), "reference")?;
    let est = estimate[revisit.old].between(&estimate[revisit.end]);
    let truth = reference[revisit.old].between(&reference[revisit.end]);
    let e = truth.between(&est);
    Ok((e.translation().norm(), e.theta.abs()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A square of side `a` driven `laps` times, counter-clockwise, in steps of `step` m.
    fn square(a: f64, laps: f64, step: f64) -> Vec<Pose2> {
        let perimeter = 4.0 * a;
        let n = (laps * perimeter / step).round() as usize;
        (0..=n)
            .map(|k| {
                let d = (k as f64 * step) % perimeter;
                let side = (d / a).floor();
                let u = d - side * a;
                match side as usize {
                    0 => Pose2::new(u, 0.0, 0.0),
                    1 => Pose2::new(a, u, std::f64::consts::FRAC_PI_2),
                    2 => Pose2::new(a - u, a, std::f64::consts::PI),
                    _ => Pose2::new(0.0, a - u, -std::f64::consts::FRAC_PI_2),
                }
            })
            .collect()
    }

    #[test]
    fn one_lap_and_a_bit_is_one_revisit_at_the_start() {
        let t = square(20.0, 1.25, 0.1);
        let r = find_revisits(&t, &RevisitConfig::default()).expect("finds");
        assert_eq!(r.len(), 1, "{r:?}");
        let r = r[0];
        // Back within 1.5 m of the start: 78.5 m of path.
        assert!((r.path_at_start - 78.5).abs() < 0.2, "{r:?}");
        assert!(r.distance < 0.05, "{r:?}");
        assert!(r.path_at_old < 20.0, "{r:?}");
        // A perfect estimate closes with zero error.
        let (et, er) = closure_error(&t, &t, &r).expect("fits");
        assert!(et < 1e-12 && er < 1e-12);
    }

    #[test]
    fn no_return_no_revisit() {
        let t: Vec<Pose2> = (0..1000).map(|k| Pose2::new(0.1 * k as f64, 0.0, 0.0)).collect();
        assert!(find_revisits(&t, &RevisitConfig::default()).expect("finds").is_empty());
    }

    #[test]
    fn a_drifting_estimate_shows_its_drift_at_the_closure() {
        let t = square(20.0, 1.25, 0.1);
        // The estimate turns 1 % too much (heading drift), as an open loop would.
        let mut est = vec![t[0]];
        for k in 1..t.len() {
            let u = t[k - 1].between(&t[k]);
            let u = Pose2::new(u.x, u.y, u.theta * 1.01);
            est.push(est[k - 1].compose(&u));
        }
        let r = find_revisits(&t, &RevisitConfig::default()).expect("finds")[0];
        let (et, er) = closure_error(&est, &t, &r).expect("fits");
        // About 1 % of 2π of heading, and metres of position.
        assert!((er - 0.01 * std::f64::consts::TAU).abs() < 0.01, "{er}");
        assert!(et > 0.5, "{et}");
    }

    #[test]
    fn bad_input_is_an_error() {
        let mut t = square(20.0, 1.25, 0.1);
        let bad = RevisitConfig { radius: f64::NAN, ..RevisitConfig::default() };
        assert!(matches!(find_revisits(&t, &bad), Err(EvalError::Config { what: "radius", .. })));
        let r = find_revisits(&t, &RevisitConfig::default()).expect("finds")[0];
        assert!(matches!(closure_error(&t[..10], &t, &r), Err(EvalError::Shape(_))));
        t[5].y = f64::INFINITY;
        assert!(matches!(
            find_revisits(&t, &RevisitConfig::default()),
            Err(EvalError::NonFinitePose { index: 5, .. })
        ));
    }
}
