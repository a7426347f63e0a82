//! Text as ECU and measurement tools write it. Real DCM, CDFX, A2L and CSV files are often
//! not UTF-8: INCA, CDM and ASCET write Windows-1252 or ISO-8859-1 (°, µ, umlauts), a
//! German-locale CSV export Windows-1252, some tools UTF-16 with a byte-order mark, others
//! UTF-8 with one. [`decode`] reads any of them: a byte-order mark
//! decides; else valid UTF-8 is UTF-8; else the encoding an XML declaration names; else
//! Windows-1252 is assumed (a superset of ISO-8859-1's printable characters), and the result
//! says that it was assumed.

use encoding_rs::{Encoding, UTF_8, WINDOWS_1252};

/// A file's text and how it was decoded.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoded {
    pub text: String,
    /// The encoding's name (`UTF-8`, `UTF-16LE`, `windows-1252`, …).
    pub encoding: &'static str,
    /// Whether the encoding was assumed (no mark, no declaration, not UTF-8).
    pub assumed: bool,
    /// Whether some bytes were not valid in it (replaced by U+FFFD).
    pub replaced: bool,
    /// Whether the file began with a byte-order mark.
    pub bom: bool,
}

impl Decoded {
    /// What to add to a file's name in messages: how it was read, when that is not plain
    /// UTF-8.
    pub fn note(&self) -> Option<String> {
        match (self.encoding, self.assumed) {
            ("UTF-8", _) => None,
            (e, true) => Some(format!("read as {e}: not UTF-8 and no encoding declared")),
            (e, false) => Some(format!("read as {e}")),
        }
    }
}

/// The encoding an XML declaration at the start of `bytes` names, if it is one
/// encoding_rs knows.
fn xml_declared(bytes: &[u8]) -> Option<&'static Encoding> {
    let head = &bytes[..bytes.len().min(256)];
    let head: String = head.iter().map(|&b| b as char).collect();
    let decl = head.strip_prefix("<?xml")?;
    let decl = &decl[..decl.find("?>")?];
    let at = decl.find("encoding")?;
    let rest = decl[at + "encoding".len()..]
        .trim_start()
        .strip_prefix('=')?;
    let rest = rest.trim_start();
    let quote = rest.chars().next().filter(|c| *c == '"' || *c == '\'')?;
    let label = &rest[1..rest[1..].find(quote)? + 1];
    Encoding::for_label(label.as_bytes())
}

/// A file's bytes as text (see the module docs for how the encoding is chosen).
pub fn decode(bytes: &[u8]) -> Decoded {
    let mark = Encoding::for_bom(bytes);
    let (encoding, body, assumed) = if let Some((enc, bom)) = mark {
        (enc, &bytes[bom..], false)
    } else if std::str::from_utf8(bytes).is_ok() {
        (UTF_8, bytes, false)
    } else if let Some(enc) = xml_declared(bytes) {
        (enc, bytes, false)
    } else {
        (WINDOWS_1252, bytes, true)
    };
    let (text, replaced) = encoding.decode_without_bom_handling(body);
    Decoded {
        text: text.into_owned(),
        encoding: encoding.name(),
        assumed,
        replaced,
        bom: mark.is_some(),
    }
}

/// Text in the encoding a file was read in ([`decode`]), its byte-order mark included, so
/// that a file read and written back is the same bytes where its text is the same. `Err`
/// names the first character the encoding cannot hold.
pub fn encode(text: &str, like: &Decoded) -> Result<Vec<u8>, char> {
    let mut out = Vec::with_capacity(text.len() + 3);
    let encoding = Encoding::for_label(like.encoding.as_bytes()).unwrap_or(UTF_8);
    // encoding_rs encodes UTF-16 as UTF-8 (the WHATWG standard has no UTF-16 encoder).
    let utf16 = |big: bool| {
        let mut v = Vec::with_capacity(2 * text.len() + 2);
        let units = like
            .bom
            .then_some(0xFEFF)
            .into_iter()
            .chain(text.encode_utf16());
        for u in units {
            v.extend(if big {
                u.to_be_bytes()
            } else {
                u.to_le_bytes()
            });
        }
        v
    };
    match encoding.name() {
        "UTF-16LE" => return Ok(utf16(false)),
        "UTF-16BE" => return Ok(utf16(true)),
        "UTF-8" => {
            if like.bom {
                out.extend([0xEF, 0xBB, 0xBF]);
            }
            out.extend(text.as_bytes());
            return Ok(out);
        }
        _ => {}
    }
    if let Some(c) = text.chars().find(|&c| {
        let mut buf = [0u8; 4];
        let (_, _, unmappable) = encoding.encode(c.encode_utf8(&mut buf));
        unmappable
    }) {
        return Err(c);
    }
    out.extend(encoding.encode(text).0.iter());
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_way_a_tool_writes_text() {
        let utf8 = "EINHEIT_W \"°C\"\n";
        assert_eq!(decode(utf8.as_bytes()).text, utf8);
        let mut bom = vec![0xEF, 0xBB, 0xBF];
        bom.extend(utf8.as_bytes());
        assert_eq!(decode(&bom).text, utf8, "the mark is dropped");
        let mut utf16: Vec<u8> = vec![0xFF, 0xFE];
        utf16.extend(utf8.encode_utf16().flat_map(u16::to_le_bytes));
        let d = decode(&utf16);
        assert_eq!((d.text.as_str(), d.encoding), (utf8, "UTF-16LE"));
        // Latin-1 bytes (° = 0xB0, µ = 0xB5): not UTF-8, assumed Windows-1252.
        let d = decode(b"EINHEIT_W \"\xB0C\" \"\xB5s\"\n");
        assert_eq!(d.text, "EINHEIT_W \"°C\" \"µs\"\n");
        assert!(d.assumed && d.note().unwrap().contains("windows-1252"));
        // An XML file that declares its encoding is read in it, not assumed.
        let d = decode(b"<?xml version=\"1.0\" encoding=\"ISO-8859-1\"?><a>\xB0</a>");
        assert_eq!((d.text.ends_with("<a>°</a>"), d.assumed), (true, false));
    }

    /// Decoded and encoded again, every way a tool writes text is the same bytes; a
    /// character the encoding lacks is named.
    #[test]
    fn encode_gives_back_the_bytes() {
        let utf8 = "EINHEIT_W \"°C\"\n".as_bytes().to_vec();
        let mut bom = vec![0xEF, 0xBB, 0xBF];
        bom.extend(&utf8);
        let mut le: Vec<u8> = vec![0xFF, 0xFE];
        le.extend("µs °C\n".encode_utf16().flat_map(u16::to_le_bytes));
        let mut be: Vec<u8> = vec![0xFE, 0xFF];
        be.extend("µs °C\n".encode_utf16().flat_map(u16::to_be_bytes));
        let latin1 = b"EINHEIT_W \"\xB0C\" \"\xB5s\" \x81\n".to_vec();
        for bytes in [utf8, bom, le, be, latin1] {
            let d = decode(&bytes);
            assert_eq!(encode(&d.text, &d).unwrap(), bytes, "{}", d.encoding);
        }
        let d = decode(b"\xB0C");
        assert_eq!(encode("€ and Ω", &d), Err('Ω'));
    }
}
