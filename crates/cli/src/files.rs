//! The binary's file IO: outputs written atomically into a fresh output directory, and
//! the `--vehicle`/`--sand` arguments of the model commands.

use anyhow::{Context, Result, bail};
use sandvib_pipeline::run::Sink;
use sandvib_pipeline::{Artifact, inputs};
use std::path::{Path, PathBuf};

/// Writes `contents` to `path` through a temporary file in the same directory and a rename,
/// so that a failure never leaves a half-written file under the final name.
pub fn write_atomic_io(path: &Path, contents: &[u8]) -> std::io::Result<()> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file path"))?;
    let tmp = dir.join(format!(
        ".{}.tmp{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    std::fs::write(&tmp, contents)?;
    std::fs::rename(&tmp, path)
}

/// [`write_atomic_io`], with the path in the error.
pub fn write_atomic(path: &Path, contents: &[u8]) -> Result<()> {
    write_atomic_io(path, contents).with_context(|| format!("cannot write {}", path.display()))
}

/// Writes every artifact under one output directory, creating its subdirectories.
#[derive(Debug)]
pub struct DirSink {
    pub dir: PathBuf,
    /// How many files were written.
    pub written: usize,
}

impl DirSink {
    pub fn new(dir: &Path) -> DirSink {
        DirSink {
            dir: dir.to_path_buf(),
            written: 0,
        }
    }
}

impl Sink for DirSink {
    fn put(&mut self, a: Artifact) -> std::io::Result<()> {
        let path = self.dir.join(&a.path);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)?;
        }
        write_atomic_io(&path, &a.bytes)?;
        self.written += 1;
        Ok(())
    }
}

/// Creates the output directory; an existing non-empty one is refused without `force` so that
/// one run's outputs are never mixed with another's.
pub fn prepare_out_dir(out: &Path, force: bool) -> Result<()> {
    if out.exists() {
        let non_empty = std::fs::read_dir(out)
            .with_context(|| format!("cannot read {}", out.display()))?
            .next()
            .is_some();
        if non_empty && !force {
            bail!(
                "output directory {} exists and is not empty; choose another or pass --force",
                out.display()
            );
        }
        if non_empty {
            std::fs::remove_dir_all(out)
                .with_context(|| format!("cannot clear {}", out.display()))?;
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))
}

/// The `--vehicle` and `--sand` arguments that every model command takes.
#[derive(Debug, clap::Args)]
pub struct ModelFiles {
    /// Vehicle parameter file.
    #[arg(long)]
    pub vehicle: PathBuf,
    /// Sand parameter file.
    #[arg(long)]
    pub sand: PathBuf,
}

impl ModelFiles {
    pub fn load(&self) -> Result<sandvib_model::Params> {
        Ok(inputs::load_params(&self.vehicle, &self.sand)?)
    }
}
