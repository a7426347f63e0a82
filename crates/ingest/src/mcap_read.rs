//! MCAP logs: mapped topics into raw series, plus metadata records and attachments.
//!
//! With a summary section that has chunk indexes the reader visits only the chunks that hold
//! a mapped channel, so unmapped topics are never decompressed; without one it streams the
//! whole file. The file is memory-mapped, so resident memory follows the chunks read, not
//! the file size. Messages are decoded as JSON (schema encoding `jsonschema` or none) or
//! protobuf (the schema's FileDescriptorSet, decoded with prost-reflect).

use crate::config::{Canonical, ChannelMap};
use crate::error::{IngestError, Result};
use crate::raw::RawSeries;
use prost_reflect::{
    DescriptorPool, DynamicMessage, MessageDescriptor, ReflectMessage, Value as PValue,
};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::sync::Arc;

/// An attachment of a log (for example the calibration an on-run was driven with).
#[derive(Debug, Clone, PartialEq)]
pub struct Attachment {
    pub name: String,
    pub media_type: String,
    pub data: Vec<u8>,
}

/// What a log says about itself besides its messages.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LogMeta {
    /// MCAP metadata records by name.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    pub attachments: Vec<Attachment>,
    /// Set when the file was cut short (power loss, a logger still writing): what was
    /// recovered of it.
    pub recovered: Option<Recovered>,
}

/// What was kept of a truncated MCAP file: every complete record before the cut.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Recovered {
    /// The file's size, bytes.
    pub file_bytes: usize,
    /// Bytes up to the end of the last complete record.
    pub kept_bytes: usize,
}

/// A truncated file (it starts with the MCAP magic but does not end with it): the complete
/// records before the cut, closed with an empty footer and the magic, as `mcap recover` does
/// for the records it can read. `None` when the file is not cut (it ends with the magic) or
/// nothing before the cut is complete. A record is complete when its declared length fits
/// what remains; a chunk that the cut goes through is dropped whole (its compressed stream
/// is not decoded partway).
fn recover_prefix(buf: &[u8]) -> Option<(Vec<u8>, Recovered)> {
    if !buf.starts_with(mcap::MAGIC) || buf.ends_with(mcap::MAGIC) {
        return None;
    }
    let mut pos = mcap::MAGIC.len();
    let mut kept = pos;
    while pos + 9 <= buf.len() {
        let len = u64::from_le_bytes(buf[pos + 1..pos + 9].try_into().expect("8 bytes"));
        let Some(end) = usize::try_from(len)
            .ok()
            .and_then(|l| (pos + 9).checked_add(l))
            .filter(|e| *e <= buf.len())
        else {
            break;
        };
        // A footer or data-end record means the data section ended: keep what precedes.
        if matches!(buf[pos], 0x02 | 0x0F) {
            break;
        }
        pos = end;
        kept = end;
    }
    if kept <= mcap::MAGIC.len() {
        return None;
    }
    let mut out = Vec::with_capacity(kept + FOOTER_LEN + mcap::MAGIC.len());
    out.extend_from_slice(&buf[..kept]);
    // Footer: opcode 0x02, length 20, no summary, no summary offsets, no CRC.
    out.push(0x02);
    out.extend_from_slice(&20u64.to_le_bytes());
    out.extend_from_slice(&[0u8; 20]);
    out.extend_from_slice(mcap::MAGIC);
    Some((
        out,
        Recovered {
            file_bytes: buf.len(),
            kept_bytes: kept,
        },
    ))
}

/// The file, memory-mapped.
pub struct Mapped {
    map: memmap2::Mmap,
}

impl std::fmt::Debug for Mapped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Mapped({} bytes)", self.map.len())
    }
}

impl Mapped {
    pub fn open(path: &Path) -> Result<Mapped> {
        let file = std::fs::File::open(path).map_err(|source| IngestError::Io {
            file: path.display().to_string(),
            source,
        })?;
        // SAFETY: the map is read-only and lives no longer than this value. A log that another
        // process truncates while we read it is outside what a post-test-day tool guards against.
        #[allow(unsafe_code)]
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|source| IngestError::Io {
            file: path.display().to_string(),
            source,
        })?;
        Ok(Mapped { map })
    }

    pub fn bytes(&self) -> &[u8] {
        &self.map
    }

    /// Tells the kernel that a range already read is not needed again, so that resident
    /// memory stays bounded by what is being decoded rather than growing to the file size.
    fn release(&self, offset: usize, len: usize) {
        let end = (offset + len).min(self.map.len());
        if offset >= end {
            return;
        }
        // SAFETY: the map is a private read-only file mapping; after MADV_DONTNEED a later
        // read of the range reloads it from the file, so no data is lost. Nothing decoded
        // from the range borrows it any more: values are copied out message by message.
        #[allow(unsafe_code)]
        let _ = unsafe {
            self.map.unchecked_advise_range(
                memmap2::UncheckedAdvice::DontNeed,
                offset,
                end - offset,
            )
        };
    }
}

