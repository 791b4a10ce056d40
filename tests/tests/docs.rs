//! The documents that describe the tree stay true to it: ARCHITECTURE.md's code map names every
//! workspace package where it lives, every repository path any of the docs name exists, and no
//! source comment or doc carries issue numbers (history belongs in git).

use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The workspace members (folders) and their package names, from the root manifest.
fn members() -> Vec<(String, String)> {
    let root: toml::Table = read(&repo().join("Cargo.toml")).parse().unwrap();
    root["workspace"]["members"]
        .as_array()
        .expect("workspace.members")
        .iter()
        .map(|m| {
            let dir = m.as_str().unwrap().to_string();
            let manifest: toml::Table =
                read(&repo().join(&dir).join("Cargo.toml")).parse().unwrap();
            let name = manifest["package"]["name"].as_str().unwrap().to_string();
            (dir, name)
        })
        .collect()
}

/// The "Code map" section of ARCHITECTURE.md: from its heading to the next `## ` heading.
fn code_map() -> String {
    let doc = read(&repo().join("docs/ARCHITECTURE.md"));
    let start = doc
        .find("\n## Code map")
        .expect("ARCHITECTURE.md has a `## Code map`");
    let rest = &doc[start + 1..];
    let end = rest[3..].find("\n## ").map_or(rest.len(), |i| i + 3);
    rest[..end].to_string()
}

#[test]
fn the_code_map_names_every_workspace_package_and_its_folder() {
    let map = code_map();
    let mut missing = Vec::new();
    for (dir, name) in members() {
        if !map.contains(&format!("`{dir}/`")) {
            missing.push(format!("folder `{dir}/` (package {name})"));
        }
        if !map.contains(&format!("`{name}`")) {
            missing.push(format!("package `{name}` ({dir}/)"));
        }
    }
    assert!(
        missing.is_empty(),
        "docs/ARCHITECTURE.md's code map does not name:\n  {}",
        missing.join("\n  ")
    );
}

/// Backticked repository paths (`processes/segment/src/kernel.rs`, `config/`) in the docs;
/// names with a placeholder (`recording-NNN.mcap`, `<name>`) are patterns, not paths.
fn repo_paths(doc: &str) -> Vec<String> {
    const TOP: [&str; 12] = [
        "shared-types/",
        "libs/",
        "recording/",
        "processes/",
        "launch/",
        "tools/",
        "tests/",
        "benches/",
        "config/",
        "docs/",
        "scripts/",
        ".ci/",
    ];
    doc.split('`')
        .skip(1)
        .step_by(2)
        .filter(|s| TOP.iter().any(|t| s.starts_with(t)))
        .filter(|s| {
            !s.contains("NNN")
                && s.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "/._-".contains(c))
        })
        .map(str::to_string)
        .collect()
}

#[test]
fn every_path_the_docs_name_exists() {
    let mut gone = Vec::new();
    for doc in [
        "README.md",
        "docs/ARCHITECTURE.md",
        "launch/README.md",
        "tools/momac/README.md",
    ] {
        for p in repo_paths(&read(&repo().join(doc))) {
            if !repo().join(p.trim_end_matches('/')).exists() {
                gone.push(format!("{doc}: `{p}`"));
            }
        }
    }
    assert!(
        gone.is_empty(),
        "paths named that do not exist:\n  {}",
        gone.join("\n  ")
    );
}

/// `#6`, `(#12)`, `issue #3`: a reference to the tracker, in a line of a source file or doc —
/// `#` after a space or bracket, then one or two digits and no more (`#333` is a colour).
fn issue_reference(line: &str) -> bool {
    let b = line.as_bytes();
    (0..b.len()).any(|i| {
        let digits = b[i + 1..].iter().take_while(|c| c.is_ascii_digit()).count();
        b[i] == b'#'
            && (1..=2).contains(&digits)
            && !b.get(i + 1 + digits).is_some_and(u8::is_ascii_alphanumeric)
            && (i == 0 || matches!(b[i - 1], b' ' | b'(' | b'[' | b','))
    })
}

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap().flatten() {
        let path = entry.path();
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if path.is_dir() {
            if !name.starts_with('.') && name != "target" && name != "sessions" {
                sources(&path, out);
            }
        } else if name.ends_with(".rs") || name.ends_with(".md") || name == "Cargo.toml" {
            out.push(path);
        }
    }
}

