//! ASAM MDF 4 logs (`.mf4`, `.mdf` of version 4.x), as Vector CANape, ETAS INCA and
//! stand-alone loggers write them, through the `falcon_mdf` crate.
//!
//! Why `falcon_mdf`: it reads sorted and unsorted data groups, DT/DZ/DL/HL chains with plain
//! and transposed deflate, invalidation bits and every conversion we meet (identity, linear,
//! rational, tables), is checked against asammdf, returns errors instead of panicking on
//! mutated files, and streams a channel group a bounded window at a time, so that a large
//! file does not have to fit in memory. Its default features pull rayon (already in the
//! build for identification) and memory mapping; nothing else is enabled.
//!
//! A channel map names each canonical signal's `channel` (or `channels`, averaged) and, when
//! the name is in several channel groups, the `group` (acquisition name or source name).
//! Time is each group's master channel, offset by the file's start time, so that the samples
//! carry wall-clock ns like MCAP log times. The channel's unit string from the file must
//! match the map's `unit`.

use crate::config::{Canonical, ChannelMap, ChannelSpec};
use crate::error::{IngestError, Result};
use crate::raw::RawSeries;
use falcon_mdf::Mf4File;
use falcon_mdf::model::{Channel, ChannelGroup};
use std::collections::BTreeMap;
use std::path::Path;

/// Samples per streamed window: 64 Ki records of a few channels keep a window at a few MB.
const WINDOW: usize = 1 << 16;

fn channel_err(file: &str, signal: Canonical, message: String) -> IngestError {
    IngestError::Channel {
        file: file.to_string(),
        channel: signal.name().to_string(),
        message,
    }
}

/// The names a group answers to in a map's `group`: its acquisition name and its source's
/// name and path.
fn group_names(cg: &ChannelGroup) -> Vec<String> {
    let mut names = vec![cg.acquisition_name.clone()];
    if let Some(s) = &cg.source {
        names.push(s.name.clone());
        names.push(s.path.clone());
    }
    names.retain(|n| !n.is_empty());
    names
}

/// A group's label in messages.
fn group_label(file: &Mf4File, ch: &Channel) -> String {
    let cg = group_of(file, ch);
    match group_names(cg).first() {
        Some(n) => format!("`{n}`"),
        None => format!("{}:{}", ch.data_group_index, ch.channel_group_index),
    }
}

fn group_of<'a>(file: &'a Mf4File, ch: &Channel) -> &'a ChannelGroup {
    &file.data_groups()[ch.data_group_index].channel_groups[ch.channel_group_index]
}

/// The name a channel has in the file. falcon_mdf names a structure's member `PARENT.member`
/// unless the member's name already starts with `PARENT.`; a writer that names a member
/// after another structure (a CANedge's `LIN_TransmissionError` holds members named
/// `LIN_ReceiveError.BusChannel`) gets `LIN_TransmissionError.LIN_ReceiveError.BusChannel`,
/// a name neither the file, the writer nor asammdf uses. The member's own name is given back
/// where the part after the parent's name is itself qualified by a structure that is not a
/// channel of the group.
pub fn file_name<'a>(cg: &ChannelGroup, c: &'a Channel) -> &'a str {
    for p in &cg.channels {
        let Some(rest) = c
            .name
            .strip_prefix(p.name.as_str())
            .and_then(|r| r.strip_prefix('.'))
        else {
            continue;
        };
        let Some((head, _)) = rest.split_once('.') else {
            continue;
        };
        let nested = format!("{}.{head}", p.name);
        if head != p.name && !cg.channels.iter().any(|o| o.name == nested) {
            return rest;
        }
    }
    &c.name
}

/// Whether a channel holds numbers (integers or floats; a value-to-text conversion on top
/// still has numbers underneath).
fn numeric(c: &Channel) -> bool {
    use falcon_mdf::blocks::channel::DataType as T;
    matches!(
        c.data_type,
        T::UIntLe | T::UIntBe | T::IntLe | T::IntBe | T::FloatLe | T::FloatBe
    )
}

