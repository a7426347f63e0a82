//! The verdicts: one pass/fail check each, with the number that was compared and its
//! limit, and the text the report shows.

pub use sandvib_report::Verdict;

/// What a check is called, the figure that shows it, and why it passes or fails.
#[derive(Debug, Clone, Copy)]
pub struct Check<'a> {
    pub figure: &'a str,
    /// The reason when it passes, and when it fails.
    pub reasons: [&'a str; 2],
}

impl Check<'_> {
    fn verdict(&self, check: String, passed: bool, measured: f64, limit: f64) -> Verdict {
        Verdict {
            check,
            figure: Some(self.figure.to_string()),
            limit: Some(limit),
            measured: crate::outputs::finite(measured),
            passed,
            reason: self.reasons[usize::from(!passed)].to_string(),
            threshold: String::new(),
            value: String::new(),
        }
    }

    /// Passes when `value ≥ min`; the value shown with `digits` decimals.
    pub fn at_least(
        &self,
        check: String,
        value: f64,
        min: f64,
        unit: &str,
        digits: usize,
    ) -> Verdict {
        Verdict {
            threshold: format!("≥ {min} {unit}"),
            value: format!("{value:.digits$} {unit}"),
            ..self.verdict(check, value >= min, value, min)
        }
    }

    /// Passes when `|gap| ≤ max`; `shown` is what the value column says.
    pub fn within(
        &self,
        check: String,
        gap: Option<f64>,
        max: f64,
        shown: String,
        unit: &str,
    ) -> Verdict {
        let gap = gap.map_or(f64::INFINITY, f64::abs);
        Verdict {
            threshold: format!("within {max} {unit}"),
            value: shown,
            ..self.verdict(check, gap <= max, gap, max)
        }
    }
}
