//! Behaviour of the associators on small hand-made models: tie breaking, degrees of freedom,
//! the node budget and its fallback, non-positive-definite joint covariances, broken models,
//! configuration errors, nearest neighbour's one-to-one resolution.

use nalgebra::{Matrix3, Vector3};
use segslam_association::{
    AssociationError, Associator, CompatibilityModel, Exhaustive, ExhaustiveConfig, GatingConfig,
    Hypothesis, Innovation, Jcbb, JcbbConfig, NearestNeighbour, NnConfig, NodeKind, Pairing,
    joint_distance,
};
use segslam_geometry::chi2_quantile;

/// Innovations from a table: `h[i][j]` (`None`: cannot pair), dimension `dims[j]` (every row
/// of a vector innovation gets the same value), unit variances, and a correlation `rho`
/// between any two rows of different pairings (`C = (1 − ρ) I + ρ 11ᵀ`, positive definite
/// for `0 ≤ ρ < 1`, indefinite for `ρ > 1`).
struct Table {
    h: Vec<Vec<Option<f64>>>,
    dims: Vec<usize>,
    rho: f64,
    broken: Option<Innovation>,
}

impl Table {
    fn new(h: Vec<Vec<Option<f64>>>, rho: f64) -> Self {
        let m = h.first().map_or(0, Vec::len);
        Self { h, dims: vec![1; m], rho, broken: None }
    }
}

impl CompatibilityModel for Table {
    fn num_observations(&self) -> usize {
        self.h.len()
    }
    fn num_features(&self) -> usize {
        self.dims.len()
    }
    fn innovation(&self, i: usize, j: usize) -> Option<Innovation> {
        if let Some(b) = self.broken {
            return Some(b);
        }
        let v = self.h[i][j]?;
        let d = self.dims[j];
        let mut h = Vector3::zeros();
        let mut s = Matrix3::zeros();
        for r in 0..d {
            h[r] = v;
            s[(r, r)] = 1.0;
        }
        Some(Innovation { dim: d, h, s })
    }
    fn cross_covariance(&self, a: Pairing, b: Pairing) -> Matrix3<f64> {
        let (da, db) = (self.dims[a.feature], self.dims[b.feature]);
        Matrix3::from_fn(|r, c| if r < da && c < db { self.rho } else { 0.0 })
    }
}

fn jcbb(config: JcbbConfig) -> Jcbb {
    Jcbb::new(config).expect("valid config")
}

#[test]
fn most_pairings_first_then_lowest_joint_distance() {
    // Two observations, two features; both assignments are jointly compatible.
    let close = Table::new(vec![vec![Some(0.1), Some(1.2)], vec![Some(1.2), Some(0.2)]], 0.5);
    let out = jcbb(JcbbConfig::paper()).solve(&close).expect("valid");
    assert_eq!(out.hypothesis.pairings, vec![Some(0), Some(1)]);
    let direct = joint_distance(&close, &out.hypothesis.pairs().collect::<Vec<_>>())
        .expect("valid")
        .expect("pd");
    assert!((out.hypothesis.joint_distance - direct.distance).abs() < 1e-12);
    // More pairings beat a lower distance: observation 1 fits only feature 0, so observation
    // 0 must take its far feature 1 for both to pair.
    let forced = Table::new(vec![vec![Some(0.1), Some(1.2)], vec![Some(0.2), None]], 0.0);
    let out = jcbb(JcbbConfig::paper()).solve(&forced).expect("valid");
    assert_eq!(out.hypothesis.pairings, vec![Some(1), Some(0)]);
    assert!((out.hypothesis.joint_distance - (1.44 + 0.04)).abs() < 1e-12);
}

