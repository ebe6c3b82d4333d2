//! Switching topologies (the paper's remark, after Fathian et al. 2017): one gain set that
//! also works when the sensing graph is any member of a declared set.
//!
//! Each graph G of the set adds an LMI on the same variables, Q^T A_G Q >= t I, where A_G is
//! the gain restricted to G's edges with the diagonal recomputed (an agent that loses a
//! neighbour simply stops summing that term). The common t is maximised.
//!
//! With an edge missing, the recomputed diagonal block of its two agents keeps a rotation
//! part -sum_j b_ij = +-b_e (it cancels only on the full graph), so A_G is not symmetric:
//! A_G = sym(A_G) + a skew part living on the diagonal. The LMI is on sym(A_G), which is
//! exactly the restriction with the b terms' diagonal left out; since d/dt |q|^2 =
//! -2 q^T sym(A_G) q, it is the contraction rate of the shape directions under G.
//!
//! What this can and cannot promise: A N = 0 is imposed for the base graph only. For a
//! subgraph, A_G N = 0 would force every dropped edge's own kernel term h_e (p_j - p_i) to
//! vanish, i.e. a zero gain on that edge, so no nonzero gain keeps the exact kernel under
//! dropouts. What the extra LMIs guarantee is that the shape part of the motion stays
//! exponentially stable (rate >= t) while any graph of the set is active; the formation's
//! rotation/scale directions then see a forcing term of size |A_G N|, reported per graph.

use std::str::FromStr;

use crate::error::DesignError;
use crate::graph;

#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum Switching {
    /// Only the formation's own graph.
    #[default]
    None,
    /// The base graph and every graph with exactly one of its edges removed.
    SingleEdgeDropout,
}

impl Switching {
    pub fn as_str(&self) -> &'static str {
        match self {
            Switching::None => "none",
            Switching::SingleEdgeDropout => "single-edge-dropout",
        }
    }

    /// The extra graphs as (name, edge mask over the base graph's edges), validated: every
    /// graph of the set must itself be connected with every agent keeping two neighbours.
    pub fn graphs(
        &self,
        n: usize,
        edges: &[(usize, usize)],
    ) -> Result<Vec<(String, Vec<bool>)>, DesignError> {
        let out: Vec<(String, Vec<bool>)> = match self {
            Switching::None => Vec::new(),
            Switching::SingleEdgeDropout => (0..edges.len())
                .map(|drop| {
                    let (i, j) = edges[drop];
                    let mask = (0..edges.len()).map(|e| e != drop).collect();
                    (format!("without ({i}, {j})"), mask)
                })
                .collect(),
        };
        for (name, mask) in &out {
            let sub: Vec<(usize, usize)> = edges
                .iter()
                .zip(mask)
                .filter(|(_, &m)| m)
                .map(|(e, _)| *e)
                .collect();
            let why = match graph::check_connected(n, &sub).and_then(|_| graph::check_degree(n, &sub)) {
                Ok(()) => continue,
                Err(e) => e.to_string(),
            };
            return Err(DesignError::SwitchingGraph {
                graph: name.clone(),
                reason: why,
            });
        }
        Ok(out)
    }
}

impl FromStr for Switching {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "none" => Ok(Switching::None),
            "single-edge-dropout" => Ok(Switching::SingleEdgeDropout),
            _ => Err(format!(
                "unknown switching set `{s}` (expected \"none\" or \"single-edge-dropout\")"
            )),
        }
    }
}
