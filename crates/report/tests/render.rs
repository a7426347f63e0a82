//! Figures render to PNG and SVG; the page holds every figure and puts verdicts first.

use sandvib_report::*;

fn figure(panels: Vec<Panel>) -> Figure {
    Figure {
        name: "test".into(),
        title: "A test figure".into(),
        caption: "what to look at".into(),
        columns: 2,
        panels,
        panel_size: (400, 300),
    }
}

/// A one-panel figure of 500 × 300 px, for the tests that read pixels back.
fn single(name: &str, panel: Panel) -> Figure {
    Figure {
        name: name.into(),
        title: name.into(),
        caption: name.into(),
        columns: 1,
        panels: vec![panel],
        panel_size: (500, 300),
    }
}

fn lines() -> Panel {
    let x: Vec<f64> = (0..200).map(|i| i as f64 * 0.01).collect();
    Panel::Lines(LinePanel {
        title: "sine".into(),
        x_label: "time (s)".into(),
        y_label: "value (m)".into(),
        series: vec![
            Series::new("measured", x.clone(), x.iter().map(|t| t.sin()).collect()),
            Series::new("simulated", x.clone(), x.iter().map(|t| t.cos()).collect()).dashed(),
        ],
        markers: vec![(1.0, "f_p1".into())],
        log10_x: false,
        band: None,
        masked: Vec::new(),
        y_range: None,
    })
}

/// A figure of every panel kind renders; the PNG decodes to the figure's size and the SVG
/// carries the axis labels as text.
fn check(fig: &Figure) {
    let png = render_png(fig).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let (w, h) = fig.size();
    // Width and height in the IHDR chunk.
    assert_eq!(u32::from_be_bytes(png[16..20].try_into().unwrap()), w);
    assert_eq!(u32::from_be_bytes(png[20..24].try_into().unwrap()), h);
    let svg = render_svg(fig).unwrap();
    assert!(svg.starts_with("<svg"), "{}", &svg[..40]);
    for p in &fig.panels {
        if let Panel::Lines(l) = p {
            assert!(svg.contains(&l.x_label), "x label missing");
        }
    }
}

#[test]
fn every_panel_kind_renders() {
    check(&figure(vec![
        lines(),
        Panel::Intervals(IntervalPanel {
            title: "estimates".into(),
            y_label: "relative to truth".into(),
            names: vec!["f0".into(), "c0".into()],
            estimate: vec![1.0, 0.9],
            low: vec![0.9, 0.8],
            high: vec![1.1, 1.05],
            other: Some(("start".into(), vec![0.5, 1.6])),
            ..IntervalPanel::default()
        }),
        Panel::Heatmap(HeatmapPanel {
            title: "correlation".into(),
            names: vec!["f0".into(), "c0".into()],
            matrix: vec![vec![1.0, -0.96], vec![-0.96, 1.0]],
        }),
    ]));
    // Degenerate data still draws: no points, a flat line, NaN values.
    check(&figure(vec![Panel::Lines(LinePanel {
        title: "degenerate".into(),
        x_label: "x".into(),
        y_label: "y".into(),
        series: vec![
            Series::new("flat", vec![0.0, 1.0], vec![2.0, 2.0]),
            Series::new("nan", vec![f64::NAN], vec![f64::NAN]),
        ],
        ..Default::default()
    })]));
}

#[test]
fn empty_figure_is_an_error() {
    let e = render_png(&figure(vec![])).unwrap_err();
    assert_eq!(e.to_string(), "figure `test` has no panels");
}

#[test]
fn page_puts_verdicts_first_and_embeds_images() {
    let fig = figure(vec![lines()]);
    let png = render_png(&fig).unwrap();
    let verdicts = [
        Verdict {
            check: "fit <run>".into(),
            passed: true,
            value: "99 %".into(),
            threshold: "≥ 90 %".into(),
            reason: "ok".into(),
            figure: None,
            limit: Some(90.0),
            measured: Some(99.0),
        },
        Verdict {
            check: "reduction".into(),
            passed: false,
            value: "3 dB".into(),
            threshold: "≥ 6 dB".into(),
            reason: "too small".into(),
            figure: Some("spectra".into()),
            limit: Some(6.0),
            measured: Some(3.0),
        },
    ];
    let sections = [Section {
        title: "Parameters".into(),
        text: "estimates".into(),
        header: vec!["name".into()],
        rows: vec![vec!["f0".into()]],
    }];
    let flash = Flash {
        path: "calibration.dcm".into(),
        sha256: "ab12".into(),
        also: vec!["calibration.json".into()],
    };
    let page = html_report(
        "t",
        "s",
        Some(&flash),
        &verdicts,
        &sections,
        &[(&fig, &png)],
    );
    let at = |s: &str| page.find(s).unwrap();
    // The header comes first: do not flash, and the failed check linked to its figure.
    assert!(at("id=\"next\"") < at("id=\"verdicts\""));
    assert!(page.contains("Do not flash yet: 1 of 2 checks fail."));
    assert!(page.contains("<li><a href=\"#spectra\">reduction</a>: 3 dB (threshold ≥ 6 dB)</li>"));
    assert!(
        page.contains("<code>calibration.dcm</code>, SHA-256 <code class=\"hash\">ab12</code>")
    );
    assert!(at("id=\"verdicts\"") < at("<h2>Parameters</h2>"));
    assert!(at("<h2>Parameters</h2>") < at("<figure"));
    assert!(page.contains("1 of 2 checks fail."));
    assert!(page.contains("fit &lt;run&gt;"), "escaped");
    assert!(page.contains("data:image/png;base64,iVBORw0KGgo"));
    assert!(!page.contains("http://") && !page.contains("https://"));
    // Every check passing: the header says which file to flash.
    let all_pass = [verdicts[0].clone()];
    let page = html_report("t", "s", Some(&flash), &all_pass, &sections, &[]);
    assert!(
        page.contains("All 1 checks pass. Flash <code>calibration.dcm</code>"),
        "{page}"
    );
}