/// The largest chunk this reader decompresses, and the largest expansion it believes.
const MAX_CHUNK_BYTES: u64 = 1 << 30;
const MAX_EXPANSION: u64 = 1024;

/// Walks the top-level records of a file before the mcap crate sees it: every record must fit
/// in the file, and every chunk's declared sizes must be consistent with its record and
/// plausible (at most [`MAX_CHUNK_BYTES`] uncompressed, at most [`MAX_EXPANSION`] times its
/// compressed size). The mcap crate allocates a chunk's declared uncompressed size before
/// decompressing, so a corrupt size field in a small file could ask for gigabytes; and an
/// inconsistent records length makes it panic. The walk touches only record headers, and
/// with `walk_chunks` also the records inside every chunk ([`check_chunk`]); a reader that
/// decodes only some chunks checks those itself, so that unread chunks stay undecompressed.
fn check_records(
    file: &str,
    buf: &[u8],
    walk_chunks: bool,
    release: &dyn Fn(usize, usize),
) -> Result<()> {
    let bad = |message: String| IngestError::Mcap {
        file: file.to_string(),
        message,
    };
    let u64_at = |at: usize| -> Option<u64> {
        buf.get(at..at + 8)
            .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
    };
    let end = buf.len() - mcap::MAGIC.len();
    let mut pos = mcap::MAGIC.len();
    // Where each record starts, in file order, for the footer's offsets below.
    let mut starts = Vec::new();
    while pos < end {
        let op = buf[pos];
        starts.push(pos);
        let len = u64_at(pos + 1).filter(|_| pos + 9 <= end).ok_or_else(|| {
            bad(format!(
                "record header at byte {pos} is cut off by the end of the file"
            ))
        })?;
        let body = pos + 9;
        if len > (end - body) as u64 {
            return Err(bad(format!(
                "record (opcode 0x{op:02x}) at byte {pos} declares {len} bytes, but only {} remain",
                end - body
            )));
        }
        let len = len as usize;
        if op != 0x06 {
            check_fields(op, &buf[body..body + len])
                .map_err(|m| bad(format!("record (opcode 0x{op:02x}) at byte {pos}: {m}")))?;
        }
        if op == 0x06 {
            // Chunk: start, end, uncompressed size, CRC, compression, records length, records.
            let field = |at: usize| u64_at(body + at).filter(|_| at + 8 <= len);
            let uncompressed = field(16);
            let clen = buf
                .get(body + 28..body + 32)
                .filter(|_| 32 <= len)
                .map(|b| u32::from_le_bytes(b.try_into().expect("4 bytes")) as usize);
            let records = clen.and_then(|c| field(32 + c).map(|r| (c, r)));
            let (Some(uncompressed), Some((clen, records))) = (uncompressed, records) else {
                return Err(bad(format!(
                    "chunk at byte {pos}: its header does not fit in its record"
                )));
            };
            if records > (len - 40 - clen) as u64 {
                return Err(bad(format!(
                    "chunk at byte {pos} declares {records} bytes of records in a record of {len} bytes"
                )));
            }
            if uncompressed > MAX_CHUNK_BYTES
                || uncompressed > MAX_EXPANSION.saturating_mul(records.max(1)) + (1 << 20)
            {
                return Err(bad(format!(
                    "chunk at byte {pos} declares {uncompressed} bytes uncompressed from {records} compressed: implausible (limits {MAX_CHUNK_BYTES} bytes, {MAX_EXPANSION}× expansion); the file is corrupt"
                )));
            }
            if walk_chunks {
                check_chunk(file, buf, pos)?;
                // The walk read the whole chunk; give its pages back as the decode will.
                release(pos, 9 + len);
            }
        }
        pos = body + len;
    }
    // The summary reader takes the footer from its fixed place before the closing magic and
    // parses records from the footer's summary offsets, so both must be where this walk
    // found records: otherwise it parses unchecked bytes (found by the fuzzer).
    let footer = end
        .checked_sub(FOOTER_LEN)
        .filter(|f| starts.last() == Some(f) && buf[*f] == 0x02);
    let Some(footer) = footer else {
        return Err(bad(
            "the last record before the closing magic is not a footer (opcode 0x02, 29 bytes); the file is corrupt".into(),
        ));
    };
    for (name, at) in [("summary start", 9), ("summary offset start", 17)] {
        let offset = u64_at(footer + at).expect("the footer is 29 bytes");
        if offset != 0 && starts.binary_search(&(offset as usize)).is_err() {
            return Err(bad(format!(
                "the footer's {name} ({offset}) is not the start of a record; the file is corrupt"
            )));
        }
    }
    Ok(())
}

/// A footer record: opcode, length, summary start, summary offset start, summary CRC.
const FOOTER_LEN: usize = 1 + 8 + 8 + 8 + 4;

