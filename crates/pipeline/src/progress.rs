//! Progress of a long pipeline run, reported through an [`Observer`] so that the library
//! never prints: the binary's observer writes to the terminal.

use sandvib_ident::Progress;
use std::sync::Arc;

/// What a pipeline run reports while it works. Every method does nothing by default.
pub trait Observer: Send + Sync {
    /// Stage `index` of `count` begins.
    fn stage(&self, _index: usize, _count: usize, _name: &str, _what: &str) {}
    /// A stage ended after `seconds`.
    fn stage_done(&self, _name: &str, _seconds: f64) {}
    /// A line about the work within a stage (one run ingested, one run validated).
    fn note(&self, _line: &str) {}
    /// Something the user should know that does not stop the run.
    fn warning(&self, _text: &str) {}
    /// One solver iteration of the fit.
    fn iteration(&self, _p: &Progress) {}
}

/// The observers the stages take.
pub type Obs = Arc<dyn Observer>;

/// One output file: its path inside the output directory and its contents. The stages
/// return artifacts; the binary writes them, each atomically.
#[derive(Debug, Clone, PartialEq)]
pub struct Artifact {
    pub path: String,
    pub bytes: Vec<u8>,
}

impl Artifact {
    pub fn new(path: impl Into<String>, bytes: impl Into<Vec<u8>>) -> Artifact {
        Artifact {
            path: path.into(),
            bytes: bytes.into(),
        }
    }

    /// A report type as pretty JSON with a closing newline, as every `*.json` output is.
    pub fn json<T: serde::Serialize>(path: impl Into<String>, value: &T) -> Artifact {
        let text = serde_json::to_string_pretty(value).expect("a report serializes") + "\n";
        Artifact::new(path, text)
    }
}
