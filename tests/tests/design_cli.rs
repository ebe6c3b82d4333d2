//! `skein design` as a user runs it: the closed form for complete graphs, rejections with
//! one-line reasons.

use std::time::Duration;

use nalgebra::{DMatrix, DVector};
use skein_tests::*;

fn write(dir: &std::path::Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// I - P_N, with N the formation kernel of the paper (interleaved coordinates).
fn closed_form(points: &[[f64; 3]]) -> DMatrix<f64> {
    let n = points.len();
    let mut cols: Vec<DVector<f64>> = Vec::new();
    let col = |f: &dyn Fn(&[f64; 3]) -> [f64; 3]| {
        DVector::from_iterator(3 * n, points.iter().flat_map(|p| f(p).into_iter()))
    };
    cols.push(col(&|p| [p[0], p[1], 0.0]));
    cols.push(col(&|p| [-p[1], p[0], 0.0]));
    cols.push(col(&|p| [0.0, 0.0, p[2]]));
    cols.push(col(&|_| [1.0, 0.0, 0.0]));
    cols.push(col(&|_| [0.0, 1.0, 0.0]));
    cols.push(col(&|_| [0.0, 0.0, 1.0]));
    let nmat = DMatrix::from_columns(&cols);
    let pinv = (nmat.transpose() * &nmat).try_inverse().unwrap();
    DMatrix::identity(3 * n, 3 * n) - &nmat * pinv * nmat.transpose()
}

#[test]
fn complete_graph_matches_closed_form() {
    let dir = scratch("design-complete");
    let f = write(
        &dir,
        "pyr.toml",
        "name='pyr'\npoints=[[-0.5,0,0],[-0.5,-1,0],[0.5,-1,0],[0.5,0,0],[0,-0.5,1]]\ngraph='complete'\n",
    );
    let out = dir.join("g.json");
    let o = skein(
        &["design", f.to_str().unwrap(), "--out", out.to_str().unwrap()],
        Duration::from_secs(60),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let g = read_json(&out);
    assert!(
        (g["lambda_min"].as_f64().unwrap() - 1.0).abs() < 1e-9,
        "{}",
        g["lambda_min"]
    );
    assert_eq!(g["kernel_dim"], 6);
    // Gain block A_ij = -(I - P_N)_ij for every ordered pair.
    let want = -closed_form(&PYRAMID);
    let mut worst = 0.0f64;
    for agent in g["agents"].as_array().unwrap() {
        let i = agent["id"].as_u64().unwrap() as usize;
        let nbs = agent["neighbors"].as_array().unwrap();
        assert_eq!(nbs.len(), 4);
        for nb in nbs {
            let j = nb["id"].as_u64().unwrap() as usize;
            let (a, b, c) = (
                nb["a"].as_f64().unwrap(),
                nb["b"].as_f64().unwrap(),
                nb["c"].as_f64().unwrap(),
            );
            let block = [[a, -b, 0.0], [b, a, 0.0], [0.0, 0.0, c]];
            for r in 0..3 {
                for s in 0..3 {
                    worst = worst.max((block[r][s] - want[(3 * i + r, 3 * j + s)]).abs());
                }
            }
            let d = nb["distance"].as_f64().unwrap();
            let dd = ((PYRAMID[i][0] - PYRAMID[j][0]).powi(2)
                + (PYRAMID[i][1] - PYRAMID[j][1]).powi(2)
                + (PYRAMID[i][2] - PYRAMID[j][2]).powi(2))
            .sqrt();
            assert!((d - dd).abs() < 1e-12);
        }
    }
    assert!(worst < 1e-8, "max block deviation from -(I - P_N): {worst:e}");
}

#[test]
fn path_graph_is_rejected_with_a_reason() {
    let dir = scratch("design-path");
    let f = write(
        &dir,
        "path.toml",
        "name='path'\npoints=[[0,0,0],[1,0,0.5],[2,1,0],[3,0,1]]\nedges=[[0,1],[1,2],[2,3]]\n",
    );
    let out = dir.join("g.json");
    let o = skein(
        &["design", f.to_str().unwrap(), "--out", out.to_str().unwrap()],
        Duration::from_secs(60),
    );
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    assert!(err.contains("no stabilising gain"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(!out.exists(), "no gains file for a graph that cannot work");
}

#[test]
fn bad_formation_files_give_clear_errors() {
    let dir = scratch("design-bad");
    let cases = [
        (
            "dup.toml",
            "name='d'\npoints=[[0,0,0],[0,0,0],[1,0,0],[0,1,1]]\ngraph='complete'\n",
            "coincide",
        ),
        (
            "nan.toml",
            "name='n'\npoints=[[0,0,0],[nan,0,0],[1,0,0],[0,1,1]]\ngraph='complete'\n",
            "finite",
        ),
        (
            "two.toml",
            "name='t'\npoints=[[0,0,0],[1,0,0]]\ngraph='complete'\n",
            "at least 3",
        ),
        (
            "type.toml",
            "name='t'\npoints='many'\ngraph='complete'\n",
            "points",
        ),
        ("syntax.toml", "name='t\npoints=[[0,0,0]]\n", "syntax.toml"),
        ("missing.toml", "", "missing field"),
    ];
    for (name, text, needle) in cases {
        let f = write(&dir, name, text);
        let o = skein(
            &[
                "design",
                f.to_str().unwrap(),
                "--out",
                dir.join("g.json").to_str().unwrap(),
            ],
            Duration::from_secs(30),
        );
        assert_eq!(o.status.code(), Some(2), "{name}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(err.trim().lines().count(), 1, "{name}: one line: {err}");
        assert!(err.contains(name), "{name}: names the file: {err}");
        assert!(err.contains(needle), "{name}: {err}");
    }
    let o = skein(
        &[
            "design",
            dir.join("nope.toml").to_str().unwrap(),
            "--out",
            "x.json",
        ],
        Duration::from_secs(30),
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot read file"));
}

/// Input the designer (not the file parser) refuses: exit status 1, one line on stderr that
/// names the file and says which property fails, and no gains file. `--check` refuses the
/// same input with the same status.
#[test]
fn graphs_that_cannot_work_are_rejected_with_a_reason() {
    let dir = scratch("design-reject");
    let octa = "[[1,0,0],[-1,0,0],[0,1,0],[0,-1,0],[0,0,1],[0,0,-1]]";
    // all pairs except the three antipodal ones: the 12 skeleton edges
    let skeleton = "[[0,2],[0,3],[0,4],[0,5],[1,2],[1,3],[1,4],[1,5],[2,4],[2,5],[3,4],[3,5]]";
    let cases = [
        (
            "collinear.toml",
            "name='c'\npoints=[[0,0,0],[1,0.5,0.2],[2,1,0.4],[3,1.5,0.6]]\ngraph='complete'\n".to_string(),
            "one line",
        ),
        (
            // every point on one vertical line: the xy kernel has rank 2, not 4
            "vertical.toml",
            "name='v'\npoints=[[1,2,0],[1,2,1],[1,2,2],[1,2,3]]\ngraph='complete'\n".to_string(),
            "rank 2",
        ),
        (
            "disconnected.toml",
            "name='d'\npoints=[[0,0,0],[1,0,0],[0,1,0],[5,5,1],[6,5,0],[5,6,0]]\n\
             edges=[[0,1],[1,2],[0,2],[3,4],[4,5],[3,5]]\n"
                .to_string(),
            "disconnected",
        ),
        (
            "octahedron.toml",
            format!("name='o'\npoints={octa}\nedges={skeleton}\n"),
            "no stabilising gain",
        ),
        (
            // a 6-cycle: every agent has two neighbours, but no gain stabilises it
            "ring.toml",
            "name='r'\npoints=[[0,0,0],[1,0,0.3],[2,1,0],[1,2,0.5],[0,2,0],[-1,1,0.2]]\n\
             edges=[[0,1],[1,2],[2,3],[3,4],[4,5],[0,5]]\n"
                .to_string(),
            "no stabilising gain",
        ),
    ];
    for (name, text, needle) in &cases {
        let f = write(&dir, name, text);
        let out = dir.join(format!("{name}.json"));
        for method in ["auto", "ipm", "split"] {
            let o = skein(
                &[
                    "design",
                    f.to_str().unwrap(),
                    "--out",
                    out.to_str().unwrap(),
                    "--method",
                    method,
                ],
                Duration::from_secs(60),
            );
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(1), "{name} {method}: {err}");
            assert_eq!(err.trim().lines().count(), 1, "{name} {method}: one line: {err}");
            assert!(err.contains(name), "{name} {method}: names the file: {err}");
            assert!(err.contains(needle), "{name} {method}: {err}");
            assert!(!err.contains("panicked"), "{name} {method}: {err}");
            assert!(!out.exists(), "{name} {method}: no gains file");
        }
        let o = skein(
            &["design", f.to_str().unwrap(), "--check"],
            Duration::from_secs(60),
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{name} --check: {err}");
        assert!(
            err.contains("the graph cannot work") && err.contains(needle),
            "{name} --check: {err}"
        );
    }
}

/// `--check` on a graph that works: exit 0, the graph facts and the rate, no file written.
#[test]
fn check_reports_a_working_graph() {
    let dir = scratch("design-check");
    let f = write(
        &dir,
        "hex.toml",
        "name='hex'\npoints=[[1,0,0],[0.5,0.8660254037844386,0],[-0.5,0.8660254037844386,0],\
         [-1,0,0],[-0.5,-0.8660254037844386,0],[0.5,-0.8660254037844386,0]]\n\
         edges=[[0,1],[1,2],[2,3],[3,4],[4,5],[0,5],[0,2],[1,3],[2,4],[3,5],[0,4],[1,5]]\n",
    );
    let o = skein(
        &["design", f.to_str().unwrap(), "--check"],
        Duration::from_secs(60),
    );
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.contains("12 edges, connected"), "{out}");
    assert!(
        out.contains("can stabilise this formation (lambda_min = 0.9285714)"),
        "{out}"
    );
}

/// `--normalisation flown` is the authors' flown design with their k_d = 0.3 Kd, and every
/// design prints and records the universal-rigidity report.
#[test]
fn flown_preset_and_rigidity_report() {
    let dir = scratch("design-flown");
    let f = write(
        &dir,
        "pyr.toml",
        "name='pyr'\npoints=[[-0.5,0,0],[-0.5,-1,0],[0.5,-1,0],[0.5,0,0],[0,-0.5,1]]\ngraph='complete'\n",
    );
    let sparse = write(
        &dir,
        "sparse.toml",
        "name='sparse'\npoints=[[-0.5,0,0],[-0.5,-1,0],[0.5,-1,0],[0.5,0,0],[0,-0.5,1]]\n\
         edges=[[0,1],[1,2],[2,3],[3,0],[4,0],[4,1],[4,2],[4,3]]\n",
    );
    let out = dir.join("g.json");
    let o = skein(
        &[
            "design",
            f.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--normalisation",
            "flown",
        ],
        Duration::from_secs(60),
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("normalisation flown"), "{stdout}");
    assert!(
        stdout.contains("rigidity: universally rigid (certified"),
        "{stdout}"
    );
    let g = read_json(&out);
    assert_eq!(g["normalisation"], "flown");
    assert!(
        (g["lambda_min"].as_f64().unwrap() - 1.25).abs() < 1e-7,
        "{}",
        g["lambda_min"]
    );
    assert!((g["k_d"].as_f64().unwrap() - 0.375).abs() < 1e-7, "{}", g["k_d"]);
    assert_eq!(g["rigidity"]["verdict"], "certified");

    // An explicit --scale-gain wins; the sparse pyramid designs but is not certified.
    let o = skein(
        &[
            "design",
            sparse.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--normalisation",
            "flown",
            "--scale-gain",
            "0.2",
        ],
        Duration::from_secs(60),
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("rigidity: not certified ("), "{stdout}");
    let g = read_json(&out);
    let (l, kd) = (g["lambda_min"].as_f64().unwrap(), g["k_d"].as_f64().unwrap());
    assert!((kd - 0.2 * l).abs() < 1e-12, "{kd} vs {l}");
    assert_eq!(g["rigidity"]["verdict"], "not certified");
}