/// A summary index must point inside the file. The mcap crate adds offset and length
/// unchecked (an overflow panic with debug assertions, a wrapped range without; found by the
/// `mcap_ingest` fuzz target), so the range is checked here first.
fn index_in_file(
    file: &str,
    kind: &str,
    name: &str,
    offset: u64,
    length: u64,
    file_len: usize,
) -> Result<()> {
    match offset.checked_add(length) {
        Some(end) if end <= file_len as u64 => Ok(()),
        _ => Err(IngestError::Mcap {
            file: file.to_string(),
            message: format!(
                "the {kind} index for `{name}` points at bytes {offset}+{length}, outside the file ({file_len} bytes); the summary is corrupt"
            ),
        }),
    }
}

thread_local! {
    static CATCHING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Whether the current thread is inside a parse of untrusted bytes whose panics this crate
/// catches and returns as errors. The error already says what failed, so a binary's panic
/// hook can use this to keep Rust's panic message (which reads like a crash) off the
/// terminal.
pub fn panic_becomes_error() -> bool {
    CATCHING.with(|c| c.get())
}

/// Runs a parse of untrusted bytes, turning a panic inside the mcap crate (known to happen on
/// inconsistent chunk sizes, upstream #1814) into an error.
fn guarded<T>(file: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
    guarded_by(f, |message| IngestError::Mcap {
        file: file.to_string(),
        message: format!("the MCAP parser failed on this file ({message})"),
    })
}

/// [`guarded`] for any parser of untrusted bytes: a panic becomes `on_panic(its message)`.
pub(crate) fn guarded_by<T>(
    f: impl FnOnce() -> Result<T>,
    on_panic: impl FnOnce(String) -> IngestError,
) -> Result<T> {
    let outer = CATCHING.with(|c| c.replace(true));
    let caught = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    CATCHING.with(|c| c.set(outer));
    caught.unwrap_or_else(|p| Err(on_panic(panic_text(p.as_ref()))))
}

/// The message of a caught panic.
fn panic_text(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<String>()
        .cloned()
        .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "unknown panic".into())
}

fn mcap_err(file: &str, e: mcap::McapError) -> IngestError {
    IngestError::Mcap {
        file: file.to_string(),
        message: e.to_string(),
    }
}

/// How one channel's messages are decoded.
enum Decoder {
    Json,
    Protobuf(MessageDescriptor),
}

impl Decoder {
    fn for_channel(file: &str, signal: Canonical, ch: &mcap::Channel) -> Result<Decoder> {
        let bad = |message: String| IngestError::Decode {
            file: file.to_string(),
            channel: signal.name().to_string(),
            topic: ch.topic.clone(),
            encoding: ch.message_encoding.clone(),
            message,
        };
        match ch.message_encoding.as_str() {
            "json" => match &ch.schema {
                Some(s) if !(s.encoding == "jsonschema" || s.encoding.is_empty()) => Err(bad(
                    format!("JSON messages with schema encoding `{}`", s.encoding),
                )),
                _ => Ok(Decoder::Json),
            },
            "protobuf" => {
                let schema = ch
                    .schema
                    .as_ref()
                    .ok_or_else(|| bad("protobuf channel without a schema".into()))?;
                // prost-reflect panics on some malformed descriptor sets (an index out of
                // bounds while it builds names; found by the `mcap_ingest` fuzz target), so
                // the decode gets its own boundary and the error names the schema.
                let decoded = std::panic::catch_unwind(|| {
                    DescriptorPool::decode(schema.data.as_ref())
                })
                .map_err(|p| {
                    bad(format!(
                        "schema `{}` is a malformed FileDescriptorSet (the descriptor decoder failed: {})",
                        schema.name,
                        panic_text(p.as_ref())
                    ))
                })?;
                let pool = decoded.map_err(|e| {
                    bad(format!(
                        "schema `{}` is not a FileDescriptorSet: {e}",
                        schema.name
                    ))
                })?;
                let desc = pool
                    .get_message_by_name(&schema.name)
                    .ok_or_else(|| bad(format!("schema has no message `{}`", schema.name)))?;
                Ok(Decoder::Protobuf(desc))
            }
            other => Err(bad(format!(
                "unsupported message encoding `{other}` (json, protobuf)"
            ))),
        }
    }

    /// Decodes one message and returns the mean of the numeric values at `paths`.
    fn extract(&self, data: &[u8], paths: &[Vec<String>]) -> std::result::Result<f64, String> {
        let mut sum = 0.0;
        match self {
            Decoder::Json => {
                let v: serde_json::Value =
                    serde_json::from_slice(data).map_err(|e| format!("invalid JSON: {e}"))?;
                for path in paths {
                    sum += json_number(&v, path)?;
                }
            }
            Decoder::Protobuf(desc) => {
                let m = DynamicMessage::decode(desc.clone(), data)
                    .map_err(|e| format!("invalid protobuf `{}`: {e}", desc.full_name()))?;
                for path in paths {
                    sum += proto_number(&m, path)?;
                }
            }
        }
        Ok(sum / paths.len() as f64)
    }
}

