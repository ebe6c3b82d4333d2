//! Which vehicle goes to which point of a new formation (`assign = "shortest"` on a
//! reshape): the assignment that minimises the total squared distance from the old
//! formation's points to the new one's, over the placements the law leaves free
//! (translation and rotation about z), both shapes taken at unit RMS size. Done once, when
//! the scenario is read, so every agent gets its new gains row before the flight: nothing
//! is decided in the air, and nothing needs communication.

use crate::geometry::centroid;

/// Candidate rotations tried before the assignment is refined (every 5 degrees).
const YAW_STEPS: usize = 72;

/// `perm` with `perm[i]` = the point of `to` that agent `i` (now at point `i` of `from`)
/// should fly to. Both slices have the same length.
pub fn assign_shortest(from: &[[f64; 3]], to: &[[f64; 3]]) -> Vec<usize> {
    assert_eq!(from.len(), to.len(), "the same number of agents");
    let a = normalised(from);
    let b = normalised(to);
    let mut best: Option<(f64, Vec<usize>)> = None;
    for k in 0..YAW_STEPS {
        let mut yaw = k as f64 * std::f64::consts::TAU / YAW_STEPS as f64;
        // A few rounds of: assign for this yaw, then the best yaw for that assignment.
        let mut perm = Vec::new();
        for _ in 0..3 {
            perm = hungarian(&cost(&a, &b, yaw));
            yaw = best_yaw(&a, &b, &perm);
        }
        let c = total(&cost(&a, &b, yaw), &perm);
        if best.as_ref().is_none_or(|(bc, _)| c < *bc - 1e-12) {
            best = Some((c, perm));
        }
    }
    best.map(|(_, p)| p).unwrap_or_default()
}

/// Centred and scaled to unit RMS distance from the centroid.
fn normalised(p: &[[f64; 3]]) -> Vec<[f64; 3]> {
    let c = centroid(p);
    let rms = (p
        .iter()
        .map(|q| (0..3).map(|k| (q[k] - c[k]).powi(2)).sum::<f64>())
        .sum::<f64>()
        / p.len().max(1) as f64)
        .sqrt();
    let s = if rms > 0.0 { 1.0 / rms } else { 1.0 };
    p.iter()
        .map(|q| [(q[0] - c[0]) * s, (q[1] - c[1]) * s, (q[2] - c[2]) * s])
        .collect()
}

/// `cost[i][j]`: squared distance from `a[i]` to `b[j]` turned by `yaw`.
fn cost(a: &[[f64; 3]], b: &[[f64; 3]], yaw: f64) -> Vec<Vec<f64>> {
    let (s, c) = yaw.sin_cos();
    a.iter()
        .map(|p| {
            b.iter()
                .map(|q| {
                    let (x, y) = (c * q[0] - s * q[1], s * q[0] + c * q[1]);
                    (p[0] - x).powi(2) + (p[1] - y).powi(2) + (p[2] - q[2]).powi(2)
                })
                .collect()
        })
        .collect()
}

fn total(cost: &[Vec<f64>], perm: &[usize]) -> f64 {
    perm.iter().enumerate().map(|(i, &j)| cost[i][j]).sum()
}

/// The rotation of `b` about z that best matches `a` under `perm` (2D Procrustes).
fn best_yaw(a: &[[f64; 3]], b: &[[f64; 3]], perm: &[usize]) -> f64 {
    let (mut c, mut s) = (0.0, 0.0);
    for (i, &j) in perm.iter().enumerate() {
        let (p, q) = (a[i], b[j]);
        c += p[0] * q[0] + p[1] * q[1];
        s += p[1] * q[0] - p[0] * q[1];
    }
    s.atan2(c)
}

