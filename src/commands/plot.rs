//! Every plot urcan writes (`urcan demo`, `urcan sim --plot`), in one style and in SVG or PNG.
//!
//! One row per run, four panels:
//! 1. joint motion q − q(0) of all six joints, actual (solid, one colour per joint) with the
//!    reference over it (dashed black);
//! 2. joint tracking error q − q_ref per joint, mrad;
//! 3. the tool's Cartesian path projected into the path's own plane, reference (dashed) and
//!    actual, the actual's deviation from the reference magnified by a stated factor (at 1:1
//!    the two curves are one line: the error is a few tenths of a millimetre on a 0.2 m path);
//! 4. the Cartesian error ‖p − p_ref‖ along the path, mm.
//!
//! Runs of the same path share the error panels' scales and the magnification, so that rows
//! (`pd` and `sp` on the circle, say) compare at a glance. Every panel carries a key of which
//! line is which, and axis titles with units.
//!
//! Text in PNGs is drawn from DejaVu Sans embedded in the binary (the `dejavu` crate, through
//! plotters' pure-Rust `ab_glyph` text), so a PNG has its labels on a machine without any system
//! font or fontconfig. SVGs name the `sans-serif` family and leave the fonts to the viewer.

use crate::harness::sim::{PathKind, SeriesPoint, SimReport};
use crate::model::Arm;
use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use std::path::Path;

/// The one style of urcan's plots.
pub(crate) mod style {
    use plotters::style::RGBColor;

    /// One colour per joint, J1..J6 (Okabe–Ito: distinguishable with colour-vision deficiency).
    pub const JOINTS: [RGBColor; 6] = [
        RGBColor(0, 114, 178),
        RGBColor(213, 94, 0),
        RGBColor(0, 158, 115),
        RGBColor(204, 121, 167),
        RGBColor(230, 159, 0),
        RGBColor(86, 180, 233),
    ];
    /// The actual (measured) Cartesian path and its error.
    pub const ACTUAL: RGBColor = RGBColor(0, 114, 178);
    /// The Cartesian error.
    pub const ERROR: RGBColor = RGBColor(213, 94, 0);
    /// References: dashed, in this colour.
    pub const REFERENCE: RGBColor = RGBColor(0, 0, 0);
    /// Font family of all text.
    pub const FONT: &str = "sans-serif";
    /// Panel title, axis title, tick label and key text sizes, px.
    pub const TITLE: u32 = 19;
    /// Axis titles.
    pub const AXIS: u32 = 15;
    /// Tick labels.
    pub const TICK: u32 = 13;
    /// Key entries.
    pub const KEY: u32 = 14;
    /// One panel, px.
    pub const PANEL: (u32, u32) = (540, 400);
    /// Height of the key strip above each chart, px.
    pub const KEY_HEIGHT: u32 = 26;
    /// Dash and gap of reference lines, px.
    pub const DASH: (u32, u32) = (7, 4);
    /// At most this many points per drawn line (min/max per bucket keeps the peaks).
    pub const MAX_POINTS: usize = 1200;
}

/// Output format, from the file name: `.png` is PNG, anything else SVG.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Format {
    /// Scalable vector graphics.
    Svg,
    /// Portable network graphics (8-bit RGB).
    Png,
}

impl Format {
    /// The format a path's extension asks for.
    pub fn of(path: &Path) -> Self {
        match path.extension().and_then(|e| e.to_str()) {
            Some(e) if e.eq_ignore_ascii_case("png") => Format::Png,
            _ => Format::Svg,
        }
    }
}

/// Draws with `$draw` (a closure of the drawing area, generic over the backend, so a macro)
/// on an SVG or a PNG backend by `$path`'s extension, and writes the file; errors name it.
macro_rules! render {
    ($path:expr, $size:expr, |$root:ident| $draw:expr) => {{
        let path: &Path = $path;
        let fail = |e: String| format!("plotting {}: {e}", path.display());
        match Format::of(path) {
            Format::Svg => {
                let $root = SVGBackend::new(path, $size).into_drawing_area();
                $draw.map_err(fail)?;
                $root.present().map_err(|e| fail(e.to_string()))
            }
            Format::Png => {
                let $root = BitMapBackend::new(path, $size).into_drawing_area();
                $draw.map_err(fail)?;
                $root.present().map_err(|e| fail(e.to_string()))
            }
        }
    }};
}

