//! Timing runs on larger random formations (k-nearest-neighbour graphs), not part of the
//! normal suite: `cargo test --release -p skein-designer --test scaling -- --ignored --nocapture`.

use skein_config::Formation;
use skein_designer::{design, DesignOptions, Method};

fn lcg(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

/// n random points in a 4 x 4 x 2 box, each joined to its k nearest neighbours.
fn knn_formation(n: usize, k: usize, seed: u64) -> Formation {
    let mut s = seed;
    let pts: Vec<[f64; 3]> = (0..n)
        .map(|_| [2.0 * lcg(&mut s), 2.0 * lcg(&mut s), lcg(&mut s)])
        .collect();
    let mut edges = std::collections::BTreeSet::new();
    for i in 0..n {
        let mut d: Vec<(f64, usize)> = (0..n)
            .filter(|&j| j != i)
            .map(|j| ((0..3).map(|c| (pts[i][c] - pts[j][c]).powi(2)).sum::<f64>(), j))
            .collect();
        d.sort_by(|a, b| a.0.total_cmp(&b.0));
        for &(_, j) in d.iter().take(k) {
            edges.insert([i.min(j), i.max(j)]);
        }
    }
    let edges: Vec<[usize; 2]> = edges.into_iter().collect();
    Formation::new(&format!("rand{n}-knn{k}"), pts, &edges).unwrap()
}

#[test]
#[ignore]
fn knn6_timings() {
    for (n, monolithic) in [(20, true), (30, false)] {
        let f = knn_formation(n, 6, 2024 + n as u64);
        let mut methods = vec![Method::Split];
        if monolithic {
            methods.push(Method::Monolithic);
        }
        for method in methods {
            match design(
                &f,
                &DesignOptions {
                    method,
                    ..DesignOptions::default()
                },
            ) {
                Ok(d) => eprintln!("{}\n", d.report),
                Err(e) => eprintln!("{} {method}: {e}\n", f.name),
            }
        }
    }
}

#[test]
#[ignore]
fn ipm_knn6_timings() {
    let sizes: Vec<usize> = std::env::var("SIZES")
        .unwrap_or_else(|_| "50,100,200".into())
        .split(',')
        .map(|s| s.parse().unwrap())
        .collect();
    for n in sizes {
        let f = knn_formation(n, 6, 2024 + n as u64);
        match design(
            &f,
            &DesignOptions {
                method: Method::Ipm,
                ..DesignOptions::default()
            },
        ) {
            Ok(d) => eprintln!("{}\n", d.report),
            Err(e) => eprintln!("{} ipm: {e}\n", f.name),
        }
    }
}
