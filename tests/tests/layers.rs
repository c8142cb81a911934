//! Crates depend only on crates of lower layers, as ARCHITECTURE.md's crate map says, and the
//! map lists every crate of the workspace.

use std::collections::BTreeMap;
use std::path::Path;

fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// (crate → (layer, path)) from the crate-map table.
fn crate_map() -> BTreeMap<String, (u32, String)> {
    let text = std::fs::read_to_string(repo().join("ARCHITECTURE.md")).unwrap();
    let mut map = BTreeMap::new();
    for line in text.lines() {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        if cells.len() < 5 {
            continue;
        }
        let (Ok(layer), name, path) = (
            cells[1].parse::<u32>(),
            cells[2].trim_matches('`'),
            cells[3].trim_matches('`'),
        ) else {
            continue;
        };
        map.insert(name.to_owned(), (layer, path.to_owned()));
    }
    map
}

/// The `grasp-*` dependencies (normal, dev and build) named in a manifest.
fn grasp_deps(manifest: &str) -> Vec<String> {
    manifest
        .lines()
        .filter_map(|l| {
            let l = l.trim();
            let name = l.split(['=', '.', ' ']).next()?;
            (name.starts_with("grasp-") && !l.starts_with("name")).then(|| name.to_owned())
        })
        .collect()
}

#[test]
fn every_crate_is_mapped_and_depends_only_downwards() {
    let map = crate_map();
    assert!(map.len() >= 7, "crate map not found: {map:?}");
    let mut members = Vec::new();
    for entry in std::fs::read_dir(repo().join("pipeline"))
        .unwrap()
        .flatten()
    {
        if entry.path().join("Cargo.toml").is_file() {
            members.push(format!("pipeline/{}", entry.file_name().to_string_lossy()));
        }
    }
    members.push("tests".into());
    for member in &members {
        let manifest = std::fs::read_to_string(repo().join(member).join("Cargo.toml")).unwrap();
        let name = manifest
            .lines()
            .find_map(|l| l.strip_prefix("name = "))
            .map(|n| n.trim_matches('"').to_owned())
            .unwrap();
        let Some((layer, path)) = map.get(&name) else {
            panic!("{member} (`{name}`) is missing from ARCHITECTURE.md's crate map");
        };
        assert_eq!(
            path, member,
            "ARCHITECTURE.md gives the wrong path for `{name}`"
        );
        for dep in grasp_deps(&manifest) {
            let (dep_layer, _) = map
                .get(&dep)
                .unwrap_or_else(|| panic!("`{name}` depends on unmapped `{dep}`"));
            assert!(
                dep_layer < layer,
                "`{name}` (layer {layer}) depends on `{dep}` (layer {dep_layer})"
            );
        }
    }
}
