//! Line and scatter figures written as PNG and SVG, for the session report and the latency
//! benchmark.
//!
//! Text is drawn with DejaVu Sans compiled into the binary (`assets/`, Bitstream Vera licence), so
//! a figure looks the same on a lab PC without fonts installed as on a desktop.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::prelude::*;

const FONT: &str = "dejavu-sans";
static REGISTER: Once = Once::new();

fn font_ready() {
    REGISTER.call_once(|| {
        // The bytes are the font shipped in this crate; parsing them cannot fail at run time
        // unless the file in the repository is damaged, which the tests would show.
        plotters::style::register_font(
            FONT,
            FontStyle::Normal,
            include_bytes!("../assets/DejaVuSans.ttf"),
        )
        .unwrap_or_else(|_| panic!("assets/DejaVuSans.ttf is not a valid font"));
    });
}

#[derive(Debug, thiserror::Error)]
#[error("cannot draw figure {path}: {message}")]
pub struct FigureError {
    pub path: PathBuf,
    pub message: String,
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mark {
    Line,
    Dots,
}

#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub mark: Mark,
}

impl Series {
    pub fn line(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: label.into(),
            points,
            mark: Mark::Line,
        }
    }

    pub fn dots(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: label.into(),
            points,
            mark: Mark::Dots,
        }
    }
}

/// The x axis of a panel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum XAxis {
    Linear,
    /// HdrHistogram's percentile axis: x is 1 / (1 - quantile), on a log scale, labelled in
    /// percent (90%, 99%, 99.9%, ...), so the tail gets as much room as the median.
    Percentile,
}

/// One plot area with its axes and series.
#[derive(Debug, Clone)]
pub struct Panel {
    pub x_label: String,
    pub y_label: String,
    pub x_axis: XAxis,
    /// A log y axis (values must be positive), for quantities spanning decades like latency.
    pub y_log: bool,
    pub series: Vec<Series>,
    /// Text in the upper left corner (for example a fit's R).
    pub note: Option<String>,
    /// Where the legend goes (where the data leaves room).
    pub legend: Corner,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Corner {
    UpperLeft,
    #[default]
    UpperRight,
    LowerRight,
}

impl Panel {
    pub fn new(x_label: impl Into<String>, y_label: impl Into<String>) -> Self {
        Self {
            x_label: x_label.into(),
            y_label: y_label.into(),
            x_axis: XAxis::Linear,
            y_log: false,
            series: Vec::new(),
            note: None,
            legend: Corner::default(),
        }
    }

    pub fn with(mut self, series: Series) -> Self {
        self.series.push(series);
        self
    }
}

/// A titled stack of panels sharing the width of the image.
#[derive(Debug, Clone)]
pub struct Figure {
    pub title: String,
    pub panels: Vec<Panel>,
}

const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(90, 90, 90),
];

/// Writes `<stem>.png` and `<stem>.svg`; returns both paths.
pub fn write(figure: &Figure, stem: &Path) -> Result<[PathBuf; 2], FigureError> {
    font_ready();
    let height = 120 + 330 * figure.panels.len().max(1) as u32;
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    let fail = |path: &Path| {
        let path = path.to_path_buf();
        move |e: Box<dyn std::error::Error>| FigureError {
            path,
            message: e.to_string(),
        }
    };
    {
        let root = BitMapBackend::new(&png, (1100, height)).into_drawing_area();
        draw(figure, &root).map_err(fail(&png))?;
        root.present().map_err(|e| fail(&png)(e.into()))?;
    }
    {
        let root = SVGBackend::new(&svg, (1100, height)).into_drawing_area();
        draw(figure, &root).map_err(fail(&svg))?;
        root.present().map_err(|e| fail(&svg)(e.into()))?;
    }
    Ok([png, svg])
}

fn draw<DB: DrawingBackend>(
    figure: &Figure,
    root: &DrawingArea<DB, Shift>,
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let root = root.titled(&figure.title, (FONT, 26))?;
    let areas = root.split_evenly((figure.panels.len().max(1), 1));
    for (panel, area) in figure.panels.iter().zip(&areas) {
        draw_panel(panel, area)?;
    }
    Ok(())
}

