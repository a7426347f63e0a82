//! A run's logs read with a channel map: the one place the pipeline calls ingest, for the
//! first reading and for a re-reading with the clock check's delays.

use crate::config::{PipelineFile, RunEntry};
use crate::error::{Context, Result};
use sandvib_ingest::{ChannelMap, Ingested};

/// Ingests one run of the pipeline with channel map `map` (the run's own, or one whose
/// delays the clock check changed).
pub fn ingest_run(file: &PipelineFile, r: &RunEntry, map: &ChannelMap) -> Result<Ingested> {
    let paths: Vec<std::path::PathBuf> = r.log.0.iter().map(|f| file.resolve(f)).collect();
    let paths: Vec<&std::path::Path> = paths.iter().map(|p| p.as_path()).collect();
    sandvib_ingest::ingest_files(&r.name, &paths, &r.channels, map, &file.pipeline.ingest)
        .context_of(|| format!("ingesting run `{}`", r.name))
}