#[test]
fn the_joint_test_uses_the_sum_of_the_dimensions() {
    // Features of dimensions 1, 2, 3: every node's dof must be the sum of its pairings' dims
    // and its threshold chi2(dof, 0.95).
    let mut t = Table::new(vec![vec![Some(0.5), Some(0.4), Some(0.3)]; 3], 0.2);
    t.dims = vec![1, 2, 3];
    let mut seen = 0;
    let j = jcbb(JcbbConfig::unbounded());
    let out = j
        .solve_with_observer(&t, &mut |node| {
            let mut dims: usize = node.parent.iter().map(|p| t.dims[p.feature]).sum();
            if let Some(p) = node.tested {
                dims += t.dims[p.feature];
            }
            assert_eq!(node.dof, dims);
            if node.kind == NodeKind::Pairing {
                #[allow(clippy::cast_precision_loss, reason = "small")]
                let want = chi2_quantile(dims as f64, 0.95).expect("valid");
                assert!((node.threshold - want).abs() < 1e-9, "dof {dims}");
            }
            seen += 1;
        })
        .expect("valid");
    assert_eq!(out.hypothesis.num_paired(), 3);
    assert_eq!(out.dof, 6);
    assert!(seen > 3);
    // A case the fixed "dim · k" rule gets wrong: a 1-d and a 3-d pairing with D² = 3.61 + 4.32 = 7.93 pass
    // chi2(4) = 9.49 but would fail chi2(2) = 5.99.
    let mut mixed = Table::new(vec![vec![Some(1.9), None], vec![None, Some(1.2)]], 0.0);
    mixed.dims = vec![1, 3];
    let out = jcbb(JcbbConfig::paper()).solve(&mixed).expect("valid");
    assert_eq!(out.hypothesis.num_paired(), 2);
    assert!((out.hypothesis.joint_distance - (1.9f64.powi(2) + 3.0 * 1.44)).abs() < 1e-9);
    assert_eq!(out.dof, 4);
}

#[test]
fn joint_test_rejects_individually_compatible_but_inconsistent_pairings() {
    // Strong correlation (rho = 0.95): two innovations of opposite sign cannot both be right.
    let t = Table::new(vec![vec![Some(1.5), None], vec![None, Some(-1.5)]], 0.95);
    let out = jcbb(JcbbConfig::paper()).solve(&t).expect("valid");
    assert_eq!(out.hypothesis.num_paired(), 1, "{:?}", out.hypothesis);
    let nn = NearestNeighbour::new(NnConfig::paper()).expect("valid").solve(&t).expect("valid");
    assert_eq!(nn.hypothesis.num_paired(), 2, "nearest neighbour pairs both");
    assert_eq!(nn.jointly_compatible, Some(false));
    assert!(nn.hypothesis.joint_distance > chi2_quantile(2.0, 0.95).expect("valid"));
}

/// `n` observations each individually compatible with all `m` features, weakly correlated:
/// the search is exponential without its budget.
fn ambiguous(n: usize, m: usize) -> Table {
    #[allow(clippy::cast_precision_loss, reason = "small")]
    let h = (0..n)
        .map(|i| (0..m).map(|j| Some(0.3 + 0.01 * ((i * 7 + j * 3) % 11) as f64)).collect())
        .collect();
    Table::new(h, 0.1)
}

#[test]
fn the_node_budget_stops_the_search_with_a_deterministic_fallback() {
    let t = ambiguous(8, 8);
    let full = jcbb(JcbbConfig::unbounded()).solve(&t).expect("valid");
    println!("ambiguous 8x8: {} nodes for the optimum", full.hypothesis.nodes);
    assert!(!full.budget_exhausted);
    let budget = 200;
    let capped = JcbbConfig { node_budget: budget, ..JcbbConfig::paper() };
    let a = jcbb(capped).solve(&t).expect("valid");
    let b = jcbb(capped).solve(&t).expect("valid");
    assert!(a.budget_exhausted);
    assert_eq!(a, b, "the fallback is deterministic");
    assert!(a.hypothesis.nodes <= budget, "{} nodes", a.hypothesis.nodes);
    assert!(full.hypothesis.nodes > 10 * budget, "the full search is much larger");
    // The fallback is a real hypothesis: jointly compatible, at its reported distance, and no
    // smaller than the first descent's.
    let pairs: Vec<Pairing> = a.hypothesis.pairs().collect();
    let d = joint_distance(&t, &pairs).expect("valid").expect("pd");
    assert!((d.distance - a.hypothesis.joint_distance).abs() < 1e-9);
    assert!(d.distance < chi2_quantile(d.dof as f64, 0.95).expect("valid"));
    let first = jcbb(JcbbConfig { node_budget: 1, ..JcbbConfig::paper() }).solve(&t).expect("ok");
    assert!(first.budget_exhausted);
    assert!(a.hypothesis.num_paired() >= first.hypothesis.num_paired());
    assert!(full.hypothesis.num_paired() >= a.hypothesis.num_paired());
    // Budget 1: the first descent only, which pairs greedily (closest first, joint test on).
    assert_eq!(first.hypothesis.nodes, first.order.len() as u64);
    assert_eq!(first.hypothesis.num_paired(), 8, "{:?}", first.hypothesis.pairings);
}

