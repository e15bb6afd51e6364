//! The code map in `docs/architecture.md` (linked from the README) against the manifests: each
//! crate's row must name exactly the crate's `[dependencies]`, so that adding or dropping a
//! dependency without updating the map fails here.

use std::collections::BTreeSet;
use std::path::Path;

/// The names in a manifest's `[dependencies]` table (not dev- or build-dependencies).
fn dependencies(manifest: &str) -> BTreeSet<String> {
    let mut names = BTreeSet::new();
    let mut inside = false;
    for line in manifest.lines().map(str::trim) {
        if line.starts_with('[') {
            inside = line == "[dependencies]";
            continue;
        }
        if inside && let Some((key, _)) = line.split_once('=') {
            let name = key.trim().trim_end_matches(".workspace").trim();
            if !name.is_empty() && !name.starts_with('#') {
                names.insert(name.to_owned());
            }
        }
    }
    names
}

/// A table cell's list `a, b (why), c` as names, the parenthesised notes dropped.
fn listed(cell: &str) -> BTreeSet<String> {
    let mut plain = String::new();
    let mut depth = 0usize;
    for c in cell.chars() {
        match c {
            '(' => depth += 1,
            ')' => depth = depth.saturating_sub(1),
            c if depth == 0 => plain.push(c),
            _ => {}
        }
    }
    plain
        .split(',')
        .map(|s| s.trim().trim_matches('`').to_owned())
        .filter(|s| !s.is_empty())
        .collect()
}

#[test]
fn the_code_map_names_each_crates_dependencies() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let map = std::fs::read_to_string(root.join("docs/architecture.md")).unwrap();
    let mut rows = 0;
    for line in map.lines().filter(|l| l.starts_with("| `")) {
        let cells: Vec<&str> = line.trim_matches('|').split(" | ").collect();
        assert_eq!(cells.len(), 3, "a code map row has three columns: {line}");
        let folder = cells[0].split('`').nth(1).expect("the folder in backticks");
        let manifest = if folder == "crates/cli" {
            root.join("Cargo.toml")
        } else {
            root.join(folder.trim_end_matches('/')).join("Cargo.toml")
        };
        let text = std::fs::read_to_string(&manifest).unwrap_or_else(|e| panic!("{}: {e}", manifest.display()));
        assert_eq!(
            listed(cells[2]),
            dependencies(&text),
            "docs/architecture.md's row for `{folder}` and {} disagree",
            manifest.display()
        );
        rows += 1;
    }
    // Every member has its row, and no row is lost.
    let members = std::fs::read_to_string(root.join("Cargo.toml"))
        .unwrap()
        .lines()
        .filter(|l| l.trim_start().starts_with('"') && l.contains("\","))
        .count();
    assert_eq!(
        rows,
        members + 1,
        "one row per workspace member, and one for the binary"
    );
}
