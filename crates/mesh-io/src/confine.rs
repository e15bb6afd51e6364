//! Keeping loaders inside the model's folder: a reference from a file (`mtllib`, a glTF
//! buffer or image URI) is resolved only if it stays below the folder the model is in.

use std::path::{Component, Path, PathBuf};

use crate::error::{Parse, malformed};

/// Resolves `reference` (relative, `/`-separated, percent-decoded already) inside `model_dir`.
/// Refuses absolute paths, `..`, drive prefixes, and symbolic links that lead outside.
pub(crate) fn confine(model_dir: &Path, reference: &str, what: &str) -> Parse<PathBuf> {
    let refuse = |why: &str| malformed(what, format!("refusing to read `{reference}`: {why}"));
    if reference.is_empty() {
        return Err(refuse("empty path"));
    }
    if reference.starts_with('/') || reference.starts_with('\\') || reference.contains(':') {
        return Err(refuse("absolute paths are not followed"));
    }
    let relative = Path::new(reference);
    for c in relative.components() {
        match c {
            Component::Normal(_) | Component::CurDir => {}
            _ => return Err(refuse("it leaves the model's folder")),
        }
    }
    if reference.split(['/', '\\']).any(|part| part == "..") {
        return Err(refuse("it leaves the model's folder"));
    }
    let joined = model_dir.join(relative);
    // A symbolic link may still point outside: compare canonical forms when the file exists.
    if let (Ok(dir), Ok(target)) = (model_dir.canonicalize(), joined.canonicalize())
        && !target.starts_with(&dir)
    {
        return Err(refuse("it resolves outside the model's folder"));
    }
    Ok(joined)
}

/// Decodes `%XX` escapes in a URI path.
pub(crate) fn percent_decode(uri: &str) -> String {
    let bytes = uri.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' && i + 2 < bytes.len() {
            let hex = std::str::from_utf8(&bytes[i + 1..i + 3]).ok();
            if let Some(v) = hex.and_then(|h| u8::from_str_radix(h, 16).ok()) {
                out.push(v);
                i += 3;
                continue;
            }
        }
        out.push(bytes[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_escapes() {
        let dir = Path::new("/tmp/models");
        assert!(confine(dir, "a.mtl", "mtllib").is_ok());
        assert!(confine(dir, "sub/a.bin", "buffer 0").is_ok());
        for bad in [
            "../a.mtl",
            "../../../../etc/passwd",
            "/etc/passwd",
            "C:\\x",
            "a/../../b",
            "",
        ] {
            assert!(confine(dir, bad, "mtllib").is_err(), "{bad}");
        }
        assert_eq!(percent_decode("fuze%20uv.jpg"), "fuze uv.jpg");
        assert_eq!(percent_decode("100%"), "100%");
    }
}