/// Minimum-cost perfect assignment of rows to columns of a square matrix (the Hungarian
/// method with potentials, O(n^3)); `result[row] = column`.
pub fn hungarian(cost: &[Vec<f64>]) -> Vec<usize> {
    let n = cost.len();
    if n == 0 {
        return Vec::new();
    }
    // 1-based arrays; column 0 is the virtual start of each augmenting path.
    let mut u = vec![0.0f64; n + 1];
    let mut v = vec![0.0f64; n + 1];
    let mut row_of = vec![0usize; n + 1];
    let mut way = vec![0usize; n + 1];
    for row in 1..=n {
        row_of[0] = row;
        let mut col0 = 0usize;
        let mut min_to = vec![f64::INFINITY; n + 1];
        let mut used = vec![false; n + 1];
        loop {
            used[col0] = true;
            let r = row_of[col0];
            let mut delta = f64::INFINITY;
            let mut next = 0usize;
            for col in 1..=n {
                if used[col] {
                    continue;
                }
                let reduced = cost[r - 1][col - 1] - u[r] - v[col];
                if reduced < min_to[col] {
                    min_to[col] = reduced;
                    way[col] = col0;
                }
                if min_to[col] < delta {
                    delta = min_to[col];
                    next = col;
                }
            }
            for col in 0..=n {
                if used[col] {
                    u[row_of[col]] += delta;
                    v[col] -= delta;
                } else {
                    min_to[col] -= delta;
                }
            }
            col0 = next;
            if row_of[col0] == 0 {
                break;
            }
        }
        // Flip the augmenting path.
        loop {
            let prev = way[col0];
            row_of[col0] = row_of[prev];
            col0 = prev;
            if col0 == 0 {
                break;
            }
        }
    }
    let mut result = vec![0usize; n];
    for col in 1..=n {
        if row_of[col] > 0 {
            result[row_of[col] - 1] = col - 1;
        }
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every permutation's cost, for checking the Hungarian method on small problems.
    fn brute_force(cost: &[Vec<f64>]) -> f64 {
        fn go(cost: &[Vec<f64>], row: usize, used: &mut Vec<bool>, acc: f64, best: &mut f64) {
            if row == cost.len() {
                *best = best.min(acc);
                return;
            }
            for c in 0..cost.len() {
                if !used[c] {
                    used[c] = true;
                    go(cost, row + 1, used, acc + cost[row][c], best);
                    used[c] = false;
                }
            }
        }
        let mut best = f64::INFINITY;
        go(cost, 0, &mut vec![false; cost.len()], 0.0, &mut best);
        best
    }

    #[test]
    fn hungarian_matches_brute_force() {
        // Deterministic pseudo-random matrices (a small LCG: no test dependency).
        let mut x: u64 = 12345;
        let mut next = || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 33) as f64 / (1u64 << 31) as f64
        };
        for n in 1..=7 {
            for _ in 0..20 {
                let cost: Vec<Vec<f64>> = (0..n).map(|_| (0..n).map(|_| next()).collect()).collect();
                let perm = hungarian(&cost);
                let mut seen = perm.clone();
                seen.sort_unstable();
                assert_eq!(seen, (0..n).collect::<Vec<_>>(), "a permutation");
                assert!((total(&cost, &perm) - brute_force(&cost)).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn a_relabelled_shape_is_assigned_back() {
        let pts = [
            [0.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.5, 0.5, 1.0],
            [1.5, 0.2, 0.4],
        ];
        let shuffled: Vec<[f64; 3]> = [3usize, 0, 4, 1, 2].iter().map(|&i| pts[i]).collect();
        // Agent i at pts[i] must go to the shuffled index holding the same point.
        let perm = assign_shortest(&pts, &shuffled);
        for (i, &j) in perm.iter().enumerate() {
            assert_eq!(shuffled[j], pts[i]);
        }
    }

    #[test]
    fn rotation_and_size_do_not_change_the_assignment() {
        let pts = [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.5, 0.5, 1.0]];
        let (s, c) = 1.2f64.sin_cos();
        let turned: Vec<[f64; 3]> = pts
            .iter()
            .map(|p| {
                [
                    3.0 * (c * p[0] - s * p[1]) + 5.0,
                    3.0 * (s * p[0] + c * p[1]),
                    3.0 * p[2],
                ]
            })
            .collect();
        assert_eq!(assign_shortest(&pts, &turned), vec![0, 1, 2, 3]);
    }

    #[test]
    fn a_mirror_swap_is_undone() {
        // A line flipped end to end: as listed, every vehicle would cross the whole line.
        let line: Vec<[f64; 3]> = (0..5).map(|i| [i as f64, 0.0, 0.0]).collect();
        let flipped: Vec<[f64; 3]> = line.iter().rev().copied().collect();
        let perm = assign_shortest(&line, &flipped);
        let moved: f64 = perm
            .iter()
            .enumerate()
            .map(|(i, &j)| (line[i][0] - flipped[j][0]).abs())
            .sum();
        assert!(moved < 1e-9, "{perm:?}");
    }
}