/// Bounds of the finite points, padded so no point sits on the frame.
fn bounds(panel: &Panel) -> ((f64, f64), (f64, f64)) {
    let finite = panel
        .series
        .iter()
        .flat_map(|s| &s.points)
        .filter(|(x, y)| x.is_finite() && y.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in finite {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        return ((0.0, 1.0), (0.0, 1.0));
    }
    let pad = |lo: f64, hi: f64| {
        let span = if hi > lo { hi - lo } else { lo.abs().max(1.0) };
        (lo - 0.05 * span, hi + 0.05 * span)
    };
    let x = if x1 > x0 { (x0, x1) } else { pad(x0, x1) };
    (x, pad(y0, y1))
}

fn draw_panel<DB: DrawingBackend>(
    panel: &Panel,
    area: &DrawingArea<DB, Shift>,
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    let ((x0, x1), (y0, y1)) = bounds(panel);
    let mut builder = ChartBuilder::on(area);
    builder
        .margin(12)
        .x_label_area_size(48)
        .y_label_area_size(80);
    let (y0, y1) = if panel.y_log {
        (y0.max(y1 * 1e-6).max(f64::MIN_POSITIVE), y1.max(y0 * 10.0))
    } else {
        (y0, y1)
    };
    let percentile = |v: &f64| percentile_label(*v);
    let decade = |v: &f64| number_label(*v);
    let x_lin = |v: &f64| axis_label(*v, x1 - x0);
    let y_lin = |v: &f64| axis_label(*v, y1 - y0);
    match (panel.x_axis, panel.y_log) {
        (XAxis::Linear, false) => {
            let mut c = builder.build_cartesian_2d(x0..x1, y0..y1)?;
            mesh(&mut c, panel, &x_lin, &y_lin)?;
            draw_series(&mut c, panel)
        }
        (XAxis::Linear, true) => {
            let mut c = builder.build_cartesian_2d(x0..x1, (y0..y1).log_scale())?;
            mesh(&mut c, panel, &x_lin, &decade)?;
            draw_series(&mut c, panel)
        }
        (XAxis::Percentile, false) => {
            let mut c = builder.build_cartesian_2d((1.0..x1.max(10.0)).log_scale(), y0..y1)?;
            mesh(&mut c, panel, &percentile, &y_lin)?;
            draw_series(&mut c, panel)
        }
        (XAxis::Percentile, true) => {
            let mut c = builder
                .build_cartesian_2d((1.0..x1.max(10.0)).log_scale(), (y0..y1).log_scale())?;
            mesh(&mut c, panel, &percentile, &decade)?;
            draw_series(&mut c, panel)
        }
    }
}

fn mesh<'a, DB, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    panel: &Panel,
    x_format: &dyn Fn(&f64) -> String,
    y_format: &dyn Fn(&f64) -> String,
) -> Result<(), Box<dyn std::error::Error>>
where
    DB: DrawingBackend + 'a,
    DB::ErrorType: 'static,
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .x_desc(panel.x_label.as_str())
        .y_desc(panel.y_label.as_str())
        .x_label_formatter(x_format)
        .y_label_formatter(y_format)
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .draw()?;
    Ok(())
}

/// A tick label of a linear axis spanning `span`: enough decimals to tell neighbouring ticks
/// apart (0.0335 and 0.034 on an axis of 0.002), no trailing zeros.
pub fn axis_label(v: f64, span: f64) -> String {
    let digits = if span > 0.0 && span.is_finite() {
        (2 - span.log10().floor() as i32).clamp(0, 9) as usize
    } else {
        3
    };
    trim(format!("{v:.digits$}"))
}

fn trim(s: String) -> String {
    if s.contains('.') {
        let t = s.trim_end_matches('0').trim_end_matches('.');
        if t == "-0" { "0".into() } else { t.into() }
    } else {
        s
    }
}

/// A tick label with as few digits as the value needs: 12000, 0.5, 0.025.
pub fn number_label(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 || a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 1.0 {
        let s = format!("{v:.1}");
        s.strip_suffix(".0").map(str::to_owned).unwrap_or(s)
    } else {
        let digits = (-a.log10().floor() as usize + 1).min(9);
        trim(format!("{v:.digits$}"))
    }
}

/// A latency histogram (ns) as points of a [`XAxis::Percentile`] panel: (1 / (1 - q), us), up to
/// the largest value recorded (placed one step past the last finite quantile).
pub fn percentile_points(h: &hdrhistogram::Histogram<u64>) -> Vec<(f64, f64)> {
    let mut points: Vec<(f64, f64)> = Vec::new();
    if h.is_empty() {
        return points;
    }
    let top = h.len() as f64;
    for v in h.iter_quantiles(4) {
        let q = v.quantile_iterated_to();
        let x = if q < 1.0 { 1.0 / (1.0 - q) } else { top };
        points.push((x.min(top), v.value_iterated_to() as f64 / 1000.0));
    }
    points
}

