//! The GLB container: its header and chunks, every length checked against the file before
//! anything is read or reserved (gltf 1.4.1 allocates what a header claims).

use super::*;

pub(super) const GLB_MAGIC: &[u8; 4] = b"glTF";
pub(super) const CHUNK_JSON: u32 = 0x4E4F_534A;
pub(super) const CHUNK_BIN: u32 = 0x004E_4942;

pub(super) fn u32_at(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?))
}

/// Splits a GLB into its JSON chunk and optional BIN chunk, checking every length.
pub(super) fn glb_chunks(bytes: &[u8]) -> Parse<(&[u8], Option<&[u8]>)> {
    let version = u32_at(bytes, 4).ok_or_else(|| malformed("GLB header", "the file ends inside the 12-byte header"))?;
    if version != 2 {
        return Err(unsupported(format!("GLB version {version} (only glTF 2.0 is read)")));
    }
    let length =
        u32_at(bytes, 8).ok_or_else(|| malformed("GLB header", "the file ends inside the 12-byte header"))? as usize;
    if length > bytes.len() {
        return Err(malformed(
            "GLB header",
            format!("declares {length} bytes but the file has {}", bytes.len()),
        ));
    }
    if length < 20 {
        return Err(malformed(
            "GLB header",
            format!("declares {length} bytes, too few for a JSON chunk"),
        ));
    }
    let body = &bytes[..length];
    let mut at = 12;
    let mut json = None;
    let mut bin = None;
    let mut index = 0;
    while at < body.len() {
        let place = format!("GLB chunk {index}");
        let (Some(len), Some(kind)) = (u32_at(body, at), u32_at(body, at + 4)) else {
            return Err(malformed(place, "the file ends inside a chunk header"));
        };
        let start = at + 8;
        let end = start
            .checked_add(len as usize)
            .filter(|&e| e <= body.len())
            .ok_or_else(|| malformed(&place, format!("chunk of {len} bytes runs past the end of the file")))?;
        match (index, kind) {
            (0, CHUNK_JSON) => json = Some(&body[start..end]),
            (0, _) => return Err(malformed(place, "the first chunk must be JSON")),
            (1, CHUNK_BIN) => bin = Some(&body[start..end]),
            (_, CHUNK_JSON | CHUNK_BIN) => return Err(malformed(place, "a second JSON or BIN chunk")),
            _ => {} // unknown chunk types are skipped, as the spec says
        }
        // Chunk lengths should be multiples of 4 but some writers leave the padding out; the
        // next chunk starts where this one's length says it ends.
        at = end;
        index += 1;
    }
    let json = json.ok_or_else(|| malformed("GLB", "no JSON chunk"))?;
    if json.is_empty() {
        return Err(malformed("GLB chunk 0", "empty JSON chunk"));
    }
    Ok((json, bin))
}