/// Opens an MDF 4 file; a file that is not one, or is damaged, is an error naming it.
pub fn open(path: &Path) -> Result<Mf4File> {
    let file = path.display().to_string();
    Mf4File::open(path).map_err(|e| IngestError::Mdf {
        file,
        message: e.to_string(),
    })
}

/// The data channel `name` for `signal`, in `group` when given.
fn find<'a>(
    file: &str,
    mdf: &'a Mf4File,
    signal: Canonical,
    name: &str,
    group: Option<&str>,
) -> Result<&'a Channel> {
    // By the name falcon_mdf gives, or by the name in the file (`file_name`).
    let mut all: Vec<&Channel> = mdf
        .find_channels(name)
        .into_iter()
        .filter(|c| !c.is_master())
        .collect();
    if all.is_empty() {
        all = mdf
            .data_groups()
            .iter()
            .flat_map(|dg| &dg.channel_groups)
            .flat_map(|cg| cg.channels.iter().filter(move |c| file_name(cg, c) == name))
            .filter(|c| !c.is_master())
            .collect();
    }
    let hits: Vec<&Channel> = match group {
        None => all.clone(),
        Some(g) => all
            .iter()
            .copied()
            .filter(|c| group_names(group_of(mdf, c)).iter().any(|n| n == g))
            .collect(),
    };
    match (hits.as_slice(), group) {
        ([one], _) => Ok(one),
        ([], None) => Err(channel_err(
            file,
            signal,
            format!(
                "channel `{name}` is not in the file ({} channels; `sandvib inspect` lists them)",
                mdf.channel_count()
            ),
        )),
        ([], Some(g)) => Err(channel_err(
            file,
            signal,
            if all.is_empty() {
                format!("channel `{name}` is not in the file")
            } else {
                format!(
                    "channel `{name}` is not in group `{g}`; it is in {}",
                    all.iter()
                        .map(|c| group_label(mdf, c))
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            },
        )),
        (many, _) => Err(channel_err(
            file,
            signal,
            format!(
                "channel `{name}` is in {} channel groups ({}); set `group` to one of them",
                many.len(),
                many.iter()
                    .map(|c| group_label(mdf, c))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        )),
    }
}

/// The channels of one signal share one channel group (one time base), and each has the
/// map's unit where the file gives one.
fn check_channels(
    file: &str,
    mdf: &Mf4File,
    signal: Canonical,
    spec: &ChannelSpec,
    chans: &[&Channel],
) -> Result<()> {
    let first = chans[0];
    for c in chans {
        if !numeric(c) {
            return Err(channel_err(
                file,
                signal,
                format!(
                    "channel `{}` ({}) is not numeric: it holds {:?} values; map a channel of numbers",
                    file_name(group_of(mdf, c), c),
                    group_label(mdf, c),
                    c.data_type
                ),
            ));
        }
        if c.data_group_index != first.data_group_index
            || c.channel_group_index != first.channel_group_index
        {
            return Err(channel_err(
                file,
                signal,
                format!(
                    "channels `{}` and `{}` are in different channel groups ({} and {}): averaged channels must share one time base",
                    first.name,
                    c.name,
                    group_label(mdf, first),
                    group_label(mdf, c)
                ),
            ));
        }
        if !c.unit.trim().is_empty() && c.unit.trim() != spec.unit.trim() {
            return Err(channel_err(
                file,
                signal,
                format!(
                    "channel `{}` is in `{}` in the file, the channel map says `{}`",
                    c.name,
                    c.unit.trim(),
                    spec.unit
                ),
            ));
        }
    }
    Ok(())
}

/// Reads one signal: its channel(s) with the group's master time, invalid samples dropped,
/// several channels averaged.
fn read_signal(
    file: &str,
    mdf: &Mf4File,
    signal: Canonical,
    spec: &ChannelSpec,
) -> Result<RawSeries> {
    let names = spec.mdf_channels();
    let chans = names
        .iter()
        .map(|n| find(file, mdf, signal, n, spec.group.as_deref()))
        .collect::<Result<Vec<_>>>()?;
    let first = chans[0];
    check_channels(file, mdf, signal, spec, &chans)?;
    let cg = group_of(mdf, first);
    let master = cg.master_channel().ok_or_else(|| {
        channel_err(
            file,
            signal,
            format!(
                "channel group {} of `{}` has no master (time) channel",
                group_label(mdf, first),
                first.name
            ),
        )
    })?;
    let mut wanted: Vec<Channel> = vec![master.clone()];
    wanted.extend(chans.iter().map(|c| (*c).clone()));
    let decode = |e: falcon_mdf::Mf4Error| {
        channel_err(
            file,
            signal,
            format!("reading `{}`: {e}", names.join("`, `")),
        )
    };
    let start_ns = mdf.start_time().timestamp_ns;
    let mut out = RawSeries {
        time_ns: Vec::with_capacity(cg.sample_count as usize),
        values: Vec::with_capacity(cg.sample_count as usize),
    };
    for window in mdf.signals_chunks(&wanted, WINDOW).map_err(decode)? {
        let window = window.map_err(decode)?;
        let t = window[0].values_f64().map_err(decode)?;
        let cols = window[1..]
            .iter()
            .map(|s| Ok((s.values_f64()?, s.validity())))
            .collect::<std::result::Result<Vec<_>, falcon_mdf::Mf4Error>>()
            .map_err(decode)?;
        let t_valid = window[0].validity();
        for (k, &tk) in t.iter().enumerate() {
            let valid = t_valid.as_ref().is_none_or(|v| v[k])
                && cols.iter().all(|(_, v)| v.as_ref().is_none_or(|v| v[k]));
            if !valid {
                continue;
            }
            if !tk.is_finite() {
                return Err(channel_err(
                    file,
                    signal,
                    format!(
                        "master channel `{}` has time {tk} at sample {k}",
                        master.name
                    ),
                ));
            }
            // A start time near the end of i64's range plus any master time overflows (found
            // by the `mdf_ingest` fuzz target); such a file is refused, not wrapped around.
            let t_ns = (tk * 1e9).round();
            let at = (t_ns.abs() < 9.2e18)
                .then(|| start_ns.checked_add(t_ns as i64))
                .flatten()
                .ok_or_else(|| {
                    channel_err(
                        file,
                        signal,
                        format!(
                            "master channel `{}` at sample {k}: start time {start_ns} ns plus {tk} s is outside the range of ns since 1970",
                            master.name
                        ),
                    )
                })?;
            let sum: f64 = cols.iter().map(|(v, _)| v[k]).sum();
            out.time_ns.push(at);
            out.values.push(sum / cols.len() as f64);
        }
    }
    Ok(out)
}

/// Reads every signal of the map from an MDF 4 file.
pub fn read(path: &Path, map: &ChannelMap) -> Result<BTreeMap<Canonical, RawSeries>> {
    let file = path.display().to_string();
    let mdf = open(path)?;
    let mut out = BTreeMap::new();
    for (signal, spec) in &map.signals {
        out.insert(*signal, read_signal(&file, &mdf, *signal, spec)?);
    }
    Ok(out)
}

/// One channel of `inspect`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ChannelInfo {
    pub name: String,
    pub unit: String,
    pub samples: u64,
    /// Samples per second over the group's span.
    pub rate_hz: Option<f64>,
    /// First and last master time, s.
    pub span_s: Option<(f64, f64)>,
    pub master: bool,
}