/// Latency histograms (ns) by percentile on log axes, one line each (empty ones left out).
pub fn latency_figure(title: String, hists: &[(&str, &hdrhistogram::Histogram<u64>)]) -> Figure {
    let mut panel = Panel::new("percentile", "latency (us)");
    panel.x_axis = XAxis::Percentile;
    panel.y_log = true;
    panel.legend = Corner::UpperLeft;
    for (label, h) in hists.iter().filter(|(_, h)| !h.is_empty()) {
        panel
            .series
            .push(Series::line(*label, percentile_points(h)));
    }
    Figure {
        title,
        panels: vec![panel],
    }
}

/// `1 / (1 - q)` as a percentile: 10 -> "90%", 1000 -> "99.9%".
pub fn percentile_label(inverse_tail: f64) -> String {
    let q = 100.0 * (1.0 - 1.0 / inverse_tail.max(1.0));
    let digits = (inverse_tail.log10().floor() as i32 - 2).clamp(0, 6) as usize;
    format!("{q:.digits$}%")
}

fn draw_series<'a, DB, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    panel: &Panel,
) -> Result<(), Box<dyn std::error::Error>>
where
    DB: DrawingBackend + 'a,
    DB::ErrorType: 'static,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    for (i, s) in panel.series.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        let points = s
            .points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite());
        let legend = match s.mark {
            Mark::Line => chart.draw_series(LineSeries::new(points, colour.stroke_width(2)))?,
            Mark::Dots => {
                chart.draw_series(points.map(|p| Circle::new(p, 3, colour.mix(0.6).filled())))?
            }
        };
        legend
            .label(s.label.as_str())
            .legend(move |(x, y)| Rectangle::new([(x, y - 3), (x + 16, y + 3)], colour.filled()));
    }
    // One series needs no legend: the axis label names it.
    if panel.series.len() > 1 {
        chart
            .configure_series_labels()
            .position(match panel.legend {
                Corner::UpperLeft => SeriesLabelPosition::UpperLeft,
                Corner::UpperRight => SeriesLabelPosition::UpperRight,
                Corner::LowerRight => SeriesLabelPosition::LowerRight,
            })
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.4))
            .label_font((FONT, 15))
            .draw()?;
    }
    if let Some(note) = &panel.note {
        let area = chart.plotting_area().strip_coord_spec();
        area.draw(&Text::new(note.as_str(), (10, 10), (FONT, 17)))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn number_labels_have_the_digits_they_need() {
        assert_eq!(number_label(12000.0), "12000");
        assert_eq!(number_label(2.0), "2");
        assert_eq!(number_label(2.5), "2.5");
        assert_eq!(number_label(0.5), "0.5");
        assert_eq!(number_label(0.025), "0.025");
        assert_eq!(number_label(0.0), "0");
    }

    #[test]
    fn axis_labels_tell_neighbouring_ticks_apart() {
        assert_eq!(axis_label(0.0335, 0.002), "0.0335");
        assert_eq!(axis_label(0.034, 0.002), "0.034");
        assert_eq!(axis_label(2.5, 2.6), "2.5");
        assert_eq!(axis_label(12000.0, 12000.0), "12000");
        assert_eq!(axis_label(-0.00001, 0.06), "0");
        assert_eq!(axis_label(0.01, 0.08), "0.01");
    }

    #[test]
    fn percentile_labels_read_as_percent() {
        assert_eq!(percentile_label(1.0), "0%");
        assert_eq!(percentile_label(10.0), "90%");
        assert_eq!(percentile_label(100.0), "99%");
        assert_eq!(percentile_label(1000.0), "99.9%");
        assert_eq!(percentile_label(10000.0), "99.99%");
    }

    #[test]
    fn writes_png_and_svg_with_labels() {
        let dir = std::env::temp_dir().join(format!("fes-fig-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut p = Panel::new("time (s)", "torque (N.m)")
            .with(Series::line(
                "measured",
                (0..100)
                    .map(|i| (i as f64, (i as f64 / 10.0).sin()))
                    .collect(),
            ))
            .with(Series::dots("estimate", vec![(1.0, 0.5), (f64::NAN, 1.0)]));
        p.note = Some("R = 0.99".into());
        let fig = Figure {
            title: "test figure".into(),
            panels: vec![p],
        };
        let [png, svg] = write(&fig, &dir.join("fig")).unwrap();
        let png_bytes = std::fs::read(&png).unwrap();
        assert_eq!(&png_bytes[1..4], b"PNG");
        let svg_text = std::fs::read_to_string(&svg).unwrap();
        for label in [
            "time (s)",
            "torque (N.m)",
            "measured",
            "R = 0.99",
            "test figure",
        ] {
            assert!(svg_text.contains(label), "svg lacks {label}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
