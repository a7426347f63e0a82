//! The self-contained HTML page: verdicts, then tables, then figures.

use crate::Figure;
use base64::Engine;

/// One pass/fail check. Fields in alphabetical order, as `validation.json` lists them.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Verdict {
    pub check: String,
    /// The `name` of the figure that shows what the check measured, linked from the header.
    pub figure: Option<String>,
    /// The limit `measured` was compared with, in the unit of `threshold`.
    pub limit: Option<f64>,
    /// The number the check compared (for a "within" check, the absolute gap), in the unit
    /// of `threshold`; none when it is undefined.
    pub measured: Option<f64>,
    pub passed: bool,
    /// Why it passed or failed, one sentence.
    pub reason: String,
    /// The threshold, as text with units.
    pub threshold: String,
    /// The value reached, as text with units.
    pub value: String,
}

/// The file the engineer is to flash, for the page's header.
#[derive(Debug, Clone, PartialEq)]
pub struct Flash {
    /// As the reader should find it (relative to the report when it is beside it).
    pub path: String,
    pub sha256: String,
    /// The other files with the same values (for example `calibration.json`).
    pub also: Vec<String>,
}

/// A table with an introduction.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Section {
    pub title: String,
    pub text: String,
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '<' => o += "&lt;",
            '>' => o += "&gt;",
            '&' => o += "&amp;",
            '"' => o += "&quot;",
            _ => o.push(c),
        }
    }
    o
}

fn table(header: &[String], rows: &[Vec<String>]) -> String {
    let mut s = String::from("<table>\n<tr>");
    for h in header {
        s += &format!("<th>{}</th>", esc(h));
    }
    s += "</tr>\n";
    for r in rows {
        s += "<tr>";
        for c in r {
            s += &format!("<td>{}</td>", esc(c));
        }
        s += "</tr>\n";
    }
    s + "</table>\n"
}

const STYLE: &str = "body{font-family:sans-serif;max-width:1250px;margin:2em auto;padding:0 1em;color:#222}\
table{border-collapse:collapse;margin:0.6em 0 1.4em}td,th{border:1px solid #ccc;padding:3px 8px;text-align:left;font-size:14px}\
th{background:#f2f2f2}tr.pass td.v{color:#006d2c;font-weight:bold}tr.fail td.v{color:#b2182b;font-weight:bold}\
.summary{font-size:20px;padding:0.5em 0.8em;border-radius:4px;display:inline-block}\
.summary.pass{background:#e5f5e0}.summary.fail{background:#fde0dd}\
figure{margin:1.5em 0}figcaption{font-size:14px;color:#444;max-width:1000px}img{max-width:100%;height:auto;border:1px solid #ddd}\
.scroll{max-width:100%;overflow-x:auto}.next{border-left:4px solid #2171b5;padding:0.2em 1em;background:#f4f8fc}\
code.hash{word-break:break-all}";

fn head(title: &str, subtitle: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n<title>{}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n<h1>{}</h1>\n<p>{}</p>\n",
        esc(title),
        esc(title),
        esc(subtitle)
    )
}

/// The sections, then the figures (PNG as `data:` URIs), then the end of the page.
fn body(sections: &[Section], figures: &[(&Figure, &[u8])]) -> String {
    let mut s = String::new();
    for sec in sections {
        s += &format!("<h2>{}</h2>\n<p>{}</p>\n", esc(&sec.title), esc(&sec.text));
        if !sec.header.is_empty() {
            s += "<div class=\"scroll\">\n";
            s += &table(&sec.header, &sec.rows);
            s += "</div>\n";
        }
    }
    s += "<h2>Figures</h2>\n<p>Each figure is also in <code>plots/</code> as PNG and SVG.</p>\n";
    let b64 = base64::engine::general_purpose::STANDARD;
    for (fig, png) in figures {
        s += &format!(
            "<figure id=\"{}\">\n<h3>{}</h3>\n<img alt=\"{}\" src=\"data:image/png;base64,{}\">\n<figcaption>{}</figcaption>\n</figure>\n",
            esc(&fig.name),
            esc(&fig.title),
            esc(&fig.title),
            b64.encode(png),
            esc(&fig.caption)
        );
    }
    s + "</body>\n</html>\n"
}

