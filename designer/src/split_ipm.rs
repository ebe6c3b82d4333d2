//! The two split SDPs (xy as a Hermitian n x n matrix H, z as a real n x n matrix C) set up
//! for the structure-exploiting interior-point solver in `ipm`.
//!
//! Kernel equalities are written per agent, which keeps them sparse and local:
//!
//! ```text
//!   xy:  Im (H 1)_i = sum_j b_ij = 0,   (H p)_i = sum_j h_ij (p_j - p_i) = 0   (p = x + iy)
//!   z:   (C z)_i = sum_j c_ij (z_j - z_i) = 0          (none when planar: C 1 = 0 is built in)
//! ```
//!
//! The n rows sum_j b_ij = 0 say that b is a circulation on the graph, so they are met by
//! construction: b = C u with C the fundamental cycles of a BFS spanning tree (|E| - n + 1
//! of them). That removes n - 1 variables and n equalities from every Newton system, which
//! is where the time goes (about 1.8x less KKT work at 6-NN). The 2n rows (H p)_i = 0 (resp.
//! n rows (C z)_i = 0) that remain always have exactly 3 (resp. 1) linear dependencies,
//! which follow from H being Hermitian with H 1 = 0 built in:
//!
//! ```text
//!   Im(p^* H p) = 0,   sum_i (Hp)_i = 1^* H p = conj(p^* H 1) = 0 (2 real);   sum_i (Cz)_i = 0
//! ```
//!
//! One row per dependency is dropped (chosen by pivoting on the dependency vectors), so the
//! KKT system stays nonsingular without a rank-revealing factorisation of a 3n x 2|E|
//! matrix. Further (non-generic) dependencies that are consistent are absorbed by the
//! solver's regularised factorisation of E M^-1 E^T (a diagonal shift up to 1e-8 relative;
//! tests/ipm_tiny.rs, a duplicated row); only a factorisation that still fails is reported,
//! as `DesignError::RankDeficient`.

use faer::{c64, Mat};

use crate::error::DesignError;
use crate::ipm::{self, Block, Outcome, Pattern, Problem};
use crate::kernel::Geometry;

/// a_e: off-diagonal +a, diagonal -a on both ends (A_ii = -sum_j A_ij).
const LAPLACIAN: Pattern = [
    [c64 { re: -1.0, im: 0.0 }, c64 { re: 1.0, im: 0.0 }],
    [c64 { re: 1.0, im: 0.0 }, c64 { re: -1.0, im: 0.0 }],
];
/// b_e: H_ij = i b, H_ji = -i b, no diagonal (sum_j b_ij = 0 is a kernel row).
const ROTATION: Pattern = [
    [c64 { re: 0.0, im: 0.0 }, c64 { re: 0.0, im: 1.0 }],
    [c64 { re: 0.0, im: -1.0 }, c64 { re: 0.0, im: 0.0 }],
];

/// Which split block.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    Xy,
    Z,
}

impl Part {
    /// The block's name in reports and errors.
    pub fn name(self) -> &'static str {
        match self {
            Part::Xy => "xy",
            Part::Z => "z",
        }
    }
}

pub struct PartProblem {
    pub part: Part,
    pub n: usize,
    /// Edges in the solver's order (by larger endpoint, see `new`), and for each the index
    /// in the caller's edge list.
    edges: Vec<(usize, usize)>,
    perm: Vec<usize>,
    /// The caller's edge list.
    ext_edges: Vec<(usize, usize)>,
    pub patterns: Vec<Pattern>,
    pub kernel: Mat<c64>,
    pub eq: Mat<f64>,
    pub eq_rhs: Vec<f64>,
    /// Real trace the solution is normalised to (LMI size in real form).
    pub real_trace: f64,
    /// xy only: x = T u with b a combination of fundamental cycles.
    transform: Option<Vec<Vec<(usize, f64)>>>,
}

