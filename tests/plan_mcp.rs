//! With corner cutting allowed, the engine's cost-to-go field equals scikit-image's
//! `MCP_Geometric(costs, fully_connected=True).find_costs` (fixtures made by
//! `tests/fixtures/gen_mcp.py`) to the planner's rounding ([`Planner::rounding`]: its costs
//! are integer units, each step within one unit of the exact f64), blocked and unreachable
//! cells infinite.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use amg_engine::GridSpec;
use amg_engine::plan::Planner;
use serde::Deserialize;

#[derive(Deserialize)]
struct Case {
    seed: u64,
    width: usize,
    height: usize,
    start: [usize; 2],
    weights: Vec<Option<f64>>,
    expected: Vec<Option<f64>>,
}

#[derive(Deserialize)]
struct Fixture {
    cases: Vec<Case>,
}

#[test]
fn field_equals_scikit_image_mcp_geometric() {
    let text = std::fs::read_to_string(common::fixture("mcp_fields.json")).unwrap();
    let fx: Fixture = serde_json::from_str(&text).unwrap();
    for c in &fx.cases {
        let weights: Vec<f64> = c
            .weights
            .iter()
            .map(|w| w.unwrap_or(f64::INFINITY))
            .collect();
        let spec = GridSpec::new(c.width, c.height, 1.0, [0.0, 0.0]).unwrap();
        let planner = Planner::from_weights(spec, &weights, true).unwrap();
        let field = planner.field((c.start[0], c.start[1])).unwrap();
        let tol = planner.rounding();
        let mut worst = 0.0f64;
        for (i, (got, want)) in field.cost.iter().zip(&c.expected).enumerate() {
            match want {
                None => assert!(
                    got.is_infinite(),
                    "seed {}: cell {i}: {got}, scikit-image inf",
                    c.seed
                ),
                Some(e) => {
                    let rel = (got - e).abs() / e.abs().max(1.0);
                    worst = worst.max(rel);
                    assert!(
                        rel <= tol,
                        "seed {}: cell {i}: {got}, scikit-image {e}",
                        c.seed
                    );
                }
            }
        }
        println!(
            "seed {} ({}×{}): max relative difference {worst:.1e}",
            c.seed, c.width, c.height
        );
    }
}
