//! Complete sensing graphs have an optimal gain in closed form: `Ar = -(I - P)`, with `P`
//! the orthogonal projector onto range(N).
//!
//! Why it is optimal: with trace normalisation the 3n - r nonzero eigenvalues of `-Ar`
//! have mean 1, so `lambda_min <= 1`, and `I - P` has all of them equal to 1. Why it is
//! admissible: `P = P_xy (+) P_z`, where `P_xy` projects onto the real form of the complex
//! subspace span_C{1, x + iy}, so each of its 2x2 blocks is a complex number in real form
//! `[[a, -b], [b, a]]`; `P_z` projects onto span{1, z}. Every block is allowed in a complete
//! graph. No SDP is solved, so this takes milliseconds at n = 100 where the split SDP takes
//! minutes; the result goes through the same checks as a solved design.

use skein_config::{Formation, GainsFile};

use crate::blocks::EdgeParams;
use crate::checks::{self, Measured};
use crate::kernel::Geometry;
use crate::linalg::range_basis;
use crate::{gains_file, DesignError, DesignOptions, Normalisation};

/// The optimal gains for a formation whose graph is complete (every pair an edge).
pub fn complete_graph_gains(
    formation: &Formation,
    opts: &DesignOptions,
) -> Result<(GainsFile, Measured), DesignError> {
    let geometry = Geometry::new(&formation.points)?;
    let n = geometry.n();
    let edges = crate::graph::validated_edges(n, &formation.edges)?;
    if edges.len() != n * (n - 1) / 2 {
        return Err(DesignError::NotComplete {
            needed: n * (n - 1) / 2,
            got: edges.len(),
        });
    }
    let basis = range_basis(&geometry.full_kernel());
    let p = &basis * basis.transpose();
    // A = I - P off the diagonal, read into edge parameters and reassembled, so the block
    // structure and the row sums hold exactly (the diagonal is forced, as in every design).
    let params = EdgeParams(
        edges
            .iter()
            .map(|&(i, j)| {
                [
                    -p[(3 * i, 3 * j)],
                    -p[(3 * i + 1, 3 * j)],
                    -p[(3 * i + 2, 3 * j + 2)],
                ]
            })
            .collect(),
    );
    let mut ar = -params.assemble(n, &edges);
    // The flown design's optimum on a complete graph is 10 (I - P): the same direction.
    if matches!(opts.normalisation, Normalisation::MaxEntry | Normalisation::Flown) {
        let s = ar.amax();
        ar /= s;
    }
    let measured = checks::measure(&ar, &geometry, &edges);
    measured.validate()?;
    let lambda_min = measured.lambda_min;
    let mut gains = gains_file(formation, &ar, &edges, opts, lambda_min, geometry.kernel_dim());
    // Complete: certified without a solve.
    gains.rigidity = Some(crate::rigidity::check(&geometry, &edges).record());
    Ok((gains, measured))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_sdp_on_the_pyramid() {
        let points = vec![
            [-0.5, 0.0, 0.0],
            [-0.5, -1.0, 0.0],
            [0.5, -1.0, 0.0],
            [0.5, 0.0, 0.0],
            [0.0, -0.5, 1.0],
        ];
        let f = Formation::complete("pyramid", points).unwrap();
        let opts = DesignOptions::default();
        let (g, m) = complete_graph_gains(&f, &opts).unwrap();
        assert!((m.lambda_min - 1.0).abs() < 1e-9, "{m:?}");
        let sdp = crate::design(&f, &opts).unwrap();
        assert!((sdp.gains.lambda_min - g.lambda_min).abs() < 1e-5);
    }

    #[test]
    fn refuses_sparse_graphs() {
        let f = Formation::new(
            "sq",
            vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.5]],
            &[[0, 1], [1, 2], [2, 3], [3, 0], [0, 2]],
        )
        .unwrap();
        assert_eq!(
            complete_graph_gains(&f, &DesignOptions::default()).unwrap_err(),
            DesignError::NotComplete { needed: 6, got: 5 }
        );
    }
}
