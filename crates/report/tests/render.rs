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
        },
        Verdict {
            check: "reduction".into(),
            passed: false,
            value: "3 dB".into(),
            threshold: "≥ 6 dB".into(),
            reason: "too small".into(),
        },
    ];
    let sections = [Section {
        title: "Parameters".into(),
        text: "estimates".into(),
        header: vec!["name".into()],
        rows: vec![vec!["f0".into()]],
    }];
    let page = html_report("t", "s", &verdicts, &sections, &[(&fig, &png)]);
    let at = |s: &str| page.find(s).unwrap();
    assert!(at("id=\"verdicts\"") < at("<h2>Parameters</h2>"));
    assert!(at("<h2>Parameters</h2>") < at("<figure"));
    assert!(page.contains("1 of 2 checks fail."));
    assert!(page.contains("fit &lt;run&gt;"), "escaped");
    assert!(page.contains("data:image/png;base64,iVBORw0KGgo"));
    assert!(!page.contains("http://") && !page.contains("https://"));
}
