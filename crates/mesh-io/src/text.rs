//! Bytes in: reading a file, gunzipping within a limit, and decoding text (UTF-8 with or
//! without a BOM, UTF-16 with a BOM) for the line-oriented formats.

use std::borrow::Cow;
use std::io::Read;
use std::path::Path;

use crate::LoadError;

/// Reads a whole file that must be a regular one (a symbolic link to one is): a FIFO would
/// block forever and a device such as `/dev/zero` never ends, so both are refused, with the
/// path, before a byte is read.
pub fn read_regular_file(path: &Path) -> Result<Vec<u8>, LoadError> {
    let io = |source| LoadError::Io {
        path: path.to_owned(),
        source,
    };
    let meta = std::fs::metadata(path).map_err(io)?;
    if meta.is_dir() {
        return Err(LoadError::Unsupported {
            path: path.to_owned(),
            message: "this is a folder, not a mesh file".into(),
        });
    }
    if !meta.is_file() {
        return Err(LoadError::Unsupported {
            path: path.to_owned(),
            message: format!(
                "this is {}, not a regular file: refused before reading",
                special_kind(&meta)
            ),
        });
    }
    std::fs::read(path).map_err(io)
}

#[cfg(unix)]
fn special_kind(meta: &std::fs::Metadata) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    let t = meta.file_type();
    if t.is_fifo() {
        "a FIFO (named pipe)"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_socket() {
        "a socket"
    } else {
        "a special file"
    }
}

#[cfg(not(unix))]
fn special_kind(_: &std::fs::Metadata) -> &'static str {
    "a special file"
}

/// Decompresses gzip content (by magic bytes), refusing to expand past the limit.
pub(crate) fn maybe_gunzip<'a>(path: &Path, bytes: &'a [u8]) -> Result<(Cow<'a, [u8]>, bool), LoadError> {
    if !bytes.starts_with(&[0x1f, 0x8b]) {
        return Ok((Cow::Borrowed(bytes), false));
    }
    let mut out = Vec::new();
    let limit = crate::MAX_DECOMPRESSED_BYTES;
    let decoder = flate2::read::MultiGzDecoder::new(bytes);
    let read = decoder
        .take(limit + 1)
        .read_to_end(&mut out)
        .map_err(|e| LoadError::Malformed {
            path: path.to_owned(),
            place: "gzip stream".into(),
            message: e.to_string(),
        })?;
    if read as u64 > limit {
        return Err(LoadError::Unsupported {
            path: path.to_owned(),
            message: format!("gzip content expands past {} GiB", limit >> 30),
        });
    }
    Ok((Cow::Owned(out), true))
}

pub(crate) fn strip_utf8_bom(bytes: &[u8]) -> &[u8] {
    bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes)
}

/// Text of a line-oriented format. UTF-16 needs its BOM; anything else is read as UTF-8 with
/// invalid sequences replaced (they only ever occur in comments and names).
pub(crate) fn decode(bytes: &[u8]) -> Cow<'_, str> {
    let utf16 = |be: bool| {
        let units = bytes[2..].chunks_exact(2).map(|c| {
            if be {
                u16::from_be_bytes([c[0], c[1]])
            } else {
                u16::from_le_bytes([c[0], c[1]])
            }
        });
        Cow::Owned(
            char::decode_utf16(units)
                .map(|c| c.unwrap_or(char::REPLACEMENT_CHARACTER))
                .collect(),
        )
    };
    if bytes.starts_with(b"\xFE\xFF") {
        return utf16(true);
    }
    if bytes.starts_with(b"\xFF\xFE") {
        return utf16(false);
    }
    String::from_utf8_lossy(strip_utf8_bom(bytes))
}

/// Parses a float token, accepting what C's `strtod` accepts for ordinary numbers.
pub(crate) fn parse_f32(token: &str) -> Option<f32> {
    token.parse::<f32>().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decodes_utf16() {
        let mut b = vec![0xFE, 0xFF];
        for c in "v 1 2 3".encode_utf16() {
            b.extend(c.to_be_bytes());
        }
        assert_eq!(decode(&b), "v 1 2 3");
        assert_eq!(decode(b"\xEF\xBB\xBFv"), "v");
    }
}