/// Registers the embedded font for plotters' text (once per process). Without it, plotters'
/// `ab_glyph` text has no font and every chart with text fails to draw.
pub(crate) fn register_fonts() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // DejaVu Sans is a valid TrueType font: registration cannot fail.
        let _ =
            plotters::style::register_font(style::FONT, FontStyle::Normal, dejavu::sans::regular());
        let _ = plotters::style::register_font(style::FONT, FontStyle::Bold, dejavu::sans::bold());
    });
}

/// Size in pixels of the tracking figure for `rows` runs.
pub(crate) fn tracking_size(rows: usize) -> (u32, u32) {
    (4 * style::PANEL.0, style::PANEL.1 * rows.max(1) as u32)
}

/// Writes the tracking figure of `reports` to `path`, as PNG or SVG by its extension.
pub fn tracking_plot(path: &Path, reports: &[&SimReport]) -> Result<(), String> {
    register_fonts();
    render!(path, tracking_size(reports.len()), |root| draw_tracking(
        &root, reports
    ))
}

/// Writes the jog figure of `urcan demo` (PNG or SVG by extension): the TCP's travel from its
/// start along base x, y, z (true arm, mm) and its speed (commanded and true, mm/s) against
/// time, with the speed limit drawn, for a jog script's `series` on the arm `arm`.
pub fn jog_plot(
    path: &Path,
    arm: &Arm,
    series: &[crate::harness::script::Sample],
    speed_limit: f64,
) -> Result<(), String> {
    register_fonts();
    render!(path, (2 * style::PANEL.0, style::PANEL.1), |root| draw_jog(
        &root,
        arm,
        series,
        speed_limit
    ))
}

fn draw_jog<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    arm: &Arm,
    s: &[crate::harness::script::Sample],
    speed_limit: f64,
) -> Result<(), String> {
    root.fill(&WHITE).map_err(err)?;
    let panels = root.split_evenly((1, 2));
    let Some(first) = s.first() else {
        return panels[0]
            .draw(&Text::new(
                "jog: no samples".to_string(),
                (20, 40),
                (style::FONT, style::TITLE),
            ))
            .map_err(err);
    };
    let t = first.t..s.last().map_or(first.t + 1.0, |x| x.t.max(first.t + 1e-3));
    let p0 = arm.fk(&first.q_true).translation;
    let travel: Vec<[f64; 3]> = s
        .iter()
        .map(|x| {
            let d = (arm.fk(&x.q_true).translation - p0) * 1e3;
            [d[0], d[1], d[2]]
        })
        .collect();
    let (lo, hi) = travel
        .iter()
        .flatten()
        .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
    let (key, area) = key_and_chart(&panels[0]);
    let axes = ["base x", "base y", "base z"];
    draw_key(
        &key,
        &(0..3)
            .map(|k| KeyEntry::solid(axes[k], style::JOINTS[k], 2))
            .collect::<Vec<_>>(),
    )?;
    let mut c = chart(
        &area,
        "jog: TCP travel from the start (true arm)",
        t.clone(),
        padded(lo, hi, 0.08, 1.0),
    )?;
    mesh(&mut c, "t (s)", "travel (mm)")?;
    for k in 0..3 {
        let pts: Vec<(f64, f64)> = s.iter().zip(&travel).map(|(x, d)| (x.t, d[k])).collect();
        c.draw_series(LineSeries::new(
            thin(&pts, style::MAX_POINTS),
            style::JOINTS[k].stroke_width(2),
        ))
        .map_err(err)?;
    }
    let (key, area) = key_and_chart(&panels[1]);
    draw_key(
        &key,
        &[
            KeyEntry::solid("true", style::ACTUAL, 2),
            KeyEntry::dashed("commanded", style::REFERENCE),
            KeyEntry::solid("limit", style::ERROR, 1),
        ],
    )?;
    let top = s
        .iter()
        .map(|x| x.tcp_speed_true.max(x.tcp_speed_ref))
        .fold(speed_limit, f64::max)
        * 1e3;
    let mut c = chart(&area, "jog: TCP speed", t.clone(), 0.0..top * 1.1)?;
    mesh(&mut c, "t (s)", "speed (mm/s)")?;
    let tr: Vec<(f64, f64)> = s.iter().map(|x| (x.t, x.tcp_speed_true * 1e3)).collect();
    c.draw_series(LineSeries::new(
        thin(&tr, style::MAX_POINTS),
        style::ACTUAL.stroke_width(2),
    ))
    .map_err(err)?;
    let rf: Vec<(f64, f64)> = s.iter().map(|x| (x.t, x.tcp_speed_ref * 1e3)).collect();
    c.draw_series(DashedLineSeries::new(
        thin(&rf, style::MAX_POINTS),
        style::DASH.0,
        style::DASH.1,
        style::REFERENCE.stroke_width(1),
    ))
    .map_err(err)?;
    c.draw_series(LineSeries::new(
        [(t.start, speed_limit * 1e3), (t.end, speed_limit * 1e3)],
        style::ERROR.stroke_width(1),
    ))
    .map_err(err)?;
    Ok(())
}

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// At most `max` points of `pts` (in order), keeping each bucket's minimum and maximum so that
/// error peaks survive the thinning.
pub fn thin(pts: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    if pts.len() <= max || max < 4 {
        return pts.to_vec();
    }
    let buckets = max / 2;
    let per = pts.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(2 * buckets + 1);
    for chunk in pts.chunks(per) {
        let (mut lo, mut hi) = (0, 0);
        for (i, p) in chunk.iter().enumerate() {
            if p.1 < chunk[lo].1 {
                lo = i;
            }
            if p.1 > chunk[hi].1 {
                hi = i;
            }
        }
        let (a, b) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        out.push(chunk[a]);
        if b != a {
            out.push(chunk[b]);
        }
    }
    out
}