/// A dense trace (a 40 Hz sine sampled at 10 kHz over 2 s, 50 samples per pixel column)
/// renders as one unbroken line: every pixel column between the trace's first and last
/// has ink of the series' colour, and the ink reaches the sine's crests and troughs (the
/// min/max decimation keeps the extremes).
#[test]
fn a_dense_sine_renders_without_gaps() {
    let x: Vec<f64> = (0..20_000).map(|i| i as f64 * 1e-4).collect();
    let y: Vec<f64> = x
        .iter()
        .map(|t| (std::f64::consts::TAU * 40.0 * t).sin())
        .collect();
    let fig = single(
        "sine",
        Panel::Lines(LinePanel {
            title: "sine".into(),
            x_label: "time (s)".into(),
            y_label: "value".into(),
            // A second line high above keeps the legend box (upper right) off the sine.
            series: vec![
                Series::new("sine", x, y),
                Series::new("ceiling", vec![0.0, 2.0], vec![4.0, 4.0]),
            ],
            markers: Vec::new(),
            log10_x: false,
            band: None,
            masked: Vec::new(),
            y_range: None,
        }),
    );
    let png = render_png(&fig).unwrap();
    if let Some(path) = std::env::var_os("SANDVIB_SAVE_PNG") {
        std::fs::write(path, &png).unwrap();
    }
    let img = image::load_from_memory(&png).unwrap().to_rgb8();
    // The first series' colour (draw.rs COLORS[0]), with some tolerance for anti-aliasing.
    let ink = |p: &image::Rgb<u8>| {
        let [r, g, b] = p.0;
        (r as i32) < 60 && (g as i32 - 114).abs() < 60 && (b as i32 - 178).abs() < 60
    };
    let (w, h) = img.dimensions();
    // Columns with ink below the title and above the x labels, and the inked rows.
    let mut cols = Vec::new();
    let (mut top, mut bottom) = (h, 0);
    for xp in 0..w {
        let mut any = false;
        for yp in 30..h - 45 {
            if ink(img.get_pixel(xp, yp)) {
                any = true;
                top = top.min(yp);
                bottom = bottom.max(yp);
            }
        }
        if any {
            cols.push(xp);
        }
    }
    assert!(cols.len() > 300, "{} inked columns", cols.len());
    let (first, last) = (cols[0], *cols.last().unwrap());
    let missing: Vec<u32> = (first..=last).filter(|c| !cols.contains(c)).collect();
    assert!(missing.is_empty(), "columns without ink: {missing:?}");
    // The trace spans the sine's height (a third of the plot's): crests and troughs are
    // drawn.
    assert!(bottom - top > 60, "ink spans rows {top}..{bottom}");
}

/// A panel's band is shaded behind its lines: along a row through the middle of the plot
/// the pixels inside the band are darker than those either side of it, and a series with
/// an explicit colour is drawn in that palette entry (the second: orange).
#[test]
fn a_band_is_shaded_and_a_colour_can_be_chosen() {
    let fig = single(
        "band",
        Panel::Lines(LinePanel {
            title: "band".into(),
            x_label: "frequency (Hz)".into(),
            y_label: "value".into(),
            series: vec![
                Series::new("low", vec![0.0, 1.0], vec![0.0, 0.0]).color(1),
                Series::new("high", vec![0.0, 1.0], vec![1.0, 1.0]),
            ],
            band: Some((0.25, 0.75)),
            y_range: None,
            ..Default::default()
        }),
    );
    let img = image::load_from_memory(&render_png(&fig).unwrap())
        .unwrap()
        .to_rgb8();
    let (w, h) = img.dimensions();
    // The "low" line (y = 0): the lowest row with orange ink.
    let orange = |p: &image::Rgb<u8>| {
        let [r, g, b] = p.0;
        r > 170 && (60..130).contains(&g) && b < 60
    };
    let low_row = (0..h)
        .rev()
        .find(|y| (0..w).any(|x| orange(img.get_pixel(x, *y))))
        .expect("the orange line is drawn");
    // Halfway between the two lines, left to right.
    let row = low_row - 60;
    let shade: Vec<u32> = (0..w)
        .map(|x| {
            let [r, g, b] = img.get_pixel(x, row).0;
            r as u32 + g as u32 + b as u32
        })
        .collect();
    // The plot spans roughly 70..490 px; a quarter and three quarters in, and the middle.
    let (left, mid, right) = (shade[110], shade[280], shade[460]);
    assert!(mid + 10 < left && mid + 10 < right, "{left} {mid} {right}");
}
