//! PNG plots of a run, drawn from its recording (so `skein plot RUN_DIR` and the end of a
//! run draw the same thing): formation error over time (log scale), the smallest pairwise
//! separation with the collision threshold, and top (x-y) and side (x-z) views of the
//! trajectories with start and end marked.
//!
//! Text is set in DejaVu Sans, embedded in the binary (the `dejavu` crate ships the font
//! file), so drawing needs no system font or fontconfig.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::anyhow;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::prelude::*;
use skein_protocol::{Phase, WorldState};

use crate::readback::Recording;
use skein_config::geometry::{min_separation, Placement};

/// Where the plots go inside a run directory.
pub const PLOTS_DIR: &str = "plots";
pub const FILES: [&str; 4] = [
    "formation_error.png",
    "separation.png",
    "trajectories_top.png",
    "trajectories_side.png",
];

const FONT: &str = "sans-serif";

type DrawResult = Result<(), Box<dyn std::error::Error>>;
/// One plot: the series, the file, whether text can be drawn.
type Draw = fn(&Series, &Path, bool) -> DrawResult;

/// Register the embedded font with plotters once; false if that failed (then the plots
/// are drawn without text rather than not at all).
fn fonts() -> bool {
    static LOADED: OnceLock<bool> = OnceLock::new();
    *LOADED.get_or_init(|| {
        let ok = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok();
        if !ok {
            tracing::warn!("cannot load the embedded font: plots without text");
        }
        ok
    })
}

/// Draw every plot of `rec` into `dir/plots/`; returns the files written.
pub fn render(rec: &Recording, dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    render_with(rec, dir, fonts())
}

fn render_with(rec: &Recording, dir: &Path, text: bool) -> anyhow::Result<Vec<PathBuf>> {
    if rec.states.is_empty() {
        anyhow::bail!("the recording holds no world state to plot");
    }
    let out = dir.join(PLOTS_DIR);
    std::fs::create_dir_all(&out).map_err(|e| anyhow!("creating {}: {e}", out.display()))?;
    let s = Series::from(rec);
    let paths: Vec<PathBuf> = FILES.iter().map(|f| out.join(f)).collect();
    let jobs: [(&Path, Draw); 4] = [
        (&paths[0], formation_error),
        (&paths[1], separation),
        (&paths[2], |s, p, t| trajectories(s, p, t, View::Top)),
        (&paths[3], |s, p, t| trajectories(s, p, t, View::Side)),
    ];
    for (p, draw) in jobs {
        draw(&s, p, text).map_err(|e| anyhow!("drawing {}: {e}", p.display()))?;
    }
    Ok(paths)
}

/// The numbers the plots need, taken once from the recording.
struct Series {
    /// (mission time s, formation error) while taking off and in formation.
    error: Vec<(f64, f64)>,
    /// (mission time s, smallest pairwise separation m), whole run.
    separation: Vec<(f64, f64)>,
    /// Per vehicle (in id order), its positions over the run.
    tracks: Vec<Vec<[f64; 3]>>,
    /// The desired formation at its best fit over the last formation-phase positions.
    ghost: Vec<[f64; 3]>,
    formation_start_s: Option<f64>,
    landing_start_s: Option<f64>,
    collision_m: f64,
    converged: f64,
    t_end: f64,
}

