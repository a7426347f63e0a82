//! Plots and the HTML report of a pipeline run.
//!
//! The crate knows nothing of the model or of files: a caller describes each figure as
//! panels of plain numbers ([`Figure`]), and gets back PNG bytes, SVG text, and one
//! self-contained HTML page with the verdicts first, then the parameters, then the figures
//! (PNG embedded as `data:` URIs, no network). Writing the files is the caller's job, so that
//! they go through the same atomic writes as every other output.
//!
//! Text is drawn with an embedded DejaVu Sans (ab_glyph), so plots look the same on every
//! machine and no system font library is needed. plotters keeps registered fonts in a
//! process-wide table; it is filled once, before the first drawing.

mod draw;
pub mod history;
mod html;

pub use html::{Flash, Section, Verdict, html_page, html_report};

/// What drawing can fail on.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("figure `{figure}`: {message}")]
    Draw { figure: String, message: String },
    #[error("figure `{figure}` has no panels")]
    Empty { figure: String },
}

/// One line of a line panel.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub name: String,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    /// Dashed lines mark references (a continuous response, a measurement's twin).
    pub dashed: bool,
    /// Index into the palette; by default the series' position in its panel. Two series
    /// with one colour (measured solid, simulated dashed) read as one quantity.
    pub color: Option<usize>,
}

impl Series {
    pub fn new(name: impl Into<String>, x: Vec<f64>, y: Vec<f64>) -> Series {
        Series {
            name: name.into(),
            x,
            y,
            dashed: false,
            color: None,
        }
    }
    pub fn dashed(mut self) -> Series {
        self.dashed = true;
        self
    }
    pub fn color(mut self, index: usize) -> Series {
        self.color = Some(index);
        self
    }
}

/// Axes with lines on them.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LinePanel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// Vertical marker lines with their labels (for example f_p1).
    pub markers: Vec<(f64, String)>,
    /// x values are log10 of the quantity; ticks are labelled with the quantity.
    pub log10_x: bool,
    /// An x interval shaded behind the lines (for example the band a figure is read in).
    pub band: Option<(f64, f64)>,
    /// x intervals shaded red behind the lines: where the measured trace is not a
    /// measurement (masked samples, a long gap).
    pub masked: Vec<(f64, f64)>,
    /// The y axis's range; by default that of the data. Panels meant to be compared side
    /// by side (controller off and on) share one.
    pub y_range: Option<(f64, f64)>,
}

/// Estimates with intervals, one per name, drawn relative to a reference value per name.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct IntervalPanel {
    pub title: String,
    pub y_label: String,
    pub names: Vec<String>,
    pub estimate: Vec<f64>,
    pub low: Vec<f64>,
    pub high: Vec<f64>,
    /// A second marker per name (for example the starting value), drawn as a cross.
    pub other: Option<(String, Vec<f64>)>,
    /// A shaded horizontal band with its legend label (for example a baseline's tolerance).
    pub band: Option<(String, f64, f64)>,
    /// Entries drawn in red and named in the legend by `flag_label` (for example a test day
    /// whose interval does not overlap the day before); empty or shorter: none flagged.
    pub flagged: Vec<bool>,
    pub flag_label: String,
}

/// A square matrix with values in [−1, 1] (a correlation matrix).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct HeatmapPanel {
    pub title: String,
    pub names: Vec<String>,
    pub matrix: Vec<Vec<f64>>,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Panel {
    Lines(LinePanel),
    Intervals(IntervalPanel),
    Heatmap(HeatmapPanel),
}

/// A figure: panels on a grid, filled row by row.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// File stem in `plots/`.
    pub name: String,
    pub title: String,
    /// One or two sentences under the figure in the report: what to look at.
    pub caption: String,
    pub columns: usize,
    pub panels: Vec<Panel>,
    /// Size of one panel, pixels.
    pub panel_size: (u32, u32),
}

impl Figure {
    pub fn size(&self) -> (u32, u32) {
        let cols = self.columns.clamp(1, self.panels.len().max(1));
        let rows = self.panels.len().div_ceil(cols);
        (
            self.panel_size.0 * cols as u32,
            self.panel_size.1 * rows.max(1) as u32,
        )
    }
}

/// The figure as a PNG image.
pub fn render_png(fig: &Figure) -> Result<Vec<u8>, ReportError> {
    draw::png(fig)
}

/// The figure as an SVG document.
pub fn render_svg(fig: &Figure) -> Result<String, ReportError> {
    draw::svg(fig)
}