fn json_number(v: &serde_json::Value, path: &[String]) -> std::result::Result<f64, String> {
    let mut cur = v;
    for seg in path {
        cur = match cur {
            serde_json::Value::Object(o) => o.get(seg),
            serde_json::Value::Array(a) => seg.parse::<usize>().ok().and_then(|i| a.get(i)),
            _ => None,
        }
        .ok_or_else(|| format!("no field `{}`", path.join(".")))?;
    }
    match cur {
        serde_json::Value::Number(n) => n
            .as_f64()
            .ok_or_else(|| format!("field `{}` is not a finite number", path.join("."))),
        serde_json::Value::Bool(b) => Ok(f64::from(u8::from(*b))),
        other => Err(format!(
            "field `{}` is {other}, not a number",
            path.join(".")
        )),
    }
}

fn proto_number(m: &DynamicMessage, path: &[String]) -> std::result::Result<f64, String> {
    let missing = || format!("no field `{}`", path.join("."));
    let (first, rest) = path.split_first().ok_or_else(missing)?;
    if m.descriptor().get_field_by_name(first).is_none() {
        return Err(missing());
    }
    let mut cur: PValue = m.get_field_by_name(first).ok_or_else(missing)?.into_owned();
    for seg in rest {
        cur = match cur {
            PValue::Message(inner) => {
                if inner.descriptor().get_field_by_name(seg).is_none() {
                    return Err(missing());
                }
                inner
                    .get_field_by_name(seg)
                    .ok_or_else(missing)?
                    .into_owned()
            }
            PValue::List(list) => seg
                .parse::<usize>()
                .ok()
                .and_then(|i| list.into_iter().nth(i))
                .ok_or_else(missing)?,
            _ => return Err(missing()),
        };
    }
    Ok(match cur {
        PValue::F64(x) => x,
        PValue::F32(x) => f64::from(x),
        PValue::I32(x) => f64::from(x),
        PValue::U32(x) => f64::from(x),
        PValue::I64(x) => x as f64,
        PValue::U64(x) => x as f64,
        PValue::Bool(b) => f64::from(u8::from(b)),
        PValue::EnumNumber(x) => f64::from(x),
        other => {
            return Err(format!(
                "field `{}` is {other:?}, not a number",
                path.join(".")
            ));
        }
    })
}

/// What to extract from one topic: for each signal on it, its field paths.
type Targets = HashMap<String, Vec<(Canonical, Vec<Vec<String>>)>>;

fn targets(map: &ChannelMap) -> Targets {
    let mut t: Targets = HashMap::new();
    for (c, spec) in &map.signals {
        let paths = spec
            .mcap_fields()
            .iter()
            .map(|f| f.split('.').map(str::to_string).collect())
            .collect();
        t.entry(spec.topic.clone().unwrap_or_default())
            .or_default()
            .push((*c, paths));
    }
    t
}

/// A field of an MCAP record, as far as its length matters.
#[derive(Clone, Copy)]
enum Field {
    Fixed(usize),
    /// A string or byte array with a u32 length prefix.
    Bytes32,
    /// A byte array with a u64 length prefix.
    Bytes64,
    /// A map or array with a u32 byte-length prefix and fixed-size entries.
    Block32,
    /// A map of strings to strings with a u32 byte-length prefix.
    StringMap,
}

/// The fields of the records whose variable-length fields the mcap crate reads (MCAP spec),
/// up to the last such field; `None` for records without any (footer, summary offset, data
/// end) and for the chunk, which is checked on its own.
fn field_layout(op: u8) -> Option<&'static [Field]> {
    use Field::*;
    Some(match op {
        0x01 => &[Bytes32, Bytes32],
        0x03 => &[Fixed(2), Bytes32, Bytes32, Bytes32],
        0x04 => &[Fixed(4), Bytes32, Bytes32, StringMap],
        0x07 => &[Fixed(2), Block32],
        0x08 => &[Fixed(32), Block32, Fixed(8), Bytes32],
        0x09 => &[Fixed(16), Bytes32, Bytes32, Bytes64],
        0x0a => &[Fixed(40), Bytes32, Bytes32],
        0x0b => &[Fixed(42), Block32],
        0x0c => &[Bytes32, StringMap],
        0x0d => &[Fixed(16), Bytes32],
        _ => return None,
    })
}

