//! Which format a file is: from its extension, and from its first bytes when the extension
//! is missing or lies (a binary STL called `.obj`, a GLB called `.gltf`).

use std::fmt;
use std::path::Path;

/// PLY payload encodings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlyEncoding {
    /// Whitespace-separated numbers.
    Ascii,
    /// Little-endian binary.
    BinaryLittleEndian,
    /// Big-endian binary.
    BinaryBigEndian,
}

/// A mesh file format as read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// Wavefront OBJ.
    Obj,
    /// Stanford PLY.
    Ply(PlyEncoding),
    /// glTF 2.0 JSON.
    Gltf,
    /// glTF 2.0 binary container.
    Glb,
    /// ASCII OFF (including COFF, NOFF, STOFF variants).
    Off,
    /// Binary OFF (`OFF BINARY`).
    OffBinary,
    /// ASCII STL.
    StlAscii,
    /// Binary STL.
    StlBinary,
}

impl Format {
    pub(crate) fn family_name(self) -> &'static str {
        match self {
            Format::Obj => "OBJ",
            Format::Ply(_) => "PLY",
            Format::Gltf | Format::Glb => "glTF",
            Format::Off | Format::OffBinary => "OFF",
            Format::StlAscii | Format::StlBinary => "STL",
        }
    }

    pub(crate) fn same_family(self, other: Format) -> bool {
        self.family_name() == other.family_name()
    }
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Format::Obj => "OBJ",
            Format::Ply(PlyEncoding::Ascii) => "PLY ascii",
            Format::Ply(PlyEncoding::BinaryLittleEndian) => "PLY binary little-endian",
            Format::Ply(PlyEncoding::BinaryBigEndian) => "PLY binary big-endian",
            Format::Gltf => "glTF",
            Format::Glb => "GLB",
            Format::Off => "OFF",
            Format::OffBinary => "OFF binary",
            Format::StlAscii => "STL ascii",
            Format::StlBinary => "STL binary",
        })
    }
}

/// The format the extension names (after stripping `.gz` when the content was gzip).
pub(crate) fn from_extension(path: &Path, gz: bool) -> Option<Format> {
    let name = path.file_name()?.to_string_lossy().to_ascii_lowercase();
    let name = if gz {
        name.strip_suffix(".gz").unwrap_or(&name).to_owned()
    } else {
        name
    };
    let ext = name.rsplit_once('.')?.1;
    Some(match ext {
        "obj" => Format::Obj,
        "ply" => Format::Ply(PlyEncoding::Ascii),
        "gltf" => Format::Gltf,
        "glb" => Format::Glb,
        "off" => Format::Off,
        "stl" => Format::StlAscii,
        _ => return None,
    })
}

/// The format the content shows, when it shows one unambiguously.
pub(crate) fn sniff(bytes: &[u8]) -> Option<Format> {
    let head = crate::text::strip_utf8_bom(bytes);
    if head.starts_with(b"glTF") {
        return Some(Format::Glb);
    }
    if head.starts_with(b"ply") && head.get(3).is_some_and(|c| c.is_ascii_whitespace()) {
        return Some(Format::Ply(PlyEncoding::Ascii));
    }
    if bytes.len() >= 84 {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as u64;
        if 84 + 50 * n == bytes.len() as u64 && n > 0 {
            return Some(Format::StlBinary);
        }
    }
    let first_word = first_token(head);
    match first_word {
        Some(w) if w.ends_with(b"OFF") && w.len() <= 6 => return Some(Format::Off),
        Some(b"solid") => return Some(Format::StlAscii),
        Some(w) if w.starts_with(b"{") => return Some(Format::Gltf),
        _ => {}
    }
    None
}

/// The first whitespace-separated token, skipping `#` comment lines.
fn first_token(bytes: &[u8]) -> Option<&[u8]> {
    let mut rest = bytes;
    loop {
        let start = rest.iter().position(|c| !c.is_ascii_whitespace())?;
        rest = &rest[start..];
        if rest[0] == b'#' {
            let end = rest.iter().position(|&c| c == b'\n')?;
            rest = &rest[end..];
            continue;
        }
        let end = rest.iter().position(|c| c.is_ascii_whitespace()).unwrap_or(rest.len());
        return Some(&rest[..end]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sniffs() {
        assert_eq!(sniff(b"ply\nformat ascii 1.0\n"), Some(Format::Ply(PlyEncoding::Ascii)));
        assert_eq!(sniff(b"# c\nCOFF\n3 1 0\n"), Some(Format::Off));
        assert_eq!(sniff(b"solid x\nfacet"), Some(Format::StlAscii));
        assert_eq!(sniff(b"glTF\x02\0\0\0"), Some(Format::Glb));
        assert_eq!(sniff(b"  {\"asset\":{}}"), Some(Format::Gltf));
        assert_eq!(sniff(b"v 0 0 0\n"), None);
        let mut stl = vec![0u8; 84 + 50];
        stl[..5].copy_from_slice(b"solid");
        stl[80] = 1;
        assert_eq!(sniff(&stl), Some(Format::StlBinary));
    }

    #[test]
    fn extensions() {
        assert_eq!(from_extension(Path::new("a/B.OBJ"), false), Some(Format::Obj));
        assert_eq!(
            from_extension(Path::new("a.ply.gz"), true),
            Some(Format::Ply(PlyEncoding::Ascii))
        );
        assert_eq!(from_extension(Path::new("a.txt"), false), None);
    }
}