/// One channel group of `inspect`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct GroupInfo {
    /// `data group:channel group`.
    pub index: String,
    pub acquisition_name: String,
    pub source: Option<String>,
    pub samples: u64,
    pub channels: Vec<ChannelInfo>,
}

/// What `sandvib inspect X.mf4` shows.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MdfInfo {
    pub version: String,
    /// The recording's start, ns since the Unix epoch.
    pub start_ns: i64,
    pub groups: Vec<GroupInfo>,
    /// Channel groups without channels of their own: variable-length signal data (VLSD),
    /// the bytes of another group's text or byte-array channels. Not listed in `groups`.
    pub vlsd_groups: usize,
}

/// [`inspect`]'s findings as text, one group after another with a line per channel.
pub fn inspect_text(path: &Path, info: &MdfInfo) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{}: MDF {}, started {}, {} channel group(s)",
        path.display(),
        info.version,
        crate::utc::format(info.start_ns),
        info.groups.len()
    );
    if info.vlsd_groups > 0 {
        let _ = writeln!(
            out,
            "  (and {} variable-length signal-data group(s): the bytes of other groups' text and byte-array channels, no channels of their own)",
            info.vlsd_groups
        );
    }
    for g in &info.groups {
        let _ = writeln!(
            out,
            "  group {} `{}`{}: {} samples",
            g.index,
            g.acquisition_name,
            g.source
                .as_ref()
                .map_or(String::new(), |s| format!(" (source `{s}`)")),
            g.samples
        );
        let _ = writeln!(
            out,
            "    {:<24} {:<10} {:>9} {:>9} {:>9}",
            "channel", "unit", "samples", "span [s]", "rate [Hz]"
        );
        for c in &g.channels {
            let _ = writeln!(
                out,
                "    {:<24} {:<10} {:>9} {:>9} {:>9}{}",
                c.name,
                c.unit,
                c.samples,
                c.span_s
                    .map_or("-".into(), |(a, b)| format!("{:.3}", b - a)),
                c.rate_hz.map_or("-".into(), |r| format!("{r:.1}")),
                if c.master { "  (master)" } else { "" }
            );
        }
    }
    out
}