/// Checks that every length prefix in a record's body fits in the body. The mcap crate
/// (through binrw) reserves a string's or byte array's declared length before reading it,
/// so a 3 GB length in a 100-byte summary record allocated 3 GB, and a u64 attachment length
/// can abort the process; the `mcap_ingest` fuzz target under AddressSanitizer found this.
fn check_fields(op: u8, body: &[u8]) -> std::result::Result<(), String> {
    let Some(layout) = field_layout(op) else {
        return Ok(());
    };
    let len_at = |at: usize, width: usize| -> std::result::Result<u64, String> {
        let b = body.get(at..at + width).ok_or_else(|| {
            format!(
                "its fields run past its end ({} bytes); the file is corrupt",
                body.len()
            )
        })?;
        let mut v = [0u8; 8];
        v[..width].copy_from_slice(b);
        Ok(u64::from_le_bytes(v))
    };
    // The field whose `width`-byte length prefix is at `at`, which must end by `end`:
    // returns where it ends.
    let field = |at: usize, width: usize, end: usize| -> std::result::Result<usize, String> {
        let n = len_at(at, width)?;
        let start = at + width;
        let room = end.saturating_sub(start);
        if n > room as u64 {
            Err(format!(
                "a length at byte {at} of the record declares {n} bytes, but only {room} remain; the file is corrupt"
            ))
        } else {
            Ok(start + n as usize)
        }
    };
    let mut at = 0usize;
    for f in layout {
        at = match *f {
            Field::Fixed(n) => {
                // An empty read: it fails only when the fixed field starts past the end.
                len_at(at, 0)?;
                at + n
            }
            Field::Bytes32 | Field::Block32 => field(at, 4, body.len())?,
            Field::Bytes64 => field(at, 8, body.len())?,
            Field::StringMap => {
                let end = field(at, 4, body.len())?;
                let mut p = at + 4;
                while p < end {
                    p = field(p, 4, end)?;
                }
                end
            }
        };
    }
    Ok(())
}

/// The compression, the compressed records and the declared uncompressed size of the chunk
/// record at `pos`; `None` when they do not fit in the file.
fn chunk_contents(buf: &[u8], pos: usize) -> Option<(&[u8], &[u8], u64)> {
    let body = pos.checked_add(9)?;
    let u64_at = |at: usize| -> Option<u64> {
        Some(u64::from_le_bytes(
            buf.get(at..at.checked_add(8)?)?.try_into().ok()?,
        ))
    };
    let uncompressed = u64_at(body + 16)?;
    let clen = u32::from_le_bytes(buf.get(body + 28..body + 32)?.try_into().ok()?) as usize;
    let compression = buf.get(body + 32..(body + 32).checked_add(clen)?)?;
    let start = body + 40 + clen;
    let records = usize::try_from(u64_at(start - 8)?).ok()?;
    let data = buf.get(start..start.checked_add(records)?)?;
    Some((compression, data, uncompressed))
}

/// Checks the records inside the chunk record at `pos` before the mcap crate decodes it (see
/// [`check_chunk_records`]). `pos` may come from a summary's chunk index, so it is not
/// trusted to point at a chunk.
fn check_chunk(file: &str, buf: &[u8], pos: usize) -> Result<()> {
    let bad = |message: String| IngestError::Mcap {
        file: file.to_string(),
        message,
    };
    if buf.get(pos) != Some(&0x06) {
        return Err(bad(format!(
            "a chunk index points at byte {pos}, where there is no chunk; the summary is corrupt"
        )));
    }
    let (compression, data, uncompressed) = chunk_contents(buf, pos).ok_or_else(|| {
        bad(format!(
            "chunk at byte {pos}: its header does not fit in its record"
        ))
    })?;
    check_chunk_records(compression, data, uncompressed)
        .map_err(|m| bad(format!("chunk at byte {pos}: {m}")))
}

/// Walks the records inside one chunk as they decompress, without keeping them: each must
/// fit in what the chunk declares uncompressed. The mcap crate reserves a record's declared
/// length before reading it, so a corrupt length inside a chunk (which no outer check sees,
/// and a chunk CRC of 0 does not guard) would abort the process on allocation; the
/// `mcap_ingest` fuzz target found this. A stream that fails to decompress is left to the
/// mcap crate, whose error names it; an unknown compression likewise.
fn check_chunk_records(
    compression: &[u8],
    data: &[u8],
    uncompressed: u64,
) -> std::result::Result<(), String> {
    use std::io::Read;
    let reader: Box<dyn Read + '_> = match compression {
        b"" => Box::new(data),
        b"zstd" => match zstd::stream::read::Decoder::new(data) {
            Ok(d) => Box::new(d),
            Err(_) => return Ok(()),
        },
        b"lz4" => match lz4::Decoder::new(data) {
            Ok(d) => Box::new(d),
            Err(_) => return Ok(()),
        },
        _ => return Ok(()),
    };
    let mut reader = reader.take(uncompressed);
    let mut offset = 0u64;
    loop {
        let mut header = [0u8; 9];
        let mut got = 0;
        while got < header.len() {
            match reader.read(&mut header[got..]) {
                Ok(0) => break,
                Ok(n) => got += n,
                Err(_) => return Ok(()),
            }
        }
        if got == 0 {
            return Ok(());
        }
        let remaining = uncompressed - offset - got as u64;
        if got < header.len() {
            return Err(format!(
                "the record header at byte {offset} of its {uncompressed} uncompressed bytes is cut off"
            ));
        }
        let len = u64::from_le_bytes(header[1..].try_into().expect("8 bytes"));
        if len > remaining {
            return Err(format!(
                "the record (opcode 0x{:02x}) at byte {offset} of its {uncompressed} uncompressed bytes declares {len} bytes, but only {remaining} remain; the file is corrupt",
                header[0]
            ));
        }
        if field_layout(header[0]).is_some() {
            let mut body = Vec::new();
            match (&mut reader).take(len).read_to_end(&mut body) {
                Ok(n) if n as u64 == len => {}
                _ => return Ok(()),
            }
            check_fields(header[0], &body).map_err(|m| {
                format!(
                    "the record (opcode 0x{:02x}) at byte {offset} of its uncompressed bytes: {m}",
                    header[0]
                )
            })?;
        } else {
            match std::io::copy(&mut (&mut reader).take(len), &mut std::io::sink()) {
                Ok(n) if n == len => {}
                _ => return Ok(()),
            }
        }
        offset += 9 + len;
    }
}