/// The plane a Cartesian path lies in, for drawing it flat: centre, two in-plane unit axes and
/// their names (`y`, `z` when they are base axes, `u`, `v` otherwise).
#[derive(Debug, Clone)]
pub struct PathPlane {
    /// Centre of the path's bounding box in the plane, m (base frame).
    pub centre: Vector3<f64>,
    /// First in-plane axis (horizontal in the plot).
    pub u: Vector3<f64>,
    /// Second in-plane axis (vertical in the plot).
    pub v: Vector3<f64>,
    /// Axis names.
    pub names: (String, String),
}

impl PathPlane {
    /// The best-fit plane of `points` (least squares: its normal is the direction of least
    /// spread). In-plane axes are the base axes closest to the plane, so urcan's demo paths (in
    /// the base y–z plane) are drawn against y and z. A straight line or a point gets the
    /// base axes it spreads most along.
    pub fn fit(points: &[Vector3<f64>]) -> Self {
        let n = points.len().max(1) as f64;
        let mean = points.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
        let mut cov = Matrix3::zeros();
        for p in points {
            let d = p - mean;
            cov += d * d.transpose();
        }
        let eig = SymmetricEigen::new(cov / n);
        let k = eig.eigenvalues.imin();
        let normal = eig.eigenvectors.column(k).into_owned();
        let base = [Vector3::x(), Vector3::y(), Vector3::z()];
        let names = ["x", "y", "z"];
        // In-plane length of each base axis' projection; the two longest span the plot.
        let mut order: Vec<(usize, f64)> = (0..3)
            .map(|i| (i, (base[i] - normal * normal.dot(&base[i])).norm()))
            .collect();
        order.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        let (i, j) = {
            let (a, b) = (order[0].0, order[1].0);
            (a.min(b), a.max(b))
        };
        let u = (base[i] - normal * normal.dot(&base[i])).normalize();
        let vj = base[j] - normal * normal.dot(&base[j]);
        let v = (vj - u * u.dot(&vj)).normalize();
        let exact = |a: &Vector3<f64>, e: usize| a.dot(&base[e]).abs() > 0.999;
        let names = (
            if exact(&u, i) { names[i] } else { "u" }.to_string(),
            if exact(&v, j) { names[j] } else { "v" }.to_string(),
        );
        let proj: Vec<(f64, f64)> = points
            .iter()
            .map(|p| ((p - mean).dot(&u), (p - mean).dot(&v)))
            .collect();
        let (ulo, uhi, vlo, vhi) = proj.iter().fold(
            (f64::MAX, f64::MIN, f64::MAX, f64::MIN),
            |(a, b, c, d), p| (a.min(p.0), b.max(p.0), c.min(p.1), d.max(p.1)),
        );
        let centre = if proj.is_empty() {
            mean
        } else {
            mean + u * (ulo + uhi) / 2.0 + v * (vlo + vhi) / 2.0
        };
        Self {
            centre,
            u,
            v,
            names,
        }
    }