/// What to do next, at the top of the page: flash the calibration when every check passes,
/// else which checks failed, each linked to the figure that shows it.
fn next_step(verdicts: &[Verdict], flash: Option<&Flash>) -> String {
    let failed: Vec<&Verdict> = verdicts.iter().filter(|v| !v.passed).collect();
    let file = |f: &Flash| {
        let also = if f.also.is_empty() {
            String::new()
        } else {
            format!(
                " ({} hold the same values)",
                f.also
                    .iter()
                    .map(|a| format!("<code>{}</code>", esc(a)))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        };
        format!(
            "<code>{}</code>, SHA-256 <code class=\"hash\">{}</code>{also}",
            esc(&f.path),
            esc(&f.sha256)
        )
    };
    let mut s = String::from("<div class=\"next\" id=\"next\">\n<h2>Next step</h2>\n");
    match (failed.is_empty(), flash) {
        (true, Some(f)) => {
            s += &format!(
                "<p>All {} checks pass. Flash {}.</p>\n",
                verdicts.len(),
                file(f)
            );
        }
        (true, None) => {
            s += &format!(
                "<p>All {} checks pass; this run wrote no calibration.</p>\n",
                verdicts.len()
            );
        }
        (false, _) => {
            s += &format!(
                "<p>Do not flash yet: {} of {} checks fail. Look at each one's figure:</p>\n<ul>\n",
                failed.len(),
                verdicts.len()
            );
            for v in &failed {
                let name = match &v.figure {
                    Some(id) => format!("<a href=\"#{}\">{}</a>", esc(id), esc(&v.check)),
                    None => esc(&v.check),
                };
                s += &format!(
                    "<li>{name}: {} (threshold {})</li>\n",
                    esc(&v.value),
                    esc(&v.threshold)
                );
            }
            s += "</ul>\n";
            if let Some(f) = flash {
                s += &format!("<p>The calibration written anyway: {}.</p>\n", file(f));
            }
        }
    }
    s + "</div>\n"
}

/// The report page: what to do next, the verdicts, the tables, the figures. `figures` pairs
/// each figure with its PNG.
pub fn html_report(
    title: &str,
    subtitle: &str,
    flash: Option<&Flash>,
    verdicts: &[Verdict],
    sections: &[Section],
    figures: &[(&Figure, &[u8])],
) -> String {
    let failed = verdicts.iter().filter(|v| !v.passed).count();
    let mut s = head(title, subtitle);
    s += &next_step(verdicts, flash);
    let (class, text) = if failed == 0 {
        ("pass", format!("All {} checks pass.", verdicts.len()))
    } else {
        (
            "fail",
            format!("{failed} of {} checks fail.", verdicts.len()),
        )
    };
    s += &format!(
        "<h2>Verdicts</h2>\n<p class=\"summary {class}\" id=\"summary\">{text}</p>\n<div class=\"scroll\">\n<table id=\"verdicts\">\n<tr><th>check</th><th>result</th><th>value</th><th>threshold</th><th>reason</th></tr>\n"
    );
    for v in verdicts {
        let (c, r) = if v.passed {
            ("pass", "PASS")
        } else {
            ("fail", "FAIL")
        };
        let check = match &v.figure {
            Some(id) => format!("<a href=\"#{}\">{}</a>", esc(id), esc(&v.check)),
            None => esc(&v.check),
        };
        s += &format!(
            "<tr class=\"{c}\"><td>{check}</td><td class=\"v\">{r}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n",
            esc(&v.value),
            esc(&v.threshold),
            esc(&v.reason)
        );
    }
    s += "</table>\n</div>\n";
    s + &body(sections, figures)
}

/// A page of tables and figures without verdicts (the history of test days).
pub fn html_page(
    title: &str,
    subtitle: &str,
    sections: &[Section],
    figures: &[(&Figure, &[u8])],
) -> String {
    head(title, subtitle) + &body(sections, figures)
}
