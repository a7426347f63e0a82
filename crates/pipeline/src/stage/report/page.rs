//! The report itself: every figure rendered (`plots/*.png`, `.svg`) and `report.html`.

use super::figures::{
    bode_controller_figure, bode_plant_figure, ev_vs_conventional_figure, innovations_figure,
    parameters_figure, residuals_figure, spectra_figure, time_series_figures,
};
use super::inputs::ReportInputs;
use super::tables::sections;
use crate::error::Result;
use crate::progress::Artifact;
use sandvib_report::{Figure, html_report, render_png, render_svg};

/// The report: `plots/<name>.png` and `.svg` of every figure and `report.html`. `dcm` is
/// the calibration file the page tells the engineer to flash, beside it.
pub fn report(r: &ReportInputs<'_>, dcm: &[u8]) -> Result<Vec<Artifact>> {
    let mut figures = vec![parameters_figure(r.fit)];
    // Residuals of the fit and their autocorrelation: the filter's innovations for a
    // prediction-error fit, the windows' residuals for an output-error one.
    match (&r.fit.result.pem, &r.fit.residuals) {
        (Some(pem), _) => figures.push(innovations_figure(&pem.innovations)),
        (None, Some(rec)) => figures.push(residuals_figure(r.fit, rec)),
        (None, None) => {}
    }
    let shown = time_series_figures(r, &mut figures)?;
    if let Some(f) = spectra_figure(r, &shown) {
        figures.push(f);
    }
    figures.push(bode_plant_figure(r)?);
    figures.push(bode_controller_figure(r.calibration));
    if let Some(f) = ev_vs_conventional_figure(r.scenarios) {
        figures.push(f);
    }
    let (mut artifacts, rendered) = render_plots(&figures)?;
    let pairs: Vec<(&Figure, &[u8])> = figures
        .iter()
        .zip(&rendered)
        .map(|(f, p)| (f, p.as_slice()))
        .collect();
    let flash = sandvib_report::Flash {
        path: "calibration.dcm".into(),
        sha256: crate::inputs::sha256_hex(dcm),
        also: vec!["calibration.cdfx".into(), "calibration.json".into()],
    };
    let page = html_report(
        "sandvib report",
        &format!("Pipeline {}, {}.", r.file.origin(), crate::tool()),
        Some(&flash),
        &r.validation.report.verdicts,
        &sections(r),
        &pairs,
    );
    artifacts.push(Artifact::new("report.html", page));
    Ok(artifacts)
}

/// Every figure as `plots/<name>.png` and `.svg`; also returns the PNGs, in order, for the
/// page that embeds them.
pub fn render_plots(figures: &[Figure]) -> Result<(Vec<Artifact>, Vec<Vec<u8>>)> {
    let mut artifacts = Vec::new();
    let mut rendered = Vec::new();
    for fig in figures {
        let png = render_png(fig)?;
        artifacts.push(Artifact::new(
            format!("plots/{}.png", fig.name),
            png.clone(),
        ));
        artifacts.push(Artifact::new(
            format!("plots/{}.svg", fig.name),
            render_svg(fig)?,
        ));
        rendered.push(png);
    }
    Ok((artifacts, rendered))
}