impl Series {
    fn from(rec: &Recording) -> Series {
        let t = |ws: &WorldState| ws.t_ns as f64 * 1e-9;
        let n = rec.states.iter().map(|s| s.vehicles.len()).max().unwrap_or(0);
        let mut tracks = vec![Vec::new(); n];
        let (mut error, mut separation) = (Vec::new(), Vec::new());
        let (mut formation_start_s, mut landing_start_s) = (None, None);
        let mut last_formation: Option<&WorldState> = None;
        for ws in &rec.states {
            let pos: Vec<[f64; 3]> = ws.vehicles.iter().map(|v| v.pos).collect();
            for v in &ws.vehicles {
                if let Some(tr) = tracks.get_mut(v.id as usize) {
                    tr.push(v.pos);
                }
            }
            separation.push((t(ws), min_separation(&pos)));
            match ws.phase {
                Phase::TakeOff | Phase::Formation => error.push((t(ws), ws.formation_error)),
                Phase::Landing | Phase::Done => {
                    landing_start_s.get_or_insert(t(ws));
                }
                Phase::Waiting => {}
            }
            if ws.phase == Phase::Formation {
                formation_start_s.get_or_insert(t(ws));
                last_formation = Some(ws);
            }
        }
        let mission = rec.mission.clone();
        let ghost = match (&mission, last_formation) {
            (Some(m), Some(ws)) => {
                let pos: Vec<[f64; 3]> = ws.vehicles.iter().map(|v| v.pos).collect();
                Placement::fit(&pos, &m.points)
                    .map(|f| m.points.iter().map(|d| f.apply(d)).collect())
                    .unwrap_or_default()
            }
            _ => vec![],
        };
        Series {
            error,
            separation: separation.into_iter().filter(|(_, d)| d.is_finite()).collect(),
            tracks,
            ghost,
            formation_start_s,
            landing_start_s,
            collision_m: mission.as_ref().map_or(0.2, |m| m.collision_threshold_m),
            converged: mission.as_ref().map_or(0.01, |m| m.converged_threshold),
            t_end: rec.states.last().map_or(1.0, t).max(1e-3),
        }
    }
}

fn caption<'a>(text: bool) -> impl Fn(&'a str) -> Option<(&'a str, (&'static str, u32))> {
    move |s| text.then_some((s, (FONT, 26)))
}

fn phase_lines<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, impl CoordTranslate<From = (f64, f64)>>,
    s: &Series,
    y: (f64, f64),
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    for t in [s.formation_start_s, s.landing_start_s].into_iter().flatten() {
        chart.draw_series(DashedLineSeries::new(
            vec![(t, y.0), (t, y.1)],
            6,
            4,
            BLACK.mix(0.35).stroke_width(1),
        ))?;
    }
    Ok(())
}

fn formation_error(s: &Series, path: &Path, text: bool) -> DrawResult {
    let root = BitMapBackend::new(path, (1000, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let floor = 1e-5;
    let vals = s.error.iter().map(|p| p.1.max(floor));
    let lo = vals.clone().fold(s.converged, f64::min) / 2.0;
    let hi = vals.fold(s.converged, f64::max) * 2.0;
    let mut b = ChartBuilder::on(&root);
    b.margin(16).x_label_area_size(48).y_label_area_size(80);
    if let Some((c, f)) = caption(text)("Formation error (after best translation and rotation about z)") {
        b.caption(c, f);
    }
    let mut chart = b.build_cartesian_2d(0f64..s.t_end, (lo..hi).log_scale())?;
    mesh(
        &mut chart,
        text,
        "mission time (s)",
        "formation error (RMS / spread)",
    )?;
    phase_lines(&mut chart, s, (lo, hi))?;
    chart
        .draw_series(DashedLineSeries::new(
            vec![(0.0, s.converged), (s.t_end, s.converged)],
            8,
            5,
            GREEN.stroke_width(2),
        ))?
        .label(format!("converged below {:.1}%", s.converged * 100.0))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], GREEN.stroke_width(2)));
    chart
        .draw_series(LineSeries::new(
            s.error.iter().map(|&(t, e)| (t, e.max(floor))),
            BLUE.stroke_width(2),
        ))?
        .label("formation error")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], BLUE.stroke_width(2)));
    legend(&mut chart, text)?;
    root.present()?;
    Ok(())
}

fn separation(s: &Series, path: &Path, text: bool) -> DrawResult {
    let root = BitMapBackend::new(path, (1000, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let hi = s.separation.iter().map(|p| p.1).fold(s.collision_m, f64::max) * 1.1;
    let mut b = ChartBuilder::on(&root);
    b.margin(16).x_label_area_size(48).y_label_area_size(80);
    if let Some((c, f)) = caption(text)("Smallest distance between two vehicles") {
        b.caption(c, f);
    }
    let mut chart = b.build_cartesian_2d(0f64..s.t_end, 0f64..hi)?;
    mesh(
        &mut chart,
        text,
        "mission time (s)",
        "minimum pairwise separation (m)",
    )?;
    phase_lines(&mut chart, s, (0.0, hi))?;
    chart
        .draw_series(DashedLineSeries::new(
            vec![(0.0, s.collision_m), (s.t_end, s.collision_m)],
            8,
            5,
            RED.stroke_width(2),
        ))?
        .label(format!("collision threshold 2r = {:.2} m", s.collision_m))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], RED.stroke_width(2)));
    chart
        .draw_series(LineSeries::new(
            s.separation.iter().copied(),
            BLUE.stroke_width(2),
        ))?
        .label("minimum separation")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], BLUE.stroke_width(2)));
    legend(&mut chart, text)?;
    root.present()?;
    Ok(())
}

