//! Formation geometry shared by everything that judges a formation from positions: the
//! simulator's formation error (from ground truth), the observer's ghost of the desired
//! formation at its best fit, the launcher's progress line. One definition, so the error
//! a summary reports is exactly the residual of the ghost a user sees.
//!
//! The fit is the translation and rotation about z (gravity) that brings the desired points
//! closest, in least squares, to the positions: the freedom law (2) leaves a formation.
//! Scale and mirror images are *not* forgiven.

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

pub fn centroid(p: &[[f64; 3]]) -> [f64; 3] {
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
            best = best.min(dist(a, b));
        }
    }
    best
}

/// Formation error: RMS over agents of the distance between the positions and the desired
/// points after the best translation and rotation about z, divided by the RMS distance of
/// the desired points from their centroid. 0 for no points; infinite for mismatched
/// lengths or a desired formation that is a single point.
pub fn formation_error(pos: &[[f64; 3]], desired: &[[f64; 3]]) -> f64 {
    if pos.is_empty() && desired.is_empty() {
        return 0.0;
    }
    Placement::fit(pos, desired).map_or(f64::INFINITY, |f| f.error(pos, desired))
}

pub fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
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

    /// The pyramid turned by `th` about z and moved.
    fn moved(th: f64) -> Vec<[f64; 3]> {
        PYR.iter()
            .map(|p| {
                [
                    th.cos() * p[0] - th.sin() * p[1] + 3.0,
                    th.sin() * p[0] + th.cos() * p[1] - 1.0,
                    p[2] + 0.7,
                ]
            })
            .collect()
    }

    #[test]
    fn recovers_a_rigid_move_about_z() {
        let moved = moved(-2.3);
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
    fn error_forgives_translation_and_yaw_only() {
        let moved = moved(0.7);
        assert!(formation_error(&moved, &PYR) < 1e-12);
        // A mirror image in z is not the formation.
        let mirrored: Vec<[f64; 3]> = PYR.iter().map(|p| [p[0], p[1], -p[2]]).collect();
        assert!(formation_error(&mirrored, &PYR) > 0.5);
        // Nor is a scaled copy.
        let scaled: Vec<[f64; 3]> = PYR.iter().map(|p| [2.0 * p[0], 2.0 * p[1], 2.0 * p[2]]).collect();
        assert!((formation_error(&scaled, &PYR) - 1.0).abs() < 1e-12);
        // A noisy line is far from a pyramid.
        let line = [
            [1.0, 1.5, 0.7],
            [0.5, 1.4, 0.9],
            [0.0, 1.5, 0.2],
            [-0.5, 1.7, 0.7],
            [-1.0, 1.5, 1.1],
        ];
        assert!(formation_error(&line, &PYR) > 0.1);
        assert_eq!(formation_error(&[], &[]), 0.0);
    }

    #[test]
    fn degenerate_inputs() {
        assert!(Placement::fit(&[], &[]).is_none());
        assert!(Placement::fit(&[[0.0; 3]], &PYR).is_none());
        assert_eq!(min_separation(&[[0.0; 3]]), f64::INFINITY);
        assert!((min_separation(&[[0.0; 3], [3.0, 4.0, 0.0], [0.0, 0.0, 6.0]]) - 5.0).abs() < 1e-12);
    }
}