impl PartProblem {
    pub fn new(part: Part, g: &Geometry, ext_edges: &[(usize, usize)]) -> PartProblem {
        let n = g.n();
        // Variables ordered by the edge's larger endpoint: agent v's kernel rows then start
        // near edge block v, spread evenly, which the KKT factorisation exploits.
        let mut perm: Vec<usize> = (0..ext_edges.len()).collect();
        perm.sort_by_key(|&e| (ext_edges[e].1, ext_edges[e].0));
        let edges: Vec<(usize, usize)> = perm.iter().map(|&e| ext_edges[e]).collect();
        let edges = &edges[..];
        let pts = &g.points; // centred, unit RMS
        let (patterns, kernel_cols): (Vec<Pattern>, Vec<Vec<c64>>) = match part {
            Part::Xy => (
                vec![LAPLACIAN, ROTATION],
                vec![
                    vec![c64::new(1.0, 0.0); n],
                    pts.iter().map(|p| c64::new(p[0], p[1])).collect(),
                ],
            ),
            Part::Z => {
                let mut cols = vec![vec![c64::new(1.0, 0.0); n]];
                if !g.planar {
                    cols.push(pts.iter().map(|p| c64::new(p[2], 0.0)).collect());
                }
                (vec![LAPLACIAN], cols)
            }
        };
        // Orthonormal kernel basis (Gram-Schmidt; the points are centred so 1 is already
        // orthogonal to p and z up to rounding).
        let mut basis: Vec<Vec<c64>> = Vec::new();
        for col in &kernel_cols {
            let mut v = col.clone();
            for _ in 0..2 {
                for q in &basis {
                    let h: c64 = q.iter().zip(&v).map(|(a, b)| a.conj() * b).sum();
                    v.iter_mut().zip(q).for_each(|(a, b)| *a -= h * b);
                }
            }
            let nrm = v.iter().map(|a| a.norm_sqr()).sum::<f64>().sqrt();
            v.iter_mut().for_each(|a| *a /= nrm);
            basis.push(v);
        }
        let kernel = Mat::from_fn(n, basis.len(), |i, c| basis[c][i]);

        let nv = patterns.len();
        let k = edges.len() * nv;
        // Rows per node: xy [Re(Hp)_i, Im(Hp)_i]; z [(Cz)_i].
        let (rows_per_node, mut dep): (usize, Vec<Vec<f64>>) = match part {
            Part::Xy => {
                let r = 2;
                let mut d = vec![vec![0.0; r * n]; 3];
                for (i, p) in pts.iter().enumerate() {
                    let (px, py) = (p[0], p[1]);
                    // Im(conj(p_i) (Hp)_i) = px Im - py Re
                    d[0][r * i + 1] = px;
                    d[0][r * i] = -py;
                    d[1][r * i] = 1.0;
                    d[2][r * i + 1] = 1.0;
                }
                (r, d)
            }
            Part::Z if g.planar => (0, Vec::new()),
            Part::Z => (1, vec![vec![1.0; n]]),
        };
        let mut full = Mat::<f64>::zeros(rows_per_node * n, k);
        for (e, &(i, j)) in edges.iter().enumerate() {
            for (end, other, sign) in [(i, j, 1.0), (j, i, -1.0)] {
                match part {
                    Part::Xy => {
                        let d = c64::new(pts[other][0] - pts[end][0], pts[other][1] - pts[end][1]);
                        // a: h = a contributes a (p_other - p_end) to (Hp)_end
                        full[(2 * end, 2 * e)] += d.re;
                        full[(2 * end + 1, 2 * e)] += d.im;
                        // b: H_end,other = sign * i b, so (Hp)_end += sign i b p_other (no
                        // diagonal term for b; sum_j b_ij = 0 holds through the cycles).
                        let po = c64::new(pts[other][0], pts[other][1]);
                        let ib = c64::new(0.0, sign) * po;
                        full[(2 * end, 2 * e + 1)] += ib.re;
                        full[(2 * end + 1, 2 * e + 1)] += ib.im;
                    }
                    Part::Z if rows_per_node == 1 => {
                        full[(end, e)] += pts[other][2] - pts[end][2];
                    }
                    Part::Z => {}
                }
            }
        }
        // Drop one row per dependency: Gaussian elimination with complete pivoting on the
        // dependency vectors picks rows whose removal leaves the rest independent.
        let mut dropped = Vec::new();
        for r in 0..dep.len() {
            let (mut bi, mut bc, mut bv) = (r, 0, 0.0);
            for (ri, row) in dep.iter().enumerate().skip(r) {
                for (ci, v) in row.iter().enumerate() {
                    if v.abs() > bv {
                        (bi, bc, bv) = (ri, ci, v.abs());
                    }
                }
            }
            dep.swap(r, bi);
            let pivot = dep[r].clone();
            for row in dep.iter_mut().skip(r + 1) {
                let f = row[bc] / pivot[bc];
                row.iter_mut().zip(&pivot).for_each(|(a, b)| *a -= f * b);
            }
            dropped.push(bc);
        }
        let keep: Vec<usize> = (0..rows_per_node * n).filter(|r| !dropped.contains(r)).collect();
        let p = keep.len() + 1;
        let mut eq = Mat::<f64>::zeros(p, k);
        for (ri, &r) in keep.iter().enumerate() {
            for col in 0..k {
                eq[(ri, col)] = full[(r, col)];
            }
        }
        // Trace row: tr of the complex (or real) matrix; each Laplacian term adds -2.
        let lmi_size = n - kernel.ncols();
        for e in 0..edges.len() {
            eq[(p - 1, e * nv)] = -2.0;
        }
        let mut eq_rhs = vec![0.0; p];
        eq_rhs[p - 1] = lmi_size as f64;
        let real_trace = match part {
            Part::Xy => 2.0 * lmi_size as f64,
            Part::Z => lmi_size as f64,
        };
        let transform = match part {
            Part::Xy => Some(cycle_transform(n, edges)),
            Part::Z => None,
        };
        PartProblem {
            part,
            transform,
            n,
            edges: edges.to_vec(),
            perm,
            ext_edges: ext_edges.to_vec(),
            patterns,
            kernel,
            eq,
            eq_rhs,
            real_trace,
        }
    }