#[derive(Clone, Copy)]
enum View {
    Top,
    Side,
}

fn trajectories(s: &Series, path: &Path, text: bool, view: View) -> DrawResult {
    let (ax, name, ydesc) = match view {
        View::Top => (1, "Trajectories, top view (x-y)", "y (m)"),
        View::Side => (2, "Trajectories, side view (x-z)", "z (m)"),
    };
    let xy = |p: &[f64; 3]| (p[0], p[ax]);
    let (span, cx, cy) = square_around(s.tracks.iter().flatten().chain(&s.ghost).map(xy));
    let (ylo, yhi) = match view {
        // The ground is at z = 0: show it.
        View::Side => ((cy - span / 2.0).min(-0.05), (cy - span / 2.0).min(-0.05) + span),
        View::Top => (cy - span / 2.0, cy + span / 2.0),
    };
    let root = BitMapBackend::new(path, (860, 860)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut b = ChartBuilder::on(&root);
    b.margin(16).x_label_area_size(48).y_label_area_size(64);
    if let Some((c, f)) = caption(text)(name) {
        b.caption(c, f);
    }
    let mut chart = b.build_cartesian_2d(cx - span / 2.0..cx + span / 2.0, ylo..yhi)?;
    mesh(&mut chart, text, "x (m)", ydesc)?;
    if matches!(view, View::Side) {
        chart.draw_series(LineSeries::new(
            vec![(cx - span, 0.0), (cx + span, 0.0)],
            BLACK.mix(0.5).stroke_width(1),
        ))?;
    }
    for (i, tr) in s.tracks.iter().enumerate() {
        let (Some(first), Some(last)) = (tr.first(), tr.last()) else {
            continue;
        };
        let c = Palette99::pick(i).mix(1.0);
        chart
            .draw_series(LineSeries::new(tr.iter().map(xy), c.stroke_width(2)))?
            .label(format!("vehicle {i}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(2)));
        chart.draw_series(std::iter::once(Circle::new(xy(first), 6, c.filled())))?;
        chart.draw_series(std::iter::once(Cross::new(xy(last), 7, c.stroke_width(3))))?;
    }
    if !s.ghost.is_empty() {
        let g = GREEN.mix(0.8);
        chart
            .draw_series(s.ghost.iter().map(|p| Circle::new(xy(p), 9, g.stroke_width(2))))?
            .label("desired formation (best fit, end of formation phase)")
            .legend(move |(x, y)| Circle::new((x + 12, y), 6, g.stroke_width(2)));
    }
    if text {
        // Marker key: filled dot = start, cross = end.
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
            .label("start: dot, end: cross")
            .legend(|(x, y)| Circle::new((x + 12, y), 5, BLACK.filled()));
    }
    legend(&mut chart, text)?;
    root.present()?;
    Ok(())
}

/// A square view around `points` (equal scales on both axes, at least 0.5 m wide, with a
/// margin): its side and centre.
fn square_around(points: impl Iterator<Item = (f64, f64)>) -> (f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in points {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let span = (x1 - x0).max(y1 - y0).max(0.5) * 1.15;
    (span, (x0 + x1) / 2.0, (y0 + y1) / 2.0)
}

fn mesh<DB: DrawingBackend, X, Y>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<X, Y>>,
    text: bool,
    x: &str,
    y: &str,
) -> DrawResult
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
    DB::ErrorType: 'static,
{
    if text {
        chart
            .configure_mesh()
            .light_line_style(BLACK.mix(0.06))
            .x_desc(x)
            .y_desc(y)
            .label_style((FONT, 16))
            .axis_desc_style((FONT, 18))
            .draw()?;
    } else {
        // plotters' mesh measures text even with no labels: without a font, just a frame.
        let area = chart.plotting_area();
        let (w, h) = area.dim_in_pixel();
        area.strip_coord_spec().draw(&Rectangle::new(
            [(0, 0), (w as i32 - 1, h as i32 - 1)],
            BLACK.stroke_width(1),
        ))?;
    }
    Ok(())
}

fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    text: bool,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    if text {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FONT, 15))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.4))
            .draw()?;
    }
    Ok(())
}