#[test]
fn a_non_positive_definite_joint_covariance_is_incompatible_not_a_panic() {
    // rho = 1.5: every pair of pairings has an indefinite joint covariance.
    let t = Table::new(vec![vec![Some(0.1), Some(0.2)], vec![Some(0.2), Some(0.1)]], 1.5);
    let out = jcbb(JcbbConfig::paper()).solve(&t).expect("no error, no panic");
    assert_eq!(out.hypothesis.num_paired(), 1);
    assert!(out.not_positive_definite > 0);
    let ex = Exhaustive::new(ExhaustiveConfig::paper()).expect("ok").associate(&t).expect("ok");
    assert_eq!(ex.num_paired(), 1);
    assert!((ex.joint_distance - out.hypothesis.joint_distance).abs() < 1e-12);
    let nn = NearestNeighbour::new(NnConfig::paper()).expect("ok").solve(&t).expect("ok");
    assert_eq!(nn.jointly_compatible, None);
    assert!(nn.hypothesis.joint_distance.abs() < f64::EPSILON);
    // An individual covariance that is not positive definite: counted, never paired.
    let mut zero = Table::new(vec![vec![Some(0.0)]], 0.0);
    zero.broken = Some(Innovation { dim: 1, h: Vector3::zeros(), s: Matrix3::zeros() });
    let out = jcbb(JcbbConfig::paper()).solve(&zero).expect("ok");
    assert_eq!(out.hypothesis.num_paired(), 0);
    assert_eq!(out.gating.not_positive_definite, 1);
}

#[test]
fn a_model_that_breaks_the_contract_is_an_error_naming_the_pair() {
    let mut t = Table::new(vec![vec![Some(0.1)]], 0.0);
    t.broken =
        Some(Innovation { dim: 2, h: Vector3::new(f64::NAN, 0.0, 0.0), s: Matrix3::identity() });
    for assoc in [
        Box::new(jcbb(JcbbConfig::paper())) as Box<dyn Associator>,
        Box::new(NearestNeighbour::new(NnConfig::paper()).expect("ok")),
        Box::new(Exhaustive::new(ExhaustiveConfig::paper()).expect("ok")),
    ] {
        let e = assoc.associate(&t);
        assert!(
            matches!(&e, Err(AssociationError::Model(m)) if m.contains("observation 0 with feature 0")),
            "{}: {e:?}",
            assoc.name()
        );
    }
    t.broken = Some(Innovation { dim: 4, h: Vector3::zeros(), s: Matrix3::identity() });
    assert!(matches!(jcbb(JcbbConfig::paper()).solve(&t), Err(AssociationError::Model(_))));
}

