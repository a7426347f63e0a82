//! The Architecture Invariants of ARCHITECTURE.md that a test can check, read from the
//! sources and manifests of the workspace:
//! - no import circle between the modules of any crate;
//! - `pipeline` does no terminal output and knows nothing of clap;
//! - polars is a dependency of `ingest` only, anyhow of the binary only;
//! - the binary stays small (under 1 000 lines) and no function of `pipeline` is longer than
//!   150 lines.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn crates_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Every `.rs` file under `dir`.
fn sources(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// The text without `//` comments (doc links are not imports).
fn code(text: &str) -> String {
    text.lines()
        .map(|l| l.find("//").map_or(l, |i| &l[..i]))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The top-level module a source file belongs to (`None` for the crate root).
fn module_of(src: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(src).unwrap();
    let first = rel
        .components()
        .next()?
        .as_os_str()
        .to_string_lossy()
        .into_owned();
    let name = first.trim_end_matches(".rs").to_string();
    (name != "lib" && name != "main").then_some(name)
}

/// The top-level modules that `text` names through `crate::`, including inside
/// `use crate::{a::X, b}` groups.
fn crate_refs(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let ident = |s: &str| -> String {
        s.chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect()
    };
    for (i, _) in text.match_indices("crate::") {
        let rest = &text[i + "crate::".len()..];
        if let Some(group) = rest.strip_prefix('{') {
            let mut depth = 1;
            let mut item = String::new();
            for c in group.chars() {
                match c {
                    '{' => depth += 1,
                    '}' => depth -= 1,
                    _ => {}
                }
                if depth == 0 {
                    break;
                }
                if depth == 1 && c == ',' {
                    out.insert(ident(item.trim()));
                    item.clear();
                } else if depth == 1 {
                    item.push(c);
                }
            }
            out.insert(ident(item.trim()));
        } else {
            out.insert(ident(rest));
        }
    }
    out
}

/// A cycle of the graph, if it has one.
fn find_cycle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn dfs(
        u: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(u.to_string(), 1);
        stack.push(u.to_string());
        for v in graph.get(u).into_iter().flatten() {
            match state.get(v) {
                Some(1) => {
                    let at = stack.iter().position(|s| s == v).unwrap();
                    let mut cycle = stack[at..].to_vec();
                    cycle.push(v.clone());
                    return Some(cycle);
                }
                Some(_) => {}
                None => {
                    if let Some(c) = dfs(v, graph, state, stack) {
                        return Some(c);
                    }
                }
            }
        }
        stack.pop();
        state.insert(u.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for u in graph.keys() {
        if !state.contains_key(u)
            && let Some(c) = dfs(u, graph, &mut state, &mut Vec::new())
        {
            return Some(c);
        }
    }
    None
}

/// No module imports, directly or through others, a module that imports it. The crate root
/// (`lib.rs`) is left out: it declares the modules and re-exports their items, and a
/// module's `crate::Item` through a re-export names the root, not a module.
#[test]
fn no_module_import_circle_in_any_crate() {
    let mut checked = 0;
    for e in std::fs::read_dir(crates_dir()).unwrap() {
        let src = e.unwrap().path().join("src");
        if !src.is_dir() {
            continue;
        }
        let files = sources(&src);
        let modules: BTreeSet<String> = files.iter().filter_map(|f| module_of(&src, f)).collect();
        let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for f in &files {
            let Some(m) = module_of(&src, f) else {
                continue;
            };
            let refs = crate_refs(&code(&std::fs::read_to_string(f).unwrap()));
            let edges = graph.entry(m.clone()).or_default();
            edges.extend(refs.into_iter().filter(|r| *r != m && modules.contains(r)));
        }
        assert_eq!(
            find_cycle(&graph),
            None,
            "{}: an import circle",
            src.display()
        );
        checked += 1;
    }
    assert!(checked >= 7, "{checked} crates checked");
}

/// The cycle finder finds a circle through three modules and none in a chain.
#[test]
fn the_cycle_finder_finds_circles() {
    let g = |edges: &[(&str, &str)]| {
        let mut m: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for (a, b) in edges {
            m.entry(a.to_string()).or_default().insert(b.to_string());
        }
        m
    };
    assert!(find_cycle(&g(&[("a", "b"), ("b", "c"), ("c", "a")])).is_some());
    assert!(find_cycle(&g(&[("a", "b"), ("b", "c"), ("a", "c")])).is_none());
    let refs = crate_refs("use crate::{fit::FitStage, validate::{a, b}};\nlet x = crate::tool();");
    assert_eq!(
        refs,
        ["fit", "tool", "validate"]
            .map(String::from)
            .into_iter()
            .collect()
    );
}

#[test]
fn the_pipeline_library_does_no_terminal_output() {
    let src = crates_dir().join("pipeline/src");
    for f in sources(&src) {
        let text = code(&std::fs::read_to_string(&f).unwrap());
        for banned in [
            "println!",
            "eprintln!",
            "print!",
            "eprint!",
            "stdout()",
            "stderr()",
            "clap",
        ] {
            assert!(!text.contains(banned), "{} uses {banned}", f.display());
        }
    }
}

fn dependencies(krate: &str) -> toml::Table {
    let text = std::fs::read_to_string(crates_dir().join(krate).join("Cargo.toml")).unwrap();
    let t: toml::Table = text.parse().unwrap();
    t.get("dependencies")
        .and_then(|d| d.as_table())
        .cloned()
        .unwrap_or_default()
}

#[test]
fn polars_only_in_ingest_and_anyhow_only_in_the_binary() {
    for e in std::fs::read_dir(crates_dir()).unwrap() {
        let dir = e.unwrap().path();
        if !dir.join("Cargo.toml").is_file() {
            continue;
        }
        let name = dir.file_name().unwrap().to_string_lossy().into_owned();
        let deps = dependencies(&name);
        assert_eq!(
            deps.contains_key("polars"),
            name == "ingest",
            "{name}: polars"
        );
        assert_eq!(deps.contains_key("anyhow"), name == "cli", "{name}: anyhow");
    }
}

#[test]
fn the_binary_is_small_and_pipeline_functions_are_short() {
    let cli: usize = sources(&crates_dir().join("cli/src"))
        .iter()
        .map(|f| std::fs::read_to_string(f).unwrap().lines().count())
        .sum();
    assert!(cli < 1000, "crates/cli/src has {cli} lines");
    for f in sources(&crates_dir().join("pipeline/src")) {
        let text = std::fs::read_to_string(&f).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        for (i, l) in lines.iter().enumerate() {
            let t = l.trim_start();
            let is_fn = ["fn ", "pub fn ", "pub(crate) fn "]
                .iter()
                .any(|p| t.starts_with(p));
            if !is_fn || t.ends_with(';') {
                continue;
            }
            let indent = &l[..l.len() - t.len()];
            let close = format!("{indent}}}");
            let end = lines[i..]
                .iter()
                .position(|m| *m == close)
                .map_or(lines.len(), |k| i + k);
            assert!(
                end - i < 150,
                "{}:{}: a function of {} lines",
                f.display(),
                i + 1,
                end - i + 1
            );
        }
    }
}

/// The repository is self-contained: no test, example, benchmark, pipeline or CI script reads
/// the published data beside the clone (`../shared`); the data it tests against is copied
/// into `data-samples/`. Prose may name the published source; a path to it may not appear.
#[test]
fn nothing_reads_the_published_data_beside_the_clone() {
    let root = crates_dir().join("..");
    let mut files: Vec<PathBuf> = sources(&crates_dir());
    for dir in ["pipelines", "data-samples", ".ci", "fuzz"] {
        let mut stack = vec![root.join(dir)];
        while let Some(d) = stack.pop() {
            let Ok(entries) = std::fs::read_dir(&d) else {
                continue;
            };
            for e in entries {
                let p = e.unwrap().path();
                if p.is_dir() {
                    if !p.ends_with("target") {
                        stack.push(p);
                    }
                } else if p
                    .extension()
                    .is_some_and(|x| ["toml", "rs", "py", "sh"].iter().any(|k| x == *k))
                    || p.file_name().is_some_and(|n| n == "run")
                {
                    files.push(p);
                }
            }
        }
    }
    // Spelled in two parts so that this file does not name the path itself.
    let needle = ["..", "/shared"].concat();
    let mut offenders = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        for (i, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or("");
            let line = line.find("//").map_or(line, |k| &line[..k]);
            if line.contains(&needle) {
                offenders.push(format!("{}:{}: {}", f.display(), i + 1, line.trim()));
            }
        }
    }
    assert!(
        files.len() > 100,
        "too few files scanned ({}): is the walk broken?",
        files.len()
    );
    assert!(
        offenders.is_empty(),
        "reads {needle}:\n{}",
        offenders.join("\n")
    );
}
