//! Choosing the sensing graph as well as the gains: add edges until the design is well
//! conditioned.
//!
//! Why: over 200 random missions of Skein's campaign (6-16 agents, 3-5 nearest
//! neighbours, random starts, *no* avoidance so nothing else could interfere), every
//! mission whose trace-normalised `lambda_min` was at least 0.1 converged (150 of 150),
//! and 3 of the 50 below it did (docs/SAFETY.md, "Why missions fail"). A small
//! `lambda_min` means the slowest mode of the linear part barely contracts: from a random
//! start the swarm crawls, or settles near a wrong scale, for minutes. The graph is a
//! design input (which neighbours each vehicle measures), so the designer may choose it.
//!
//! How: while `lambda_min` (or the graph's stabilisability) falls short, add the shortest
//! missing edge (by desired distance: the pair nearest each other in the formation, which
//! a range-limited sensor sees first) and design again; from 20 agents on, the n/10
//! shortest at once. Each step is one SDP, tiny next to a mission; a complete graph is the
//! end of the road.

use skein_config::Formation;

use crate::{design, Design, DesignError, DesignOptions};

/// A design whose graph may have grown.
#[derive(Debug, Clone)]
pub struct Densified {
    pub design: Design,
    /// Edges added to the formation's graph, in the order they were added.
    pub added: Vec<(usize, usize)>,
    /// Whether `lambda_min` reached the target (false only for a complete graph below it).
    pub reached: bool,
}

/// Design `formation` with `opts`, adding edges (shortest first) until `lambda_min` is at
/// least `min_lambda`. Errors that more edges cannot cure (bad points, bad options, a
/// degenerate formation) are returned as they are.
pub fn design_with_min_lambda(
    formation: &Formation,
    opts: &DesignOptions,
    min_lambda: f64,
) -> Result<Densified, DesignError> {
    if !min_lambda.is_finite() || min_lambda < 0.0 {
        return Err(DesignError::BadOption {
            name: "min_lambda",
            value: min_lambda,
        });
    }
    let mut f = formation.clone();
    let mut missing = missing_edges_shortest_first(&f);
    let mut added = Vec::new();
    loop {
        let result = design(&f, opts);
        let next = match &result {
            Ok(d) if d.report.lambda_min() >= min_lambda => None,
            Ok(_) => Some(()),
            Err(e) if curable(e) => Some(()),
            Err(_) => None,
        };
        if next.is_none() || missing.is_empty() {
            return result.map(|d| Densified {
                reached: d.report.lambda_min() >= min_lambda,
                design: d,
                added,
            });
        }
        // One edge a round below 20 agents; n/10 a round from there, so a large swarm needs
        // tens of solves, not hundreds (it may overshoot the target by a few edges).
        let batch = (f.points.len() / 10).max(1).min(missing.len());
        for e in missing.drain(..batch) {
            f.edges.push(e);
            added.push(e);
        }
        f.edges.sort_unstable();
    }
}

/// The graph, not the formation, is at fault: more edges may cure it.
fn curable(e: &DesignError) -> bool {
    matches!(
        e,
        DesignError::Disconnected { .. }
            | DesignError::LowDegree { .. }
            | DesignError::NoStabilisingGain { .. }
            | DesignError::Infeasible { .. }
            | DesignError::RankDeficient { .. }
    )
}

fn missing_edges_shortest_first(f: &Formation) -> Vec<(usize, usize)> {
    let n = f.points.len();
    let d = |a: usize, b: usize| {
        let (p, q) = (f.points[a], f.points[b]);
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    };
    let mut out: Vec<(usize, usize)> = (0..n)
        .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
        .filter(|e| !f.edges.contains(e))
        .collect();
    // Stable sort: ties keep index order, so the result is deterministic.
    out.sort_by(|&(a, b), &(c, e)| d(a, b).total_cmp(&d(c, e)));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use skein_config::GraphSpec;

    /// A ring of `n` points (1 m radius) at alternating heights, each linked to its two ring
    /// neighbours only: stabilisable in xy? Not with degree 2 in 3D; the designer must add.
    fn ring(n: usize) -> Formation {
        let points = (0..n)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / n as f64;
                [a.cos(), a.sin(), if i % 2 == 0 { 0.0 } else { 0.4 }]
            })
            .collect();
        let edges = (0..n)
            .map(|i| (i.min((i + 1) % n), i.max((i + 1) % n)))
            .collect::<Vec<_>>();
        let mut edges = edges;
        edges.sort_unstable();
        Formation {
            name: "ring".into(),
            points,
            edges,
            graph: GraphSpec::Edges,
        }
    }

    #[test]
    fn adds_edges_until_the_target_is_met_and_no_more() {
        let f = ring(8);
        let opts = DesignOptions::default();
        let d = design_with_min_lambda(&f, &opts, 0.1).unwrap();
        assert!(d.reached);
        assert!(
            d.design.report.lambda_min() >= 0.1,
            "{}",
            d.design.report.lambda_min()
        );
        assert!(!d.added.is_empty(), "a bare ring cannot be enough");
        // One edge fewer would not have done: the last one was needed.
        let mut fewer = f.clone();
        fewer.edges.extend(&d.added[..d.added.len() - 1]);
        fewer.edges.sort_unstable();
        let short = design(&fewer, &opts)
            .map(|d| d.report.lambda_min())
            .unwrap_or(0.0);
        assert!(short < 0.1, "{short}");
        // Every added edge was missing before, none twice.
        for (k, e) in d.added.iter().enumerate() {
            assert!(!f.edges.contains(e) && !d.added[..k].contains(e));
        }
    }

    #[test]
    fn a_design_already_good_enough_is_left_alone() {
        let mut f = ring(6);
        f.edges = (0..6).flat_map(|i| (i + 1..6).map(move |j| (i, j))).collect();
        let d = design_with_min_lambda(&f, &DesignOptions::default(), 0.1).unwrap();
        assert!(d.added.is_empty() && d.reached);
    }

    #[test]
    fn a_target_above_the_complete_graph_says_it_was_not_reached() {
        let d = design_with_min_lambda(&ring(5), &DesignOptions::default(), 50.0).unwrap();
        assert!(!d.reached);
        assert_eq!(
            d.design.report.edges, 10,
            "it went all the way to the complete graph"
        );
    }

    #[test]
    fn errors_more_edges_cannot_cure_come_back_unchanged() {
        let mut f = ring(5);
        f.points[1] = f.points[0];
        assert!(matches!(
            design_with_min_lambda(&f, &DesignOptions::default(), 0.1),
            Err(DesignError::Duplicate { .. })
        ));
        assert!(matches!(
            design_with_min_lambda(&ring(5), &DesignOptions::default(), f64::NAN),
            Err(DesignError::BadOption { .. })
        ));
    }
}
