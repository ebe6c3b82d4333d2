//! What several designer test files share: the paper's pyramid, a planar hexagon, a tiny
//! seeded point generator, and a design that panics with its reason. Each test file uses
//! only some of it.
#![allow(dead_code)]

use nalgebra::DMatrix;
use skein_config::Formation;
use skein_designer::{design, Design, DesignOptions, Method, Normalisation};

/// The paper's square pyramid (`sq_base_pyramid`).
pub const PYRAMID: [[f64; 3]; 5] = [
    [-0.5, 0.0, 0.0],
    [-0.5, -1.0, 0.0],
    [0.5, -1.0, 0.0],
    [0.5, 0.0, 0.0],
    [0.0, -0.5, 1.0],
];

/// Tiny deterministic generator (no dev-dependency needed): uniform in [-1, 1).
pub struct Lcg(pub u64);

impl Lcg {
    pub fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    /// `n` points in a 4 x 4 x 2 box.
    pub fn points(&mut self, n: usize) -> Vec<[f64; 3]> {
        (0..n)
            .map(|_| [2.0 * self.next(), 2.0 * self.next(), self.next()])
            .collect()
    }
}

/// A regular hexagon of radius 1 in the plane z = 0.
pub fn hexagon() -> Vec<[f64; 3]> {
    (0..6)
        .map(|k| {
            let t = std::f64::consts::PI / 3.0 * k as f64;
            [t.cos(), t.sin(), 0.0]
        })
        .collect()
}

pub fn opts(normalisation: Normalisation, method: Method) -> DesignOptions {
    DesignOptions {
        normalisation,
        method,
        ..DesignOptions::default()
    }
}

/// Design `f`, or panic with the formation's name and the reason; the report goes to
/// stderr (shown for failing tests).
pub fn run(f: &Formation, o: &DesignOptions) -> Design {
    let d = design(f, o).unwrap_or_else(|e| panic!("{}: {e}", f.name));
    eprintln!("{}\n", d.report);
    d
}

/// range(N) for a non-planar formation, interleaved (x1, y1, z1, x2, ...): the three
/// translations, rotation about z, xy scale and z scale.
pub fn kernel(points: &[[f64; 3]]) -> DMatrix<f64> {
    let n = points.len();
    DMatrix::from_fn(3 * n, 6, |row, col| {
        let ([x, y, z], k) = (points[row / 3], row % 3);
        let cols = [[x, y, 0.0], [-y, x, 0.0], [0.0, 0.0, z]];
        if col < 3 {
            cols[col][k]
        } else if col - 3 == k {
            1.0
        } else {
            0.0
        }
    })
}