/// Lists the file's groups and channels. Each group's master is read once for the span
/// and rate; the data channels are not decoded.
pub fn inspect(path: &Path) -> Result<MdfInfo> {
    let file = path.display().to_string();
    let mdf = open(path)?;
    let (mut groups, mut vlsd_groups) = (Vec::new(), 0);
    for dg in mdf.data_groups() {
        for cg in &dg.channel_groups {
            if cg.channels.is_empty() {
                vlsd_groups += 1;
                continue;
            }
            let span = match cg.master_channel() {
                Some(m) if cg.sample_count > 0 => {
                    let t = mdf.signal(m).and_then(|s| s.values_f64()).map_err(|e| {
                        IngestError::Mdf {
                            file: file.clone(),
                            message: format!("master channel `{}`: {e}", m.name),
                        }
                    })?;
                    match (t.first(), t.last()) {
                        (Some(&a), Some(&b)) => Some((a, b)),
                        _ => None,
                    }
                }
                _ => None,
            };
            let rate = span.and_then(|(a, b)| {
                (b > a && cg.sample_count > 1).then(|| (cg.sample_count - 1) as f64 / (b - a))
            });
            groups.push(GroupInfo {
                index: format!("{}:{}", cg.data_group_index, cg.index),
                acquisition_name: cg.acquisition_name.clone(),
                source: cg.source.as_ref().map(|s| s.name.clone()),
                samples: cg.sample_count,
                channels: cg
                    .channels
                    .iter()
                    .map(|c| ChannelInfo {
                        name: file_name(cg, c).to_string(),
                        unit: c.unit.clone(),
                        samples: cg.sample_count,
                        rate_hz: rate,
                        span_s: span,
                        master: c.is_master(),
                    })
                    .collect(),
            });
        }
    }
    Ok(MdfInfo {
        version: format!("{}", mdf.version()),
        start_ns: mdf.start_time().timestamp_ns,
        groups,
        vlsd_groups,
    })
}
