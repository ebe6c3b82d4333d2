//! Where the desired formation sits best over the vehicles: the translation and rotation
//! about z that bring the desired points closest (least squares) to the current positions.
//! This is the placement `skein-sim`'s formation error is measured against, so the ghost
//! drawn in the live view is exactly the shape the error number compares with.

/// A rigid placement: rotate by `yaw` about z around the desired points' centroid, then move
/// that centroid onto the vehicles' centroid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    pub yaw: f64,
    pub desired_centroid: [f64; 3],
    pub centroid: [f64; 3],
}

impl Placement {
    /// Best placement of `desired` over `pos` (same length, indexed by agent id). `None` for
    /// no points or mismatched lengths.
    pub fn fit(pos: &[[f64; 3]], desired: &[[f64; 3]]) -> Option<Placement> {
        if pos.is_empty() || pos.len() != desired.len() {
            return None;
        }
        let cp = centroid(pos);
        let cd = centroid(desired);
        // 2D Procrustes: the angle maximising sum d_i . R p_i over the xy-plane.
        let (mut c, mut s) = (0.0, 0.0);
        for (p, d) in pos.iter().zip(desired) {
            let (px, py) = (p[0] - cp[0], p[1] - cp[1]);
            let (dx, dy) = (d[0] - cd[0], d[1] - cd[1]);
            c += dx * px + dy * py;
            s += dx * py - dy * px;
        }
        Some(Placement {
            yaw: s.atan2(c),
            desired_centroid: cd,
            centroid: cp,
        })
    }

    /// A desired point, placed.
    pub fn apply(&self, d: &[f64; 3]) -> [f64; 3] {
        let (s, c) = self.yaw.sin_cos();
        let (x, y, z) = (
            d[0] - self.desired_centroid[0],
            d[1] - self.desired_centroid[1],
            d[2] - self.desired_centroid[2],
        );
        [
            self.centroid[0] + c * x - s * y,
            self.centroid[1] + s * x + c * y,
            self.centroid[2] + z,
        ]
    }

    /// RMS distance from the placed points to `pos`, over the RMS spread of `desired`: the
    /// formation error.
    pub fn error(&self, pos: &[[f64; 3]], desired: &[[f64; 3]]) -> f64 {
        let (mut err, mut spread) = (0.0, 0.0);
        for (p, d) in pos.iter().zip(desired) {
            let g = self.apply(d);
            err += (0..3).map(|k| (p[k] - g[k]).powi(2)).sum::<f64>();
            spread += (0..3)
                .map(|k| (d[k] - self.desired_centroid[k]).powi(2))
                .sum::<f64>();
        }
        if spread == 0.0 {
            f64::INFINITY
        } else {
            (err / spread).sqrt()
        }
    }
}

fn centroid(p: &[[f64; 3]]) -> [f64; 3] {
    let n = p.len() as f64;
    let mut c = [0.0; 3];
    for q in p {
        for k in 0..3 {
            c[k] += q[k] / n;
        }
    }
    c
}

/// Smallest distance between two of `pos` (infinity for fewer than two points).
pub fn min_separation(pos: &[[f64; 3]]) -> f64 {
    let mut best = f64::INFINITY;
    for (i, a) in pos.iter().enumerate() {
        for b in &pos[i + 1..] {
            let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
            best = best.min(d);
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    const PYR: [[f64; 3]; 5] = [
        [-0.5, 0.0, 0.0],
        [-0.5, -1.0, 0.0],
        [0.5, -1.0, 0.0],
        [0.5, 0.0, 0.0],
        [0.0, -0.5, 1.0],
    ];

    #[test]
    fn recovers_a_rigid_move_about_z() {
        let th = -2.3f64;
        let moved: Vec<[f64; 3]> = PYR
            .iter()
            .map(|p| {
                [
                    th.cos() * p[0] - th.sin() * p[1] + 3.0,
                    th.sin() * p[0] + th.cos() * p[1] - 1.0,
                    p[2] + 0.7,
                ]
            })
            .collect();
        let f = Placement::fit(&moved, &PYR).unwrap();
        for (d, p) in PYR.iter().zip(&moved) {
            let g = f.apply(d);
            for k in 0..3 {
                assert!((g[k] - p[k]).abs() < 1e-12, "{g:?} vs {p:?}");
            }
        }
        assert!(f.error(&moved, &PYR) < 1e-12);
    }

    #[test]
    fn same_error_as_the_world_reports() {
        // Vehicles in a noisy line: the ghost's residual must be the simulator's metric.
        let pos = [
            [1.0, 1.5, 0.7],
            [0.5, 1.4, 0.9],
            [0.0, 1.5, 0.2],
            [-0.5, 1.7, 0.7],
            [-1.0, 1.5, 1.1],
        ];
        let f = Placement::fit(&pos, &PYR).unwrap();
        let ours = f.error(&pos, &PYR);
        let world = skein_sim::metrics::formation_error(&pos, &PYR);
        assert!((ours - world).abs() < 1e-12, "{ours} vs {world}");
        assert!(ours > 0.1);
    }

    #[test]
    fn degenerate_inputs() {
        assert!(Placement::fit(&[], &[]).is_none());
        assert!(Placement::fit(&[[0.0; 3]], &PYR).is_none());
        assert_eq!(min_separation(&[[0.0; 3]]), f64::INFINITY);
        assert!((min_separation(&[[0.0; 3], [3.0, 4.0, 0.0], [0.0, 0.0, 6.0]]) - 5.0).abs() < 1e-12);
    }
}