    /// `p` in the plane's coordinates, mm from its centre.
    pub fn project(&self, p: &Vector3<f64>) -> (f64, f64) {
        let d = p - self.centre;
        (d.dot(&self.u) * 1e3, d.dot(&self.v) * 1e3)
    }
}

/// The largest of 1, 2, 5 × 10ⁿ (n ≥ 0) not above `x`, and 1 below 1.
pub(crate) fn nice_factor(x: f64) -> f64 {
    if !x.is_finite() || x <= 1.0 {
        return 1.0;
    }
    let p = 10f64.powf(x.log10().floor());
    [5.0, 2.0, 1.0]
        .into_iter()
        .map(|m| m * p)
        .find(|v| *v <= x)
        .unwrap_or(p)
}

/// Scales shared by the runs of one path.
#[derive(Debug, Clone)]
struct Shared {
    joint_err_mrad: (f64, f64),
    cart_err_mm: f64,
    magnify: f64,
    t_max: f64,
}

fn v3(a: &[f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

fn shared_scales(reports: &[&SimReport], path: PathKind) -> Shared {
    let same: Vec<&SimReport> = reports
        .iter()
        .copied()
        .filter(|r| r.trajectory == path)
        .collect();
    let pts = || same.iter().flat_map(|r| r.series.iter());
    let (lo, hi) = pts()
        .flat_map(|p| (0..6).map(move |j| (p.q[j] - p.q_ref[j]) * 1e3))
        .fold((0.0f64, 0.0f64), |(a, b), e| (a.min(e), b.max(e)));
    let cart = pts()
        .map(|p| (v3(&p.p) - v3(&p.p_ref)).norm() * 1e3)
        .fold(0.0f64, f64::max);
    let extent = {
        let refs: Vec<Vector3<f64>> = pts().map(|p| v3(&p.p_ref)).collect();
        let (a, b) = refs.iter().fold(
            (Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN)),
            |(a, b), p| (a.inf(p), b.sup(p)),
        );
        if refs.is_empty() {
            0.0
        } else {
            (b - a).max() * 1e3
        }
    };
    // The largest deviation drawn at about 8 % of the path's size.
    let magnify = if cart > 0.0 {
        nice_factor(0.08 * extent / cart)
    } else {
        1.0
    };
    Shared {
        joint_err_mrad: (lo, hi),
        cart_err_mm: cart,
        magnify,
        t_max: pts().map(|p| p.t).fold(0.0, f64::max),
    }
}

fn padded(lo: f64, hi: f64, frac: f64, min_span: f64) -> std::ops::Range<f64> {
    let span = (hi - lo).max(min_span);
    let mid = (hi + lo) / 2.0;
    let half = span / 2.0 * (1.0 + frac);
    (mid - half)..(mid + half)
}

/// One entry of a panel's key.
struct KeyEntry {
    text: String,
    colour: RGBColor,
    width: u32,
    dashed: bool,
}

impl KeyEntry {
    fn solid(text: impl Into<String>, colour: RGBColor, width: u32) -> Self {
        Self {
            text: text.into(),
            colour,
            width,
            dashed: false,
        }
    }

    fn dashed(text: impl Into<String>, colour: RGBColor) -> Self {
        Self {
            text: text.into(),
            colour,
            width: 1,
            dashed: true,
        }
    }
}

/// The key: a strip of short line samples with their names, left to right, above the chart
/// (inside the chart a key would hide data).
fn draw_key<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[KeyEntry],
) -> Result<(), String> {
    let font = (style::FONT, style::KEY).into_font().color(&BLACK);
    let y = (style::KEY_HEIGHT / 2) as i32;
    let mut x = 64i32;
    for e in entries {
        let st = ShapeStyle::from(&e.colour).stroke_width(e.width);
        if e.dashed {
            area.draw(&DashedPathElement::new(
                vec![(x, y), (x + 26, y)],
                style::DASH.0,
                style::DASH.1,
                st,
            ))
            .map_err(err)?;
        } else {
            area.draw(&PathElement::new(vec![(x, y), (x + 26, y)], st))
                .map_err(err)?;
        }
        x += 31;
        let w = area.estimate_text_size(&e.text, &font).map_err(err)?.0 as i32;
        area.draw(&Text::new(
            e.text.clone(),
            (x, y - style::KEY as i32 / 2),
            font.clone(),
        ))
        .map_err(err)?;
        x += w + 14;
    }
    Ok(())
}