    /// Solve with the given LMI blocks (the base graph first; masks and the returned x
    /// are in the caller's edge order).
    pub fn solve(
        &self,
        blocks: &[Block],
        limits: ipm::Limits,
        progress: ipm::Progress,
    ) -> Result<Outcome, DesignError> {
        let inner: Vec<Block> = blocks
            .iter()
            .map(|b| Block {
                active: self.perm.iter().map(|&e| b.active[e]).collect(),
            })
            .collect();
        let mut out = ipm::solve(
            &Problem {
                block: self.part.name(),
                n: self.n,
                edges: &self.edges,
                patterns: &self.patterns,
                kernel: &self.kernel,
                blocks: &inner,
                eq: &self.eq,
                eq_rhs: &self.eq_rhs,
                transform: self.transform.as_deref(),
                limits,
            },
            progress,
        )?;
        let nv = self.patterns.len();
        let mut x = vec![0.0; out.x.len()];
        for (internal, &e) in self.perm.iter().enumerate() {
            x[e * nv..(e + 1) * nv].copy_from_slice(&out.x[internal * nv..(internal + 1) * nv]);
        }
        out.x = x;
        Ok(out)
    }

    /// The LMI matrix (H or C) for parameters x, restricted to the active edges.
    pub fn matrix(&self, x: &[f64], active: &[bool]) -> Mat<c64> {
        let nv = self.patterns.len();
        let mut a = Mat::<c64>::zeros(self.n, self.n);
        for (e, &(i, j)) in self.ext_edges.iter().enumerate() {
            if !active[e] {
                continue;
            }
            let idx = [i, j];
            for (s, pat) in self.patterns.iter().enumerate() {
                for r in 0..2 {
                    for cc in 0..2 {
                        a[(idx[r], idx[cc])] += pat[r][cc] * x[e * nv + s];
                    }
                }
            }
        }
        a
    }

    /// lambda_min(Q^* M Q) for the kernel complement Q, via the eigenvalues of
    /// Pi M Pi + shift K K^* (the shift moves the r kernel eigenvalues above the rest).
    pub fn lambda_min(&self, m: &Mat<c64>) -> f64 {
        lambda_min_on_complement(m, &self.kernel)
    }
}

