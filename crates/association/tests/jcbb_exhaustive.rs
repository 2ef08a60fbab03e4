//! JCBB against references, on random correlated problems:
//!
//! - JCBB's hypothesis equals the exhaustive search's (same number of pairings, same joint
//!   distance to 1e-9) — proptest, 600 cases, up to 8 observations and 10 features of mixed
//!   dimensions with dense random covariances, both one-to-one settings and both orders;
//! - the joint distance JCBB maintains incrementally equals the one computed from scratch at
//!   every node it visits;
//! - how often the prefix rule of JCBB (the joint test at every node) hides a larger jointly
//!   compatible hypothesis (printed; JCBB never beats the unrestricted optimum).

use std::cell::RefCell;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed, TestCaseError, TestRunner};
use segslam_association::synthetic::{
    RandomLinearConfig, SegmentScenarioConfig, random_linear_model, segment_scenario,
};
use segslam_association::{
    Associator, Candidates, CompatibilityModel, Exhaustive, ExhaustiveConfig, Gate, Jcbb,
    JcbbConfig, NodeKind, ObservationOrder, Pairing, joint_distance,
};

const CASES: u32 = 600;

fn problem() -> impl Strategy<Value = (u64, RandomLinearConfig, bool, ObservationOrder)> {
    (
        any::<u64>(),
        1..=8usize,
        1..=10usize,
        1.0..2.5f64,
        0.3..0.8f64,
        0.0..0.4f64,
        any::<bool>(),
        prop_oneof![Just(ObservationOrder::FewestCandidates), Just(ObservationOrder::Given)],
    )
        .prop_map(|(seed, n, m, spread, sigma, spurious, one_to_one, order)| {
            let config = RandomLinearConfig {
                num_observations: n,
                num_features: m,
                spread,
                state_sigma: sigma,
                spurious_probability: spurious,
                ..RandomLinearConfig::small()
            };
            (seed, config, one_to_one, order)
        })
}

/// One case: JCBB against the exhaustive search. Returns (observations with two or more
/// candidates, exhaustive nodes, JCBB nodes).
fn compare(
    seed: u64,
    config: &RandomLinearConfig,
    one_to_one: bool,
    order: ObservationOrder,
) -> Result<(usize, u64, u64), TestCaseError> {
    let model = random_linear_model(seed, config).expect("valid problem");
    let jcbb_config = JcbbConfig { one_to_one, order, ..JcbbConfig::unbounded() };
    let jcbb = Jcbb::new(jcbb_config).expect("valid");
    let exhaustive =
        Exhaustive::new(ExhaustiveConfig { jcbb: jcbb_config, ..ExhaustiveConfig::paper() })
            .expect("valid");
    let got = jcbb.solve(&model).expect("contract kept");
    let want = exhaustive.associate(&model).expect("small problem");
    prop_assert!(!got.budget_exhausted);
    prop_assert_eq!(
        got.hypothesis.num_paired(),
        want.num_paired(),
        "pairings: jcbb {:?} exhaustive {:?}",
        got.hypothesis.pairings,
        want.pairings
    );
    prop_assert!(
        (got.hypothesis.joint_distance - want.joint_distance).abs() <= 1e-9,
        "joint distance: jcbb {} exhaustive {}",
        got.hypothesis.joint_distance,
        want.joint_distance
    );
    // The returned hypothesis is what it claims: jointly compatible, at that distance.
    let pairs: Vec<Pairing> = got.hypothesis.pairs().collect();
    let scratch = joint_distance(&model, &pairs).expect("valid").expect("positive definite");
    prop_assert!((scratch.distance - got.hypothesis.joint_distance).abs() <= 1e-9);
    prop_assert_eq!(scratch.dof, got.dof);
    if !pairs.is_empty() {
        prop_assert!(scratch.distance < jcbb.joint_threshold(scratch.dof).expect("dof > 0"));
    }
    if one_to_one {
        let mut features: Vec<usize> = pairs.iter().map(|p| p.feature).collect();
        features.sort_unstable();
        features.dedup();
        prop_assert_eq!(features.len(), pairs.len(), "a feature paired twice");
    }
    let candidates = Gate::new(jcbb_config.gating).expect("valid").candidates(&model);
    let candidates = candidates.expect("contract kept");
    let ambiguous = (0..model.num_observations()).filter(|&i| candidates.of(i).len() >= 2).count();
    Ok((ambiguous, want.nodes, got.hypothesis.nodes))
}

#[test]
fn jcbb_equals_exhaustive_search() {
    let config = Config {
        cases: CASES,
        rng_seed: RngSeed::Fixed(0x5e9_51a3),
        failure_persistence: None,
        ..Config::default()
    };
    let stats = RefCell::new((0u32, 0usize, 0u64, 0u64));
    let mut runner = TestRunner::new(config);
    let result = runner.run(&problem(), |(seed, config, one_to_one, order)| {
        let (ambiguous, exhaustive_nodes, jcbb_nodes) = compare(seed, &config, one_to_one, order)?;
        let mut s = stats.borrow_mut();
        s.0 += u32::from(ambiguous > 0);
        s.1 += ambiguous;
        s.2 += exhaustive_nodes;
        s.3 += jcbb_nodes;
        Ok(())
    });
    if let Err(e) = result {
        panic!("{e}");
    }
    let (cases, ambiguous, exhaustive_nodes, jcbb_nodes) = *stats.borrow();
    println!(
        "JCBB == exhaustive on {CASES} random problems; {cases} had an observation with two \
         or more candidates ({ambiguous} such observations); nodes: exhaustive \
         {exhaustive_nodes}, JCBB {jcbb_nodes}"
    );
    assert!(cases > CASES / 2, "most cases must be ambiguous");
}