fn joint_keys(with_reference: bool) -> Vec<KeyEntry> {
    let mut k: Vec<KeyEntry> = (0..6)
        .map(|j| KeyEntry::solid(format!("J{}", j + 1), style::JOINTS[j], 2))
        .collect();
    if with_reference {
        k.push(KeyEntry::dashed("reference", style::REFERENCE));
    }
    k
}

/// Splits a panel into its key strip and its chart area.
fn key_and_chart<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
) -> (DrawingArea<DB, Shift>, DrawingArea<DB, Shift>) {
    area.split_vertically(style::KEY_HEIGHT)
}

fn chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    title: &str,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
) -> Result<ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>, String> {
    ChartBuilder::on(area)
        .caption(title, (style::FONT, style::TITLE))
        .margin(10)
        .x_label_area_size(42)
        .y_label_area_size(62)
        .build_cartesian_2d(x, y)
        .map_err(err)
}

fn mesh<DB: DrawingBackend>(
    c: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    x_desc: &str,
    y_desc: &str,
) -> Result<(), String> {
    c.configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .axis_desc_style((style::FONT, style::AXIS))
        .label_style((style::FONT, style::TICK))
        .light_line_style(RGBColor(236, 236, 236))
        .bold_line_style(RGBColor(210, 210, 210))
        .draw()
        .map_err(err)
}

fn draw_tracking<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    reports: &[&SimReport],
) -> Result<(), String> {
    root.fill(&WHITE).map_err(err)?;
    let rows = root.split_evenly((reports.len().max(1), 4));
    for (k, r) in reports.iter().enumerate() {
        let s = &r.series;
        let name = format!(
            "{} / {}",
            r.controller,
            format!("{:?}", r.trajectory).to_lowercase()
        );
        if s.is_empty() {
            rows[4 * k]
                .draw(&Text::new(
                    format!("{name}: no samples (the run never reached its path)"),
                    (20, 40),
                    (style::FONT, style::TITLE),
                ))
                .map_err(err)?;
            continue;
        }
        let sh = shared_scales(reports, r.trajectory);
        let t = 0.0..sh.t_max.max(1e-3);
        joint_motion(&rows[4 * k], &name, s, t.clone())?;
        joint_error(&rows[4 * k + 1], &name, s, t.clone(), &sh)?;
        cartesian_path(&rows[4 * k + 2], &name, s, &sh)?;
        cartesian_error(&rows[4 * k + 3], &name, s, t, &sh)?;
    }
    Ok(())
}

fn joint_motion<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    name: &str,
    s: &[SeriesPoint],
    t: std::ops::Range<f64>,
) -> Result<(), String> {
    let (key, area) = key_and_chart(area);
    draw_key(&key, &joint_keys(true))?;
    let q0 = s[0].q_ref;
    let (lo, hi) = s
        .iter()
        .flat_map(|p| (0..6).flat_map(move |j| [p.q[j] - q0[j], p.q_ref[j] - q0[j]]))
        .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
    let mut c = chart(
        &area,
        &format!("{name}: joint motion"),
        t,
        padded(lo, hi, 0.08, 1e-3),
    )?;
    mesh(&mut c, "t (s)", "q - q(0) (rad)")?;
    for j in 0..6 {
        let act: Vec<(f64, f64)> = s.iter().map(|p| (p.t, p.q[j] - q0[j])).collect();
        c.draw_series(LineSeries::new(
            thin(&act, style::MAX_POINTS),
            style::JOINTS[j].stroke_width(2),
        ))
        .map_err(err)?;
    }
    for j in 0..6 {
        let rf: Vec<(f64, f64)> = s.iter().map(|p| (p.t, p.q_ref[j] - q0[j])).collect();
        c.draw_series(DashedLineSeries::new(
            thin(&rf, style::MAX_POINTS),
            style::DASH.0,
            style::DASH.1,
            style::REFERENCE.stroke_width(1),
        ))
        .map_err(err)?;
    }
    Ok(())
}

