//! The units table in `docs/usage.md` against the catalogue: every number parameter of every
//! node kind has a row saying its unit, and no row names a parameter that is not one, so a new
//! length or angle cannot arrive without its unit written down.

use std::collections::BTreeSet;
use std::path::Path;

use sample_engine::{ParamKind, Registry};

/// The `kind.param` names in the first cell of the table under `#### Units`.
fn documented() -> BTreeSet<String> {
    let usage = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/usage.md")).unwrap();
    let section = usage
        .split("#### Units")
        .nth(1)
        .expect("docs/usage.md has a Units section");
    let mut names = BTreeSet::new();
    for line in section
        .lines()
        .skip_while(|l| !l.starts_with('|'))
        .take_while(|l| l.starts_with('|'))
    {
        let first = line.split('|').nth(1).unwrap_or_default();
        for name in first.split(',') {
            let name = name.trim().trim_matches('`');
            if name.contains('.') {
                names.insert(name.to_owned());
            }
        }
    }
    names
}

#[test]
fn every_number_parameter_has_its_unit_in_the_usage_guide() {
    let mut registry = Registry::new();
    sample_nodes::register_all(&mut registry).unwrap();
    let numbers: BTreeSet<String> = registry
        .kinds()
        .flat_map(|k| {
            k.params()
                .iter()
                .filter(|p| matches!(p.kind, ParamKind::Float { .. }))
                .map(|p| format!("{}.{}", k.id(), p.name))
                .collect::<Vec<_>>()
        })
        .collect();
    let documented = documented();
    let missing: Vec<&String> = numbers.difference(&documented).collect();
    let stale: Vec<&String> = documented.difference(&numbers).collect();
    assert!(missing.is_empty(), "no unit in docs/usage.md for {missing:?}");
    assert!(
        stale.is_empty(),
        "docs/usage.md gives units for parameters that are not numbers: {stale:?}"
    );
}