/// Columns of T for x = (a_e, b_e per edge) = T u: one column per a_e, then one per
/// fundamental cycle of a BFS spanning tree, with b_f = +-1 on the cycle's edges (+1 when the
/// cycle runs from the edge's smaller to its larger endpoint). Every such b has
/// sum_j b_ij = 0 at every agent, and the cycles span all such b (the graph is connected).
fn cycle_transform(n: usize, edges: &[(usize, usize)]) -> Vec<Vec<(usize, f64)>> {
    let mut adj = vec![Vec::new(); n];
    for (e, &(i, j)) in edges.iter().enumerate() {
        adj[i].push((j, e));
        adj[j].push((i, e));
    }
    let mut parent: Vec<Option<(usize, usize)>> = vec![None; n]; // (parent node, edge)
    let mut depth = vec![usize::MAX; n];
    let mut tree = vec![false; edges.len()];
    depth[0] = 0;
    let mut queue = std::collections::VecDeque::from([0usize]);
    while let Some(v) = queue.pop_front() {
        for &(w, e) in &adj[v] {
            if depth[w] == usize::MAX {
                depth[w] = depth[v] + 1;
                parent[w] = Some((v, e));
                tree[e] = true;
                queue.push_back(w);
            }
        }
    }
    let sign = |from: usize, e: usize| if edges[e].0 == from { 1.0 } else { -1.0 };
    let mut cols: Vec<Vec<(usize, f64)>> = (0..edges.len()).map(|e| vec![(2 * e, 1.0)]).collect();
    for (e, &(u, v)) in edges.iter().enumerate() {
        if tree[e] {
            continue;
        }
        // u -> v along e, then v up to the common ancestor and down to u.
        let mut col = vec![(2 * e + 1, sign(u, e))];
        let (mut a, mut b) = (v, u);
        let mut down = Vec::new();
        while a != b {
            if depth[a] >= depth[b] {
                let (pa, f) = parent[a].expect("connected");
                col.push((2 * f + 1, sign(a, f)));
                a = pa;
            } else {
                let (pb, f) = parent[b].expect("connected");
                // traversed later from pb down to b
                down.push((2 * f + 1, sign(pb, f)));
                b = pb;
            }
        }
        col.extend(down);
        cols.push(col);
    }
    cols
}

/// lambda_min of M on the orthogonal complement of the orthonormal `kernel` columns. For a
/// non-Hermitian M (a switching graph's gain has an anti-Hermitian diagonal, see
/// `switching`), this is lambda_min of the Hermitian part, the rate in d/dt |q|^2.
pub fn lambda_min_on_complement(m: &Mat<c64>, kernel: &Mat<c64>) -> f64 {
    let n = m.nrows();
    let m = &Mat::from_fn(n, n, |i, j| (m[(i, j)] + m[(j, i)].conj()) * 0.5);
    let mk = m * kernel;
    let kmk = kernel.adjoint() * &mk;
    let fro = (0..n)
        .map(|j| m.col_as_slice(j).iter().map(|v| v.norm_sqr()).sum::<f64>())
        .sum::<f64>()
        .sqrt();
    let shift = 2.0 * fro + 1.0;
    let pmp = m - kernel * mk.adjoint() - &mk * kernel.adjoint() + kernel * &kmk * kernel.adjoint();
    let s = pmp + kernel * kernel.adjoint() * faer::Scale(c64::new(shift, 0.0));
    match s.self_adjoint_eigenvalues(faer::Side::Lower) {
        Ok(ev) => ev.iter().cloned().fold(f64::INFINITY, f64::min),
        Err(_) => f64::NAN,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cycles_are_circulations_and_span_them() {
        let pts: Vec<[f64; 3]> = (0..7)
            .map(|k| {
                let t = k as f64;
                [t.cos() * (1.0 + 0.1 * t), t.sin(), 0.3 * (t * 1.7).sin()]
            })
            .collect();
        let mut edges = Vec::new();
        for i in 0..7 {
            for j in i + 1..7 {
                if (i + 2 * j) % 3 != 0 || j == i + 1 {
                    edges.push((i, j));
                }
            }
        }
        let cols = cycle_transform(7, &edges);
        let cycles = &cols[edges.len()..];
        assert_eq!(cycles.len(), edges.len() - 7 + 1);
        let mut m = nalgebra::DMatrix::<f64>::zeros(edges.len(), cycles.len());
        for (c, col) in cycles.iter().enumerate() {
            let mut net = [0.0f64; 7];
            for &(idx, v) in col {
                assert_eq!(idx % 2, 1, "cycles act on b only");
                let (i, j) = edges[idx / 2];
                net[i] += v;
                net[j] -= v;
                m[(idx / 2, c)] = v;
            }
            assert!(net.iter().all(|v| *v == 0.0), "not a circulation: {net:?}");
        }
        assert_eq!(m.rank(1e-9), cycles.len(), "cycles independent");
        let _ = pts;
    }
}