fn joint_error<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    name: &str,
    s: &[SeriesPoint],
    t: std::ops::Range<f64>,
    sh: &Shared,
) -> Result<(), String> {
    let (key, area) = key_and_chart(area);
    draw_key(&key, &joint_keys(false))?;
    let (lo, hi) = sh.joint_err_mrad;
    let mut c = chart(
        &area,
        &format!("{name}: joint tracking error"),
        t,
        padded(lo, hi, 0.08, 1e-3),
    )?;
    mesh(&mut c, "t (s)", "q - q_ref (mrad)")?;
    for j in 0..6 {
        let e: Vec<(f64, f64)> = s
            .iter()
            .map(|p| (p.t, (p.q[j] - p.q_ref[j]) * 1e3))
            .collect();
        c.draw_series(LineSeries::new(
            thin(&e, style::MAX_POINTS),
            style::JOINTS[j].stroke_width(1),
        ))
        .map_err(err)?;
    }
    Ok(())
}

fn cartesian_path<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    name: &str,
    s: &[SeriesPoint],
    sh: &Shared,
) -> Result<(), String> {
    let (key, area) = key_and_chart(area);
    let k = sh.magnify;
    let actual_text = if k > 1.0 {
        format!("actual, deviation x{k}")
    } else {
        "actual".to_string()
    };
    draw_key(
        &key,
        &[
            KeyEntry::dashed("reference", style::REFERENCE),
            KeyEntry::solid(actual_text, style::ACTUAL, 2),
        ],
    )?;
    let refs: Vec<Vector3<f64>> = s.iter().map(|p| v3(&p.p_ref)).collect();
    let plane = PathPlane::fit(&refs);
    let rf: Vec<(f64, f64)> = refs.iter().map(|p| plane.project(p)).collect();
    let act: Vec<(f64, f64)> = s
        .iter()
        .map(|p| {
            let (r, a) = (v3(&p.p_ref), v3(&p.p));
            plane.project(&(r + (a - r) * k))
        })
        .collect();
    // Equal scales on both axes (a circle stays round): the span of the wider axis, fitted to
    // the chart's aspect ratio.
    let (ulo, uhi, vlo, vhi) = rf.iter().chain(act.iter()).fold(
        (f64::MAX, f64::MIN, f64::MAX, f64::MIN),
        |(a, b, c, d), p| (a.min(p.0), b.max(p.0), c.min(p.1), d.max(p.1)),
    );
    let (w, h) = area.dim_in_pixel();
    let (pw, ph) = (
        (w as f64 - 62.0 - 20.0).max(1.0),
        (h as f64 - 42.0 - 20.0 - style::TITLE as f64 * 1.5).max(1.0),
    );
    let mm_per_px = ((uhi - ulo) / pw).max((vhi - vlo) / ph).max(1e-6) * 1.1;
    let (um, vm) = ((uhi + ulo) / 2.0, (vhi + vlo) / 2.0);
    let x = (um - mm_per_px * pw / 2.0)..(um + mm_per_px * pw / 2.0);
    let y = (vm - mm_per_px * ph / 2.0)..(vm + mm_per_px * ph / 2.0);
    let mut c = chart(&area, &format!("{name}: tool path in its plane"), x, y)?;
    mesh(
        &mut c,
        &format!("{} (mm, base frame, from path centre)", plane.names.0),
        &format!("{} (mm)", plane.names.1),
    )?;
    c.draw_series(LineSeries::new(
        thin_path(&act, style::MAX_POINTS),
        style::ACTUAL.stroke_width(2),
    ))
    .map_err(err)?;
    c.draw_series(DashedLineSeries::new(
        thin_path(&rf, style::MAX_POINTS),
        style::DASH.0,
        style::DASH.1,
        style::REFERENCE.stroke_width(1),
    ))
    .map_err(err)?;
    Ok(())
}

/// Every n-th point of a curve (a path in the plane has no "peaks" to keep), the last included.
fn thin_path(pts: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    if pts.len() <= max || max < 2 {
        return pts.to_vec();
    }
    let step = pts.len().div_ceil(max - 1);
    let mut out: Vec<(f64, f64)> = pts.iter().step_by(step).copied().collect();
    if let Some(last) = pts.last() {
        out.push(*last);
    }
    out
}