/// Everything checked before the mcap crate sees the bytes: both magics (the summary reader
/// looks only at the end of the file) and the record and chunk sizes, with `walk_chunks` the
/// records inside every chunk too. Every path that hands untrusted bytes to the mcap crate
/// calls this first.
fn check_structure(
    file: &str,
    buf: &[u8],
    walk_chunks: bool,
    release: &dyn Fn(usize, usize),
) -> Result<()> {
    // The summary reader looks only at the end of the file; check both magics ourselves.
    let bad = |message: String| IngestError::Mcap {
        file: file.to_string(),
        message,
    };
    if !buf.starts_with(mcap::MAGIC) {
        return Err(bad(format!(
            "does not start with the MCAP magic \"\\x89MCAP0\\r\\n\" (first bytes {}): another format?",
            buf.iter()
                .take(8)
                .map(|b| format!("{b:02x}"))
                .collect::<Vec<_>>()
                .join(" ")
        )));
    }
    if !buf.ends_with(mcap::MAGIC) {
        return Err(bad(format!(
            "does not end with the MCAP magic: the file is truncated ({} bytes) or still being written",
            buf.len()
        )));
    }
    check_records(file, buf, walk_chunks, release)
}

/// Reads the mapped signals of an MCAP log, in file order (sorting is the checks' job).
pub fn read(path: &Path, map: &ChannelMap) -> Result<(BTreeMap<Canonical, RawSeries>, LogMeta)> {
    let file = path.display().to_string();
    let mapped = Mapped::open(path)?;
    if let Some((bytes, recovered)) = recover_prefix(mapped.bytes()) {
        let (series, mut meta) = guarded(&file, || read_bytes(&file, &bytes, map, &|_, _| {}))?;
        meta.recovered = Some(recovered);
        return Ok((series, meta));
    }
    guarded(&file, || {
        read_bytes(&file, mapped.bytes(), map, &|o, l| mapped.release(o, l))
    })
}

