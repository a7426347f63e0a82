//! ASAM CDF 2.0 (`.cdfx`), the XML calibration exchange format INCA, CANape and MATLAB read
//! and write, in the same value model as a DCM ([`crate::Dcm`]), so that `diff`, the merge
//! and [`crate::from_entries`] work across formats.
//!
//! [`read`]: the whole CDF 2.0 layout (variants, every category, axes inline and shared, text
//! values, structures), as INCA and the ASAM CDF 2.0 demo write it; XML comments are
//! ignored, a malformed file is refused with the line of the fault. [`write`]: any entries,
//! and sandvib's calibration with its provenance in the `MSRSW`'s `SDGS`; files with it in
//! `ADMIN-DATA`, as sandvib wrote them before, still read.
//!
//! The XML is parsed by `roxmltree` (read-only tree, positions of every node, no
//! dependencies: a 50 000-label file of 35.6 MB reads in 0.66 s, BENCHMARKS.md); the writer
//! is hand-written because the layout is fixed.

pub mod read;
pub mod write;

pub use read::parse_cdfx;
pub use write::{to_cdfx, write_cdfx};

use crate::{Calibration, Result};

/// Reads a calibration from CDFX text. `origin` names the file in errors.
pub fn from_cdfx(text: &str, origin: &str) -> Result<Calibration> {
    let dcm = parse_cdfx(text, origin)?;
    crate::from_entries(&dcm, origin)
}
