//! Mission metrics, computed from ground truth (never available to agents).

// The geometry (formation error, distances) is shared with the observer and the launcher.
pub use skein_config::geometry::{centroid, dist, formation_error};

/// Tracks the closest approach and counts collision events (a pair entering the
/// `2 * radius` ball counts once until it separates again).
#[derive(Debug, Clone)]
pub struct Separation {
    threshold: f64,
    n: usize,
    in_contact: Vec<bool>,
    pub min_separation: f64,
    pub collisions: u64,
}

impl Separation {
    pub fn new(n: usize, radius: f64) -> Separation {
        Separation {
            threshold: 2.0 * radius,
            n,
            in_contact: vec![false; n * n],
            min_separation: f64::INFINITY,
            collisions: 0,
        }
    }

    pub fn update(&mut self, pos: &[[f64; 3]]) {
        for i in 0..self.n {
            for j in i + 1..self.n {
                let d = dist(&pos[i], &pos[j]);
                self.min_separation = self.min_separation.min(d);
                let touching = d < self.threshold;
                let was = &mut self.in_contact[i * self.n + j];
                if touching && !*was {
                    self.collisions += 1;
                }
                *was = touching;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn collisions_count_events() {
        let mut s = Separation::new(2, 0.1);
        s.update(&[[0.0; 3], [1.0, 0.0, 0.0]]);
        s.update(&[[0.0; 3], [0.1, 0.0, 0.0]]);
        s.update(&[[0.0; 3], [0.15, 0.0, 0.0]]);
        s.update(&[[0.0; 3], [0.5, 0.0, 0.0]]);
        s.update(&[[0.0; 3], [0.05, 0.0, 0.0]]);
        assert_eq!(s.collisions, 2);
        assert!((s.min_separation - 0.05).abs() < 1e-12);
    }
}