fn read_bytes(
    file: &str,
    buf: &[u8],
    map: &ChannelMap,
    release: &dyn Fn(usize, usize),
) -> Result<(BTreeMap<Canonical, RawSeries>, LogMeta)> {
    check_structure(file, buf, false, release)?;
    let targets = targets(map);
    let mut out: BTreeMap<Canonical, RawSeries> = map
        .signals
        .keys()
        .map(|c| (*c, RawSeries::default()))
        .collect();
    let mut decoders: HashMap<u16, Arc<Decoder>> = HashMap::new();
    let mut seen_topics: BTreeMap<String, ()> = BTreeMap::new();
    let mut handle =
        |msg: &mcap::Message, decoders: &mut HashMap<u16, Arc<Decoder>>| -> Result<()> {
            let Some(sigs) = targets.get(&msg.channel.topic) else {
                return Ok(());
            };
            for (signal, paths) in sigs {
                let dec = match decoders.get(&msg.channel.id) {
                    Some(d) => d.clone(),
                    None => {
                        let d = Arc::new(Decoder::for_channel(file, *signal, &msg.channel)?);
                        decoders.insert(msg.channel.id, d.clone());
                        d
                    }
                };
                let value =
                    dec.extract(&msg.data, paths)
                        .map_err(|message| IngestError::Decode {
                            file: file.to_string(),
                            channel: signal.name().to_string(),
                            topic: msg.channel.topic.clone(),
                            encoding: msg.channel.message_encoding.clone(),
                            message: format!(
                                "message {} at log time {} ns: {message}",
                                msg.sequence, msg.log_time
                            ),
                        })?;
                let series = out
                    .get_mut(signal)
                    .expect("every mapped signal has a series");
                series
                    .time_ns
                    .push(i64::try_from(msg.log_time).unwrap_or(i64::MAX));
                series.values.push(value);
            }
            Ok(())
        };

    let summary = mcap::Summary::read(buf).map_err(|e| mcap_err(file, e))?;
    let mut meta = LogMeta::default();
    match summary {
        Some(s) if !s.chunk_indexes.is_empty() => {
            for ch in s.channels.values() {
                seen_topics.insert(ch.topic.clone(), ());
            }
            let wanted: Vec<u16> = s
                .channels
                .values()
                .filter(|c| targets.contains_key(&c.topic))
                .map(|c| c.id)
                .collect();
            for idx in &s.chunk_indexes {
                // The chunk index lists the channels a chunk holds: skip the others unread.
                if !idx.message_index_offsets.is_empty()
                    && !idx
                        .message_index_offsets
                        .keys()
                        .any(|id| wanted.contains(id))
                {
                    continue;
                }
                check_chunk(file, buf, idx.chunk_start_offset as usize)?;
                for msg in s.stream_chunk(buf, idx).map_err(|e| mcap_err(file, e))? {
                    let msg = msg.map_err(|e| mcap_err(file, e))?;
                    handle(&msg, &mut decoders)?;
                }
                release(idx.chunk_start_offset as usize, idx.chunk_length as usize);
            }
            for idx in &s.metadata_indexes {
                index_in_file(
                    file,
                    "metadata",
                    &idx.name,
                    idx.offset,
                    idx.length,
                    buf.len(),
                )?;
                let m = mcap::read::metadata(buf, idx).map_err(|e| mcap_err(file, e))?;
                meta.metadata.insert(m.name, m.metadata);
            }
            for idx in &s.attachment_indexes {
                index_in_file(
                    file,
                    "attachment",
                    &idx.name,
                    idx.offset,
                    idx.length,
                    buf.len(),
                )?;
                let a = mcap::read::attachment(buf, idx).map_err(|e| mcap_err(file, e))?;
                meta.attachments.push(Attachment {
                    name: a.name,
                    media_type: a.media_type,
                    data: a.data.into_owned(),
                });
            }
        }
        _ => {
            // This reader decompresses every chunk, so every chunk is checked first.
            check_records(file, buf, true, release)?;
            for msg in mcap::MessageStream::new(buf).map_err(|e| mcap_err(file, e))? {
                let msg = msg.map_err(|e| mcap_err(file, e))?;
                seen_topics.insert(msg.channel.topic.clone(), ());
                handle(&msg, &mut decoders)?;
            }
            // Metadata and attachments are top-level records: one more pass without decompressing.
            for rec in mcap::read::LinearReader::new(buf).map_err(|e| mcap_err(file, e))? {
                match rec.map_err(|e| mcap_err(file, e))? {
                    mcap::records::Record::Metadata(m) => {
                        meta.metadata.insert(m.name, m.metadata);
                    }
                    mcap::records::Record::Attachment { header, data, .. } => {
                        meta.attachments.push(Attachment {
                            name: header.name,
                            media_type: header.media_type,
                            data: data.into_owned(),
                        })
                    }
                    _ => {}
                }
            }
        }
    }
    for (c, spec) in &map.signals {
        let topic = spec.topic.clone().unwrap_or_default();
        if !seen_topics.contains_key(&topic) {
            let known: Vec<&str> = seen_topics.keys().map(String::as_str).collect();
            return Err(IngestError::Channel {
                file: file.to_string(),
                channel: c.name().to_string(),
                message: format!(
                    "topic `{topic}` is not in the log (topics: {})",
                    known.join(", ")
                ),
            });
        }
    }
    Ok((out, meta))
}

/// One channel of a log as `inspect` lists it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TopicInfo {
    pub topic: String,
    pub schema: String,
    pub schema_encoding: String,
    pub message_encoding: String,
    pub messages: u64,
    pub start_s: f64,
    pub end_s: f64,
    pub rate_hz: f64,
    /// Messages whose log time is before the previous message's on the topic.
    pub out_of_order: u64,
    /// Messages equal to the previous one on the topic (log time and bytes).
    pub duplicates: u64,
    /// Intervals between the topic's messages (in log-time order) longer than three times
    /// its median interval, and the longest interval, s.
    pub gaps: u64,
    pub longest_interval_s: f64,
}

