//! The module graph points one way (docs/design.md, "Layers"): every `crate::…` path in a
//! module of `src/` names a module of a lower layer, or its own. Plain Rust: the sources
//! are read as text, comments dropped.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The layers, lowest first. A module may use its own layer's module (itself) and any
/// module of a lower layer; the foundations at layer 0 use nothing of the crate.
const LAYERS: &[&[&str]] = &[
    &["numerics", "rng", "cli", "config_text"],
    &["model"],
    &["engine"],
    &["control"],
    &["analysis"],
    &["faults"],
    &["ipc"],
    &["record"],
    &["view"],
    &["runtime"],
    &["bridge"],
    &["plot"],
    &["app"],
];

fn layer_of(module: &str) -> Option<usize> {
    LAYERS.iter().position(|l| l.contains(&module))
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).expect("read src") {
        let p = e.expect("entry").path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The top-level module a file of `src/` belongs to (`src/engine/etd.rs` → `engine`).
fn module_of(src: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(src).ok()?;
    let first = rel.components().next()?.as_os_str().to_str()?;
    let name = first.trim_end_matches(".rs");
    (name != "lib").then(|| name.to_string())
}

fn ident(s: &str) -> String {
    s.trim_start()
        .chars()
        .take_while(|c| c.is_alphanumeric() || *c == '_')
        .collect()
}

/// Every module named by a `crate::NAME` path in the code of `text` (line comments
/// removed), with its line; `crate::{a::x, b}` names a and b.
fn crate_paths(text: &str) -> Vec<(usize, String)> {
    let code: Vec<&str> = text
        .lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect();
    let joined = code.join("\n");
    let line_at = |byte: usize| joined[..byte].matches('\n').count() + 1;
    let mut out = Vec::new();
    let mut from = 0;
    while let Some(at) = joined[from..].find("crate::") {
        let start = from + at + "crate::".len();
        let after = &joined[start..];
        if let Some(group) = after.strip_prefix('{') {
            // the top-level items of the group, up to its closing brace
            let (mut depth, mut item_start) = (0usize, 0usize);
            for (i, c) in group.char_indices() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => {
                        out.push((line_at(start), ident(&group[item_start..i])));
                        break;
                    }
                    '}' => depth -= 1,
                    ',' if depth == 0 => {
                        out.push((line_at(start), ident(&group[item_start..i])));
                        item_start = i + 1;
                    }
                    _ => {}
                }
            }
        } else {
            out.push((line_at(start), ident(after)));
        }
        from = start;
    }
    out.retain(|(_, name)| !name.is_empty());
    out
}

/// The imports that point up a layer: "file:line: module → module".
fn upward_imports(src: &Path) -> Vec<String> {
    let mut files = Vec::new();
    rust_files(src, &mut files);
    files.sort();
    let mut bad = Vec::new();
    for f in files {
        let Some(module) = module_of(src, &f) else {
            continue;
        };
        let from = layer_of(&module)
            .unwrap_or_else(|| panic!("module `{module}` is in no layer: add it to LAYERS"));
        let text = std::fs::read_to_string(&f).expect("read source");
        for (line, to) in crate_paths(&text) {
            if to == module {
                continue;
            }
            match layer_of(&to) {
                Some(l) if l < from => {}
                _ => bad.push(format!(
                    "{}:{line}: {module} (layer {from}) → {to} (layer {})",
                    f.display(),
                    layer_of(&to).map_or("?".into(), |l| l.to_string())
                )),
            }
        }
    }
    bad
}

#[test]
fn no_module_imports_from_a_higher_layer() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let bad = upward_imports(&src);
    assert!(
        bad.is_empty(),
        "imports that point up a layer:\n{}",
        bad.join("\n")
    );
}

#[test]
fn the_check_finds_an_upward_import() {
    let dir = std::env::temp_dir().join(format!("levsim-arch-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("model")).unwrap();
    std::fs::write(dir.join("lib.rs"), "pub mod model;\n").unwrap();
    std::fs::write(
        dir.join("model/mod.rs"),
        "use crate::numerics::x; // fine\nuse crate::runtime::plant::run_plant;\n// crate::plot in a comment\nuse crate::{\n    rng::Rng,\n    bridge::{relay, auth},\n};\n",
    )
    .unwrap();
    let bad = upward_imports(&dir);
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(bad.len(), 2, "{bad:?}");
    assert!(
        bad[0].ends_with("model/mod.rs:2: model (layer 1) → runtime (layer 9)"),
        "{bad:?}"
    );
    assert!(
        bad[1].ends_with("model/mod.rs:4: model (layer 1) → bridge (layer 10)"),
        "{bad:?}"
    );
    // every layer is named once
    let mut seen = BTreeMap::new();
    for (i, l) in LAYERS.iter().enumerate() {
        for m in *l {
            assert!(seen.insert(*m, i).is_none(), "{m} twice");
        }
    }
}
