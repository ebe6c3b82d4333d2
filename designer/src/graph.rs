//! Sensing-graph checks. skein_config already normalises edges, but `Formation`'s fields
//! are public, so the designer re-checks what it relies on.

use crate::error::DesignError;

/// Edges as (i, j) with i < j, validated: in range, no self-loops, no duplicates.
pub fn validated_edges(n: usize, edges: &[(usize, usize)]) -> Result<Vec<(usize, usize)>, DesignError> {
    let mut out: Vec<(usize, usize)> = Vec::with_capacity(edges.len());
    for &(i, j) in edges {
        if i >= n || j >= n || i == j {
            return Err(DesignError::BadEdge { i, j, n });
        }
        out.push((i.min(j), i.max(j)));
    }
    out.sort_unstable();
    if let Some(w) = out.windows(2).find(|w| w[0] == w[1]) {
        return Err(DesignError::BadEdge {
            i: w[0].0,
            j: w[0].1,
            n,
        });
    }
    Ok(out)
}

/// A disconnected graph splits A into independent pieces, each with its own copy of the
/// kernel, so the nonzero spectrum cannot be made negative: reject with a named vertex.
pub fn check_connected(n: usize, edges: &[(usize, usize)]) -> Result<(), DesignError> {
    let mut adj = vec![Vec::new(); n];
    for &(i, j) in edges {
        adj[i].push(j);
        adj[j].push(i);
    }
    let mut seen = vec![false; n];
    let mut stack = vec![0];
    seen[0] = true;
    while let Some(i) = stack.pop() {
        for &j in &adj[i] {
            if !seen[j] {
                seen[j] = true;
                stack.push(j);
            }
        }
    }
    match seen.iter().position(|&s| !s) {
        Some(unreachable) => Err(DesignError::Disconnected { unreachable, from: 0 }),
        None => Ok(()),
    }
}

/// An agent with a single neighbour j has kernel rows forcing its one gain block to
/// annihilate (p_j - p_i) and (z_j - z_i), i.e. to vanish: its row of A is zero and no
/// stabilising gain exists. Rejected up front with the agent named.
pub fn check_degree(n: usize, edges: &[(usize, usize)]) -> Result<(), DesignError> {
    let s = GraphSummary::new(n, edges);
    if s.min_degree < 2 {
        return Err(DesignError::LowDegree {
            agent: s.min_degree_agent,
            degree: s.min_degree,
        });
    }
    Ok(())
}

/// Graph facts a user wants before (or instead of) solving: `skein design --check`.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphSummary {
    pub agents: usize,
    pub edges: usize,
    pub components: usize,
    pub min_degree: usize,
    pub min_degree_agent: usize,
    pub max_degree: usize,
    pub mean_degree: f64,
}

impl GraphSummary {
    pub fn new(n: usize, edges: &[(usize, usize)]) -> GraphSummary {
        let mut deg = vec![0usize; n];
        let mut parent: Vec<usize> = (0..n).collect();
        fn root(p: &mut [usize], mut i: usize) -> usize {
            while p[i] != i {
                p[i] = p[p[i]];
                i = p[i];
            }
            i
        }
        for &(i, j) in edges {
            deg[i] += 1;
            deg[j] += 1;
            let (a, b) = (root(&mut parent, i), root(&mut parent, j));
            parent[a] = b;
        }
        let components = (0..n).filter(|&i| root(&mut parent, i) == i).count();
        let (min_degree_agent, &min_degree) =
            deg.iter().enumerate().min_by_key(|(_, &d)| d).unwrap_or((0, &0));
        GraphSummary {
            agents: n,
            edges: edges.len(),
            components,
            min_degree,
            min_degree_agent,
            max_degree: deg.iter().cloned().max().unwrap_or(0),
            mean_degree: if n == 0 {
                0.0
            } else {
                2.0 * edges.len() as f64 / n as f64
            },
        }
    }
}

impl std::fmt::Display for GraphSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "graph: {} agents, {} edges, {}, degree min {} (agent {}) / mean {:.1} / max {}",
            self.agents,
            self.edges,
            if self.components == 1 {
                "connected".to_string()
            } else {
                format!("{} components (disconnected)", self.components)
            },
            self.min_degree,
            self.min_degree_agent,
            self.mean_degree,
            self.max_degree
        )
    }
}
