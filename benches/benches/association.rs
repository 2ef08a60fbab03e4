//! Benchmarks of data association on simulated indoor segment maps
//! (`segslam_association::synthetic::segment_scenario`, 3 m grid world with doorways and
//! clutter, correlated map covariance, one tenth of the observations spurious):
//!
//! - `association/jcbb/<observations>x<features>`: one JCBB association of a scan, gating
//!   included (`Jcbb::solve` with `JcbbConfig::paper()`), averaged round-robin over 16 scans
//!   (seeds 0..16);
//! - `association/nn/20x200` and `association/gating/20x200`: nearest neighbour and the
//!   individual gate alone, on the same scans, for comparison;
//! - `association/jcbb-budget/20x200`: the first scan (by seed) under a large robot
//!   uncertainty (1 m, 0.3 rad) where the search runs into the paper preset's node budget:
//!   the cost of the fallback's worst case.

use std::hint::black_box;

use criterion::criterion_main;
use segslam_association::synthetic::{SegmentScenarioConfig, segment_scenario};
use segslam_association::{Gate, GatingConfig, Jcbb, JcbbConfig, NearestNeighbour, NnConfig};

const SCANS: u64 = 16;

fn scans(config: &SegmentScenarioConfig) -> Vec<segslam_association::synthetic::SegmentEkfModel> {
    (0..SCANS).map(|seed| segment_scenario(seed, config).expect("valid scenario").model).collect()
}

fn benches() {
    let mut c = segslam_benches::criterion();
    let jcbb = Jcbb::new(JcbbConfig::paper()).expect("valid");
    for (n, m) in [(10, 50), (20, 200), (30, 1000)] {
        let models = scans(&SegmentScenarioConfig::indoor(n, m));
        let mut k = 0;
        c.bench_function(&format!("association/jcbb/{n}x{m}"), |b| {
            b.iter(|| {
                k = (k + 1) % models.len();
                black_box(jcbb.solve(black_box(&models[k])).expect("valid"))
            });
        });
        let mean_nodes: f64 = models
            .iter()
            .map(|model| jcbb.solve(model).expect("valid").hypothesis.nodes as f64)
            .sum::<f64>()
            / models.len() as f64;
        println!("association/jcbb/{n}x{m}: {mean_nodes:.1} nodes per scan on average");
    }
    let models = scans(&SegmentScenarioConfig::indoor(20, 200));
    let nn = NearestNeighbour::new(NnConfig::paper()).expect("valid");
    let gate = Gate::new(GatingConfig::paper()).expect("valid");
    let mut k = 0;
    c.bench_function("association/nn/20x200", |b| {
        b.iter(|| {
            k = (k + 1) % models.len();
            black_box(nn.solve(black_box(&models[k])).expect("valid"))
        });
    });
    c.bench_function("association/gating/20x200", |b| {
        b.iter(|| {
            k = (k + 1) % models.len();
            black_box(gate.candidates(black_box(&models[k])).expect("valid"))
        });
    });
    let lost = SegmentScenarioConfig {
        robot_sigma_xy: 1.0,
        robot_sigma_theta: 0.3,
        ..SegmentScenarioConfig::indoor(20, 200)
    };
    // The first simulated scan (by seed) that runs into the budget.
    let (seed, model, outcome) = (0..64u64)
        .map(|seed| {
            let model = segment_scenario(seed, &lost).expect("valid").model;
            let outcome = jcbb.solve(&model).expect("valid");
            (seed, model, outcome)
        })
        .find(|(_, _, o)| o.budget_exhausted)
        .expect("a lost robot exhausts the budget");
    println!(
        "association/jcbb-budget/20x200: seed {seed}, {} nodes, budget exhausted: {}",
        outcome.hypothesis.nodes, outcome.budget_exhausted
    );
    c.bench_function("association/jcbb-budget/20x200", |b| {
        b.iter(|| black_box(jcbb.solve(black_box(&model)).expect("valid")));
    });
    c.final_summary();
}

criterion_main!(benches);