#[test]
fn configurations_are_validated() {
    let bad_joint = JcbbConfig { joint_confidence: 1.0, ..JcbbConfig::paper() };
    assert!(matches!(
        Jcbb::new(bad_joint),
        Err(AssociationError::Config { what: "joint_confidence", .. })
    ));
    let bad_budget = JcbbConfig { node_budget: 0, ..JcbbConfig::paper() };
    assert!(matches!(
        Jcbb::new(bad_budget),
        Err(AssociationError::Config { what: "node_budget", .. })
    ));
    let bad_gate = GatingConfig { confidence: f64::NAN, geometric: true };
    assert!(matches!(
        Jcbb::new(JcbbConfig { gating: bad_gate, ..JcbbConfig::paper() }),
        Err(AssociationError::Config { what: "gating.confidence", .. })
    ));
    assert!(NearestNeighbour::new(NnConfig { gating: bad_gate, one_to_one: false }).is_err());
    assert!(matches!(
        Exhaustive::new(ExhaustiveConfig { max_nodes: 0, ..ExhaustiveConfig::paper() }),
        Err(AssociationError::Config { what: "max_nodes", .. })
    ));
    // Serde: missing fields take the paper's values, unknown fields are refused.
    let c: JcbbConfig = serde_json::from_str(r#"{"node_budget": 500}"#).expect("valid");
    assert_eq!(c, JcbbConfig { node_budget: 500, ..JcbbConfig::paper() });
    assert!(serde_json::from_str::<JcbbConfig>(r#"{"budget": 500}"#).is_err());
    let round: JcbbConfig =
        serde_json::from_str(&serde_json::to_string(&JcbbConfig::paper()).expect("ser"))
            .expect("de");
    assert_eq!(round, JcbbConfig::paper());
}

#[test]
fn the_exhaustive_search_refuses_to_run_past_its_limit() {
    let t = ambiguous(10, 10);
    let small = Exhaustive::new(ExhaustiveConfig { max_nodes: 1000, ..ExhaustiveConfig::paper() })
        .expect("ok");
    assert_eq!(
        small.associate(&t),
        Err(AssociationError::TooLarge { what: "exhaustive association search", limit: 1000 })
    );
}

#[test]
fn empty_scans_and_empty_maps() {
    for (n, m) in [(0, 0), (0, 3), (3, 0)] {
        let t = Table::new(vec![vec![Some(0.0); m]; n], 0.0);
        let mut t = t;
        t.dims = vec![1; m];
        let out = jcbb(JcbbConfig::paper()).solve(&t).expect("ok");
        assert_eq!(out.hypothesis, Hypothesis::empty(n));
        assert!(!out.budget_exhausted);
        let nn = NearestNeighbour::new(NnConfig::paper()).expect("ok").associate(&t).expect("ok");
        assert_eq!(nn.pairings, vec![None; n]);
    }
}

#[test]
fn nearest_neighbour_one_to_one_resolves_conflicts_greedily() {
    // Both observations are closest to feature 0; observation 1 is closer to it.
    let t = Table::new(vec![vec![Some(0.5), Some(1.0)], vec![Some(0.2), Some(1.5)]], 0.0);
    let free = NearestNeighbour::new(NnConfig::paper()).expect("ok").solve(&t).expect("ok");
    assert_eq!(free.hypothesis.pairings, vec![Some(0), Some(0)]);
    let one = NearestNeighbour::new(NnConfig::one_to_one()).expect("ok").solve(&t).expect("ok");
    assert_eq!(one.hypothesis.pairings, vec![Some(1), Some(0)]);
    assert_eq!(one.jointly_compatible, Some(true));
    assert_eq!(one.hypothesis.nodes, 4, "pairs gated");
    // Without one-to-one JCBB may pair two observations with one feature too.
    let shared =
        jcbb(JcbbConfig { one_to_one: false, ..JcbbConfig::paper() }).solve(&t).expect("ok");
    assert_eq!(shared.hypothesis.pairings, vec![Some(0), Some(0)]);
    let unique = jcbb(JcbbConfig::paper()).solve(&t).expect("ok");
    assert_eq!(unique.hypothesis.num_paired(), 2);
    assert_ne!(unique.hypothesis.pairings[0], unique.hypothesis.pairings[1]);
}

#[test]
fn candidates_from_another_model_are_refused() {
    let gate = segslam_association::Gate::new(GatingConfig::paper()).expect("ok");
    let big = Table::new(vec![vec![Some(0.1), Some(0.2), Some(0.3)]; 2], 0.0);
    let small = Table::new(vec![vec![Some(0.1)]; 2], 0.0);
    let fewer = Table::new(vec![vec![Some(0.1), Some(0.2), Some(0.3)]], 0.0);
    let candidates = gate.candidates(&big).expect("ok");
    let j = jcbb(JcbbConfig::paper());
    for model in [&small, &fewer] {
        assert!(matches!(
            j.solve_candidates(model, &candidates, &mut |_| {}),
            Err(AssociationError::Input(_))
        ));
        let nn = NearestNeighbour::new(NnConfig::paper()).expect("ok");
        assert!(matches!(nn.solve_candidates(model, &candidates), Err(AssociationError::Input(_))));
        let ex = Exhaustive::new(ExhaustiveConfig::paper()).expect("ok");
        assert!(matches!(ex.solve_candidates(model, &candidates), Err(AssociationError::Input(_))));
    }
    assert!(j.solve_candidates(&big, &candidates, &mut |_| {}).is_ok());
}