fn cartesian_error<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    name: &str,
    s: &[SeriesPoint],
    t: std::ops::Range<f64>,
    sh: &Shared,
) -> Result<(), String> {
    let (key, area) = key_and_chart(area);
    let e: Vec<(f64, f64)> = s
        .iter()
        .map(|p| (p.t, (v3(&p.p) - v3(&p.p_ref)).norm() * 1e3))
        .collect();
    let rms = (e.iter().map(|x| x.1 * x.1).sum::<f64>() / e.len().max(1) as f64).sqrt();
    draw_key(
        &key,
        &[KeyEntry::solid(
            format!("|p - p_ref| (RMS {rms:.3} mm)"),
            style::ERROR,
            1,
        )],
    )?;
    let mut c = chart(
        &area,
        &format!("{name}: Cartesian error along the path"),
        t,
        0.0..(sh.cart_err_mm * 1.08).max(1e-4),
    )?;
    mesh(&mut c, "t (s)", "tool position error (mm)")?;
    c.draw_series(LineSeries::new(
        thin(&e, style::MAX_POINTS),
        style::ERROR.stroke_width(1),
    ))
    .map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn format_from_extension() {
        assert_eq!(Format::of(Path::new("out/demo.png")), Format::Png);
        assert_eq!(Format::of(Path::new("x.PNG")), Format::Png);
        assert_eq!(Format::of(Path::new("out/demo.svg")), Format::Svg);
        assert_eq!(Format::of(Path::new("plot")), Format::Svg);
    }

    #[test]
    fn thinning_keeps_peaks_and_order() {
        let pts: Vec<(f64, f64)> = (0..10_000)
            .map(|i| (i as f64, if i == 4321 { 99.0 } else { (i % 7) as f64 }))
            .collect();
        let t = thin(&pts, 200);
        assert!(t.len() <= 201, "{}", t.len());
        assert!(t.iter().any(|p| p.1 == 99.0), "the peak survives");
        assert!(t.windows(2).all(|w| w[0].0 < w[1].0), "time order kept");
        assert_eq!(thin(&pts[..50], 200).len(), 50);
    }

    #[test]
    fn plane_of_a_yz_circle_is_y_and_z() {
        let c = Vector3::new(0.4, -0.1, 0.3);
        let pts: Vec<Vector3<f64>> = (0..100)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 100.0;
                c + Vector3::new(0.0, 0.1 * a.cos(), 0.1 * a.sin())
            })
            .collect();
        let pl = PathPlane::fit(&pts);
        assert_eq!(pl.names, ("y".to_string(), "z".to_string()));
        assert!((pl.centre - c).norm() < 1e-3, "{:?}", pl.centre);
        let (u, v) = pl.project(&(c + Vector3::new(0.0, 0.1, 0.0)));
        assert!((u.abs() - 100.0).abs() < 1e-6 && v.abs() < 1e-6, "{u} {v}");
        // A tilted plane gets generic axes, still orthonormal and in the plane.
        let tilt = nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), 0.5);
        let tilted: Vec<Vector3<f64>> = pts.iter().map(|p| tilt * (p - c) + c).collect();
        let pl = PathPlane::fit(&tilted);
        assert!((pl.u.dot(&pl.v)).abs() < 1e-9);
        for p in &tilted {
            let (u, v) = pl.project(p);
            let back = pl.centre + pl.u * u * 1e-3 + pl.v * v * 1e-3;
            assert!((back - p).norm() < 1e-9, "point off the fitted plane");
        }
    }

    #[test]
    fn magnification_is_a_round_number() {
        assert_eq!(nice_factor(0.3), 1.0);
        assert_eq!(nice_factor(1.0), 1.0);
        assert_eq!(nice_factor(3.0), 2.0);
        assert_eq!(nice_factor(7.9), 5.0);
        assert_eq!(nice_factor(64.0), 50.0);
        assert_eq!(nice_factor(199.0), 100.0);
        assert_eq!(nice_factor(f64::INFINITY), 1.0);
    }

    /// Text in a PNG comes from the embedded font: a caption drawn on a white bitmap darkens
    /// pixels (with no font, plotters' text would fail or draw nothing).
    #[test]
    fn png_text_renders_without_system_fonts() {
        register_fonts();
        let mut buf = vec![255u8; 300 * 60 * 3];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (300, 60)).into_drawing_area();
            root.draw(&Text::new("urcan J1 42 mm", (10, 10), (style::FONT, 24)))
                .unwrap();
            root.present().unwrap();
        }
        let dark = buf.chunks(3).filter(|p| p[0] < 128).count();
        assert!(dark > 100, "only {dark} dark pixels: no glyphs drawn");
    }
}