#[test]
fn no_issue_numbers_in_code_or_docs() {
    let mut files = Vec::new();
    sources(&repo(), &mut files);
    let mut found = Vec::new();
    for f in files {
        let rel = f.strip_prefix(repo()).unwrap().to_path_buf();
        // The generated benchmark page is measurements, not prose about the code; this file
        // names the pattern it looks for.
        if rel == Path::new("BENCHMARKS.md") || rel == Path::new("tests/tests/docs.rs") {
            continue;
        }
        for (n, line) in read(&f).lines().enumerate() {
            if issue_reference(line) {
                found.push(format!("{}:{}: {}", rel.display(), n + 1, line.trim()));
            }
        }
    }
    assert!(
        found.is_empty(),
        "issue numbers (history belongs in git):\n  {}",
        found.join("\n  ")
    );
}

#[test]
fn issue_references_are_recognised() {
    assert!(issue_reference("recording (#6): nothing lost"));
    assert!(issue_reference("#3 resolved"));
    assert!(issue_reference("issue #12"));
    assert!(!issue_reference("#[derive(Debug)]"));
    assert!(!issue_reference("let x = a#1;"));
    assert!(!issue_reference("color: #333"));
}

/// Every field a JSON-schema path (`a.b.c`) names exists in `schema`.
fn schema_has_path(schema: &serde_json::Value, path: &str) -> bool {
    let mut node = schema;
    for field in path.split('.') {
        match node.get("properties").and_then(|p| p.get(field)) {
            Some(next) => node = next,
            None => return false,
        }
    }
    true
}

#[test]
fn the_shipped_foxglove_layout_names_real_topics_fields_and_services() {
    use momac_recording_schema::{tap, topics};
    let layout: serde_json::Value =
        serde_json::from_str(&read(&repo().join("docs/foxglove/momac.json"))).unwrap();
    let specs = tap::channel_specs();
    let schema_of = |topic: &str| -> Option<serde_json::Value> {
        let i = topics::ALL.iter().position(|t| t.name == topic)?;
        serde_json::from_slice(&specs[i].schema_data).ok()
    };
    let mut checked = 0;
    for (id, panel) in layout["configById"].as_object().unwrap() {
        if let Some(paths) = panel.get("paths") {
            for p in paths.as_array().unwrap() {
                let value = p["value"].as_str().unwrap();
                let (topic, field) = value.split_once('.').unwrap();
                let schema = schema_of(topic)
                    .unwrap_or_else(|| panic!("{id}: {topic} is no JSON topic of a recording"));
                assert!(
                    schema_has_path(&schema, field),
                    "{id}: {value} names no field"
                );
                checked += 1;
            }
        }
        if let Some(image) = panel.get("imageMode") {
            let topic = image["imageTopic"].as_str().unwrap();
            assert!(topics::by_name(topic).is_some(), "{id}: {topic}");
            for a in image["annotations"].as_object().unwrap().keys() {
                assert_eq!(
                    topics::by_name(a).map(|t| t.schema_name),
                    Some("foxglove.ImageAnnotations"),
                    "{id}: {a}"
                );
                checked += 1;
            }
        }
        if id.starts_with("3D!") {
            for t in panel["topics"].as_object().unwrap().keys() {
                assert!(topics::by_name(t).is_some(), "{id}: {t}");
                checked += 1;
            }
        }
        if let Some(service) = panel.get("serviceName") {
            let s = service.as_str().unwrap();
            assert!(
                momac_live::server::SERVICES
                    .iter()
                    .any(|(name, ..)| *name == s),
                "{id}: {s} is not a service of live"
            );
            checked += 1;
        }
    }
    assert!(checked >= 15, "only {checked} references checked");
    // Every panel of the mosaic is configured.
    fn leaves(node: &serde_json::Value, out: &mut Vec<String>) {
        match node {
            serde_json::Value::String(s) => out.push(s.clone()),
            serde_json::Value::Object(o) => {
                leaves(&o["first"], out);
                leaves(&o["second"], out);
            }
            other => panic!("not a mosaic node: {other}"),
        }
    }
    let mut ids = Vec::new();
    leaves(&layout["layout"], &mut ids);
    for id in &ids {
        assert!(layout["configById"].get(id).is_some(), "{id} has no config");
    }
}