/// The file [`render_maneuvers`] writes into `plots/`.
pub const MANEUVERS_FILE: &str = "maneuvers_top.png";

/// One row of `maneuvers.csv` (sim-world's outputs): the vehicles' centroid, and the
/// commanded centroid while a maneuver placed it.
struct ManeuverRow {
    maneuver: Option<u32>,
    reference: Option<(f64, f64)>,
    centroid: (f64, f64),
}

fn parse_maneuvers(csv: &str) -> anyhow::Result<Vec<ManeuverRow>> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .ok_or_else(|| anyhow!("maneuvers.csv has no column `{name}`"))
    };
    let (m, rx, ry, x, y) = (
        col("maneuver")?,
        col("ref_x")?,
        col("ref_y")?,
        col("x")?,
        col("y")?,
    );
    let mut rows = Vec::new();
    for (k, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        let num = |i: usize| -> anyhow::Result<Option<f64>> {
            match f.get(i).map(|s| s.trim()) {
                None | Some("") => Ok(None),
                Some(s) => s
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .map(Some)
                    .ok_or_else(|| anyhow!("maneuvers.csv line {}: `{s}` is not a number", k + 2)),
            }
        };
        let (Some(cx), Some(cy)) = (num(x)?, num(y)?) else {
            anyhow::bail!("maneuvers.csv line {}: no centroid", k + 2);
        };
        rows.push(ManeuverRow {
            maneuver: num(m)?.map(|v| v as u32),
            reference: num(rx)?.zip(num(ry)?),
            centroid: (cx, cy),
        });
    }
    if rows.is_empty() {
        anyhow::bail!("maneuvers.csv holds no samples");
    }
    Ok(rows)
}

/// Top view of a run's maneuvers from its `maneuvers.csv`: the commanded centroid (the
/// operator's reference, dashed) against the vehicles' centroid, with each maneuver's start
/// marked. Written to `dir/plots/maneuvers_top.png`.
pub fn render_maneuvers(csv: &str, dir: &Path) -> anyhow::Result<PathBuf> {
    let rows = parse_maneuvers(csv)?;
    let out = dir.join(PLOTS_DIR);
    std::fs::create_dir_all(&out).map_err(|e| anyhow!("creating {}: {e}", out.display()))?;
    let path = out.join(MANEUVERS_FILE);
    draw_maneuvers(&rows, &path, fonts()).map_err(|e| anyhow!("drawing {}: {e}", path.display()))?;
    Ok(path)
}

