//! The self-contained HTML page: verdicts, then tables, then figures.

use crate::Figure;
use base64::Engine;

/// One pass/fail check.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    pub check: String,
    pub passed: bool,
    /// The value reached and the threshold, as text with units.
    pub value: String,
    pub threshold: String,
    /// Why it passed or failed, one sentence.
    pub reason: String,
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
figure{margin:1.5em 0}figcaption{font-size:14px;color:#444;max-width:1000px}img{max-width:100%;border:1px solid #ddd}";

/// The report page. `figures` pairs each figure with its PNG.
pub fn html_report(
    title: &str,
    subtitle: &str,
    verdicts: &[Verdict],
    sections: &[Section],
    figures: &[(&Figure, &[u8])],
) -> String {
    let failed = verdicts.iter().filter(|v| !v.passed).count();
    let mut s = format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n<h1>{}</h1>\n<p>{}</p>\n",
        esc(title),
        esc(title),
        esc(subtitle)
    );
    let (class, text) = if failed == 0 {
        ("pass", format!("All {} checks pass.", verdicts.len()))
    } else {
        (
            "fail",
            format!("{failed} of {} checks fail.", verdicts.len()),
        )
    };
    s += &format!(
        "<h2>Verdicts</h2>\n<p class=\"summary {class}\" id=\"summary\">{text}</p>\n<table id=\"verdicts\">\n<tr><th>check</th><th>result</th><th>value</th><th>threshold</th><th>reason</th></tr>\n"
    );
    for v in verdicts {
        let (c, r) = if v.passed {
            ("pass", "PASS")
        } else {
            ("fail", "FAIL")
        };
        s += &format!(
            "<tr class=\"{c}\"><td>{}</td><td class=\"v\">{r}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n",
            esc(&v.check),
            esc(&v.value),
            esc(&v.threshold),
            esc(&v.reason)
        );
    }
    s += "</table>\n";
    for sec in sections {
        s += &format!("<h2>{}</h2>\n<p>{}</p>\n", esc(&sec.title), esc(&sec.text));
        if !sec.header.is_empty() {
            s += &table(&sec.header, &sec.rows);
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