/// What `sandvib inspect LOG.mcap` prints: one line a topic, then metadata and attachments.
pub fn inspect_text(path: &Path, topics: &[TopicInfo], meta: &LogMeta) -> String {
    use std::fmt::Write;
    let mut s = format!("{}: MCAP, {} channel(s)\n", path.display(), topics.len());
    if let Some(r) = meta.recovered {
        let _ = writeln!(
            s,
            "  cut short: the complete records end at byte {} of {}; listed up to there",
            r.kept_bytes, r.file_bytes
        );
    }
    s += "  topic                    schema                       encoding   messages  span [s] rate [Hz]  order  dups  gaps   gap [s]\n";
    for t in topics {
        let _ = writeln!(
            s,
            "  {:<24} {:<28} {:<9} {:>9} {:>9.3} {:>9.1} {:>6} {:>5} {:>5} {:>9.3}",
            t.topic,
            t.schema,
            t.message_encoding,
            t.messages,
            t.end_s - t.start_s,
            t.rate_hz,
            t.out_of_order,
            t.duplicates,
            t.gaps,
            t.longest_interval_s
        );
    }
    s += "  (order: messages before the previous one's log time; dups: equal to the previous; gaps: intervals over 3× the median, and the longest)\n";
    for (name, m) in &meta.metadata {
        let _ = writeln!(s, "  metadata `{name}`: {m:?}");
    }
    for a in &meta.attachments {
        let _ = writeln!(
            s,
            "  attachment `{}` ({}, {} bytes)",
            a.name,
            a.media_type,
            a.data.len()
        );
    }
    s
}

/// Lists every channel with its message count, span and rate (streams the whole file).
pub fn inspect(path: &Path) -> Result<(Vec<TopicInfo>, LogMeta)> {
    let file = path.display().to_string();
    let mapped = Mapped::open(path)?;
    // A file cut short is listed as far as its complete records go.
    let recovered = recover_prefix(mapped.bytes());
    let buf: &[u8] = recovered
        .as_ref()
        .map_or(mapped.bytes(), |(b, _)| b.as_slice());
    check_structure(&file, buf, true, &|o, l| mapped.release(o, l))?;
    guarded(&file, || {
        let mut by_id: BTreeMap<u16, (TopicInfo, u64, u64)> = BTreeMap::new();
        // Per channel: every log time, and the previous message (time, bytes).
        let mut times: BTreeMap<u16, Vec<u64>> = BTreeMap::new();
        let mut last: BTreeMap<u16, (u64, Vec<u8>)> = BTreeMap::new();
        for msg in mcap::MessageStream::new(buf).map_err(|e| mcap_err(&file, e))? {
            let msg = msg.map_err(|e| mcap_err(&file, e))?;
            let e = by_id.entry(msg.channel.id).or_insert_with(|| {
                let (schema, enc) = msg
                    .channel
                    .schema
                    .as_ref()
                    .map_or((String::new(), String::new()), |s| {
                        (s.name.clone(), s.encoding.clone())
                    });
                (
                    TopicInfo {
                        topic: msg.channel.topic.clone(),
                        schema,
                        schema_encoding: enc,
                        message_encoding: msg.channel.message_encoding.clone(),
                        messages: 0,
                        start_s: 0.0,
                        end_s: 0.0,
                        rate_hz: 0.0,
                        out_of_order: 0,
                        duplicates: 0,
                        gaps: 0,
                        longest_interval_s: 0.0,
                    },
                    u64::MAX,
                    0,
                )
            });
            if let Some((t, data)) = last.get(&msg.channel.id) {
                if msg.log_time < *t {
                    e.0.out_of_order += 1;
                }
                if msg.log_time == *t && data.as_slice() == &*msg.data {
                    e.0.duplicates += 1;
                }
            }
            last.insert(msg.channel.id, (msg.log_time, msg.data.to_vec()));
            times.entry(msg.channel.id).or_default().push(msg.log_time);
            e.0.messages += 1;
            e.1 = e.1.min(msg.log_time);
            e.2 = e.2.max(msg.log_time);
        }
        let t0 = by_id.values().map(|e| e.1).min().unwrap_or(0);
        for (id, t) in &mut times {
            t.sort_unstable();
            let mut d: Vec<f64> = t.windows(2).map(|w| (w[1] - w[0]) as f64 * 1e-9).collect();
            d.retain(|x| *x > 0.0);
            let Some(e) = by_id.get_mut(id) else { continue };
            e.0.longest_interval_s = d.iter().copied().fold(0.0, f64::max);
            if let Some(med) = sandvib_model::signal::median(&mut d.clone()) {
                e.0.gaps = d.iter().filter(|x| **x > 3.0 * med).count() as u64;
            }
        }
        let infos = by_id
            .into_values()
            .map(|(mut info, lo, hi)| {
                info.start_s = (lo - t0) as f64 * 1e-9;
                info.end_s = (hi - t0) as f64 * 1e-9;
                let span = info.end_s - info.start_s;
                info.rate_hz = if span > 0.0 {
                    (info.messages - 1) as f64 / span
                } else {
                    0.0
                };
                info
            })
            .collect();
        let empty = ChannelMap {
            csv: Default::default(),
            signals: BTreeMap::new(),
        };
        let (_, mut meta) = read_bytes(&file, buf, &empty, &|_, _| {})?;
        meta.recovered = recovered.as_ref().map(|r| r.1);
        Ok((infos, meta))
    })
}