fn draw_maneuvers(rows: &[ManeuverRow], path: &Path, text: bool) -> DrawResult {
    let (span, cx, cy) = square_around(
        rows.iter()
            .flat_map(|r| std::iter::once(r.centroid).chain(r.reference)),
    );
    let root = BitMapBackend::new(path, (860, 860)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut b = ChartBuilder::on(&root);
    b.margin(16).x_label_area_size(48).y_label_area_size(64);
    if let Some((c, f)) = caption(text)("Maneuvers, top view: commanded vs flown centroid") {
        b.caption(c, f);
    }
    let mut chart =
        b.build_cartesian_2d(cx - span / 2.0..cx + span / 2.0, cy - span / 2.0..cy + span / 2.0)?;
    mesh(&mut chart, text, "x (m)", "y (m)")?;
    let flown = BLUE.mix(0.9);
    chart
        .draw_series(LineSeries::new(
            rows.iter().map(|r| r.centroid),
            flown.stroke_width(2),
        ))?
        .label("vehicles' centroid")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], flown.stroke_width(2)));
    // The reference exists only while a maneuver placed it: draw each stretch alone.
    let commanded = RED.mix(0.8);
    let mut stretch: Vec<(f64, f64)> = Vec::new();
    let mut labelled = false;
    for r in rows.iter().map(|r| r.reference).chain(std::iter::once(None)) {
        match r {
            Some(p) => stretch.push(p),
            None if !stretch.is_empty() => {
                let dashes: Vec<Vec<(f64, f64)>> = stretch.chunks(6).step_by(2).map(|c| c.to_vec()).collect();
                let s = chart.draw_series(
                    dashes
                        .into_iter()
                        .map(|d| PathElement::new(d, commanded.stroke_width(3))),
                )?;
                if !labelled {
                    s.label("commanded centroid").legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 10, y)], commanded.stroke_width(3))
                    });
                    labelled = true;
                }
                stretch.clear();
            }
            None => {}
        }
    }
    let mut last: Option<u32> = None;
    for r in rows {
        if r.maneuver.is_some() && r.maneuver != last {
            chart.draw_series(std::iter::once(TriangleMarker::new(
                r.centroid,
                9,
                BLACK.filled(),
            )))?;
        }
        last = r.maneuver;
    }
    if text {
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
            .label("a maneuver starts")
            .legend(|(x, y)| TriangleMarker::new((x + 12, y), 6, BLACK.filled()));
    }
    legend(&mut chart, text)?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use skein_protocol::VehicleState;

    #[test]
    fn the_maneuver_plot_draws_the_commanded_and_flown_centroids() {
        // The header sim-world writes; the reference only while a maneuver placed it.
        let mut csv = String::from(
            "t_s,maneuver,formation,scale,ref_x,ref_y,ref_z,ref_yaw_deg,x,y,z,formation_error\n",
        );
        for k in 0..100 {
            let t = k as f64 * 0.1;
            let (m, r) = if (20..80).contains(&k) {
                let x = (t - 2.0) * 0.2;
                ("0".to_owned(), format!("{x:.5},0.00000,1.00000"))
            } else {
                (String::new(), ",,".to_owned())
            };
            let x = ((t - 2.2) * 0.2).clamp(0.0, 1.2);
            csv.push_str(&format!(
                "{t:.3},{m},0,1.00000,{r},,{x:.5},0.01000,1.00000,0.001\n"
            ));
        }
        let dir = std::env::temp_dir().join(format!("skein-maneuver-plot-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let p = render_maneuvers(&csv, &dir).unwrap();
        assert_eq!(p, dir.join(PLOTS_DIR).join(MANEUVERS_FILE));
        let png = std::fs::read(&p).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        let rows = parse_maneuvers(&csv).unwrap();
        assert_eq!(rows.iter().filter(|r| r.reference.is_some()).count(), 60);
        assert_eq!(rows[20].maneuver, Some(0));
        // A broken file says where.
        let bad = csv.replace("0.01000", "nan");
        let e = render_maneuvers(&bad, &dir).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("not a number"), "{e}");
        assert!(render_maneuvers("t_s,x\n", &dir)
            .unwrap_err()
            .to_string()
            .contains("no column"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn fake() -> Recording {
        let mut states = Vec::new();
        for k in 0..200u64 {
            let t = k as f64 * 0.1;
            let phase = match k {
                0..=9 => Phase::TakeOff,
                10..=179 => Phase::Formation,
                _ => Phase::Landing,
            };
            let vehicles = (0..5)
                .map(|i| {
                    let a = i as f64 + 0.05 * t;
                    VehicleState {
                        id: i,
                        pos: [a.cos(), a.sin(), (0.07 * k as f64).min(0.7)],
                        vel: [0.0; 3],
                        yaw: 0.0,
                        flags: 0,
                        cmd_flags: 0,
                    }
                })
                .collect();
            states.push(WorldState {
                step: k,
                t_ns: (t * 1e9) as u64,
                phase,
                formation_error: 0.5 * (-0.3 * t).exp(),
                vehicles,
                operator_seq: 0,
                operator_refused: 0,
                maneuvers_done: 0,
                commanded: vec![],
                maneuvers_started: 0,
            });
        }
        Recording {
            channels: Default::default(),
            mission: Some(crate::record::MissionInfo::example()),
            states,
            truncated: None,
        }
    }

    #[test]
    fn draws_with_and_without_text() {
        let rec = fake();
        assert!(fonts(), "the embedded font loads");
        for text in [false, true] {
            let dir = std::env::temp_dir().join(format!("skein-plots-{}-{text}", std::process::id()));
            let files = render_with(&rec, &dir, text).unwrap();
            for f in files {
                let bytes = std::fs::read(&f).unwrap();
                assert_eq!(&bytes[1..4], b"PNG", "{}", f.display());
            }
            let _ = std::fs::remove_dir_all(&dir);
        }
        let s = Series::from(&rec);
        assert_eq!(s.error.len(), 180, "take-off and formation only");
        assert_eq!(s.formation_start_s, Some(1.0));
        assert_eq!(s.ghost.len(), 5);
    }
}
