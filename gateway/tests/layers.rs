//! The gateway's rooms and who may import whom (`gateway/src/lib.rs`): `core` and
//! `ros2_wire` see only themselves, `config` sees those two, `service` those three, and each
//! adapter (`http`, `zenoh`, `gcs`) and `sinks` sees those four and itself, never another
//! adapter. This reads every file under `src/` (comments stripped) and fails on a
//! `crate::…` path that breaks the rule; only `lib.rs` and `main.rs` are exempt.

#![allow(clippy::unwrap_used)] // tests fail loudly

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// The rooms, each with what it may import besides itself.
const ROOMS: [(&str, &[&str]); 8] = [
    ("core", &[]),
    ("ros2_wire", &[]),
    ("config", &["core", "ros2_wire"]),
    ("service", &["core", "ros2_wire", "config"]),
    ("http", &["core", "ros2_wire", "config", "service"]),
    ("zenoh", &["core", "ros2_wire", "config", "service"]),
    ("gcs", &["core", "ros2_wire", "config", "service"]),
    ("sinks", &["core", "ros2_wire", "config", "service"]),
];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The text without `//` comments (doc links name paths without importing them).
fn code(text: &str) -> String {
    text.lines().map(|l| l.find("//").map_or(l, |i| &l[..i])).collect::<Vec<_>>().join("\n")
}

/// The first segment of every `crate::` path, groups `crate::{a::X, b}` included.
fn crate_roots(code: &str) -> BTreeSet<String> {
    let ident = |s: &str| -> String {
        s.trim_start().chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect()
    };
    let mut roots = BTreeSet::new();
    for (at, _) in code.match_indices("crate::") {
        let before = code[..at].chars().next_back();
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
            continue; // `ugv_crate::`, not ours
        }
        let rest = &code[at + "crate::".len()..];
        let Some(group) = rest.strip_prefix('{') else {
            roots.insert(ident(rest));
            continue;
        };
        let mut depth = 0;
        let mut start = 0;
        for (i, c) in group.char_indices() {
            match c {
                '{' => depth += 1,
                '}' if depth == 0 => {
                    roots.insert(ident(&group[start..i]));
                    break;
                }
                '}' => depth -= 1,
                ',' if depth == 0 => {
                    roots.insert(ident(&group[start..i]));
                    start = i + 1;
                }
                _ => {}
            }
        }
    }
    roots.remove("");
    roots
}

#[test]
fn no_room_imports_one_it_may_not_see() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut breaches = Vec::new();
    let mut checked = 0;
    for file in &files {
        let relative = file.strip_prefix(&src).unwrap();
        let Some(room) = relative.components().next().and_then(|c| c.as_os_str().to_str()) else {
            continue;
        };
        if room == "lib.rs" || room == "main.rs" {
            continue;
        }
        let Some((_, sees)) = ROOMS.iter().find(|(name, _)| *name == room) else {
            panic!("{}: not in a room of ROOMS", relative.display());
        };
        checked += 1;
        for root in crate_roots(&code(&std::fs::read_to_string(file).unwrap())) {
            if root != room && !sees.contains(&root.as_str()) {
                breaches.push(format!("{} imports crate::{root}", relative.display()));
            }
        }
    }
    assert!(checked > 30, "only {checked} files found under {}", src.display());
    assert!(breaches.is_empty(), "imports against the rooms' rule:\n{}", breaches.join("\n"));
}

#[test]
fn the_reader_finds_single_and_grouped_imports() {
    let text = "use crate::core::runtime;\nuse crate::{service::params::{self, X}, http};\n\
                fn f() { crate::sinks::start(); ugv_crate::x(); }";
    let roots: Vec<_> = crate_roots(&code(text)).into_iter().collect();
    assert_eq!(roots, ["core", "http", "service", "sinks"]);
    assert!(crate_roots(&code("// crate::http in a comment")).is_empty());
}