/// Runs JCBB with an observer that recomputes every node's joint distance from scratch.
/// Returns (nodes checked, largest relative difference).
fn check_every_node(model: &dyn CompatibilityModel, config: JcbbConfig) -> (u64, f64) {
    let jcbb = Jcbb::new(config).expect("valid");
    let mut checked = 0u64;
    let mut worst = 0.0f64;
    let mut failures = Vec::new();
    let outcome = jcbb
        .solve_with_observer(model, &mut |node| {
            let mut pairs = node.parent.to_vec();
            pairs.extend(node.tested);
            let scratch = joint_distance(model, &pairs).expect("valid pairings");
            match (node.distance, scratch) {
                (Some(inc), Some(s)) => {
                    let rel = (inc - s.distance).abs() / (1.0 + s.distance);
                    worst = worst.max(rel);
                    if rel > 1e-9 || node.dof != s.dof {
                        failures.push(format!("{pairs:?}: incremental {inc} scratch {s:?}"));
                    }
                    if node.kind == NodeKind::Pairing
                        && node.accepted != (inc < jcbb.joint_threshold(s.dof).expect("dof"))
                    {
                        failures.push(format!("{pairs:?}: accepted {} at {inc}", node.accepted));
                    }
                }
                (None, None) => {}
                (a, b) => failures.push(format!("{pairs:?}: incremental {a:?} scratch {b:?}")),
            }
            checked += 1;
        })
        .expect("contract kept");
    assert!(failures.is_empty(), "{} nodes disagree, first: {}", failures.len(), failures[0]);
    assert_eq!(checked, outcome.hypothesis.nodes, "every node explored was observed");
    (checked, worst)
}

#[test]
fn incremental_joint_distance_equals_scratch_at_every_node() {
    let (mut nodes, mut worst) = (0u64, 0.0f64);
    for seed in 0..300u64 {
        let config = RandomLinearConfig { spread: 1.5, ..RandomLinearConfig::small() };
        let model = random_linear_model(seed, &config).expect("valid");
        for one_to_one in [true, false] {
            let (n, w) =
                check_every_node(&model, JcbbConfig { one_to_one, ..JcbbConfig::unbounded() });
            nodes += n;
            worst = worst.max(w);
        }
    }
    let linear_nodes = nodes;
    // Simulated scans, half of them with a robot lost enough for the search to branch.
    let lost = SegmentScenarioConfig {
        robot_sigma_xy: 0.6,
        robot_sigma_theta: 0.15,
        ..SegmentScenarioConfig::indoor(15, 200)
    };
    for seed in 0..6u64 {
        for config in [SegmentScenarioConfig::indoor(20, 200), lost] {
            let scenario = segment_scenario(seed, &config).expect("valid");
            let (n, w) = check_every_node(&scenario.model, JcbbConfig::paper());
            nodes += n;
            worst = worst.max(w);
        }
    }
    println!(
        "incremental vs scratch: {nodes} nodes checked ({linear_nodes} on random linear \
         problems, {} on segment scans), largest relative difference {worst:.1e}",
        nodes - linear_nodes
    );
    assert!(linear_nodes > 10_000, "the problems must exercise the search");
}

/// The unrestricted optimum: every one-to-one hypothesis over the candidates, tested jointly
/// only as a whole (no prefix rule). Exponential; small problems only.
fn unrestricted(
    model: &dyn CompatibilityModel,
    candidates: &Candidates,
    order: &[usize],
    jcbb: &Jcbb,
    current: &mut Vec<Pairing>,
    best: &mut (usize, f64),
) {
    let Some((&o, rest)) = order.split_first() else {
        let (k, d) = if current.is_empty() {
            (0, 0.0)
        } else {
            match joint_distance(model, current).expect("valid") {
                Some(j) if j.distance < jcbb.joint_threshold(j.dof).expect("dof") => {
                    (current.len(), j.distance)
                }
                _ => return,
            }
        };
        if k > best.0 || (k == best.0 && d < best.1) {
            *best = (k, d);
        }
        return;
    };
    for c in candidates.of(o) {
        if current.iter().any(|p| p.feature == c.feature) {
            continue;
        }
        current.push(Pairing { observation: o, feature: c.feature });
        unrestricted(model, candidates, rest, jcbb, current, best);
        current.pop();
    }
    unrestricted(model, candidates, rest, jcbb, current, best);
}

#[test]
fn the_prefix_rule_rarely_hides_a_larger_hypothesis() {
    let config = JcbbConfig::unbounded();
    let jcbb = Jcbb::new(config).expect("valid");
    let gate = Gate::new(config.gating).expect("valid");
    let problem = RandomLinearConfig { num_observations: 6, ..RandomLinearConfig::small() };
    let (mut cases, mut more, mut closer) = (0, 0, 0);
    for seed in 0..300u64 {
        let model = random_linear_model(seed, &problem).expect("valid");
        let candidates = gate.candidates(&model).expect("valid");
        let got = jcbb.solve_candidates(&model, &candidates, &mut |_| {}).expect("valid");
        let mut best = (0, f64::INFINITY);
        unrestricted(&model, &candidates, &got.order, &jcbb, &mut Vec::new(), &mut best);
        let k = got.hypothesis.num_paired();
        assert!(best.0 >= k, "JCBB's hypothesis is jointly compatible, so never larger");
        if best.0 > k {
            more += 1;
        } else if best.1 < got.hypothesis.joint_distance - 1e-9 {
            closer += 1;
        }
        cases += 1;
    }
    println!(
        "prefix rule: in {cases} random problems (6 observations, 10 features), the \
         unrestricted optimum has more pairings than JCBB in {more} and the same number at a \
         lower distance in {closer}"
    );
    assert!(more + closer < cases / 10, "the prefix rule must stay a rare effect");
}
