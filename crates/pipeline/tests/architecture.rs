//! The Architecture Invariants of ARCHITECTURE.md that a test can check, read from the
//! sources and manifests of the workspace:
//! - no import circle between the modules of any crate, nested modules included;
//! - no function longer than 100 lines outside tests, but for a named list of at most five;
//! - `fit.json`'s warnings are typed: a `code` of every `WarningCode`;
//! - `pipeline` does no terminal output and knows nothing of clap;
//! - polars is a dependency of `ingest` only, anyhow of the binary only;
//! - the binary stays small (under 1 000 lines).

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

/// The module a source file is (`pem::filter` for `pem/filter.rs`, `pem` for
/// `pem/mod.rs`); `None` for the crate root.
fn module_of(src: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(src).unwrap();
    let mut segs: Vec<String> = rel
        .components()
        .map(|c| {
            c.as_os_str()
                .to_string_lossy()
                .trim_end_matches(".rs")
                .to_string()
        })
        .collect();
    if segs.last().is_some_and(|l| l == "mod") {
        segs.pop();
    }
    let root = segs.len() == 1 && (segs[0] == "lib" || segs[0] == "main");
    (!root && !segs.is_empty()).then(|| segs.join("::"))
}

/// The code of a file before its test module (`#[cfg(test)]` at the top level), whose
/// `super::` is the file's own module.
fn before_tests(text: &str) -> &str {
    text.find("\n#[cfg(test)]").map_or(text, |i| &text[..i])
}

/// Every path that `text` names after `prefix` (`crate::`, `super::`), groups expanded:
/// `crate::{a::X, b::{c, d}}` gives `a::X`, `b::c` and `b::d`.
fn paths_after(text: &str, prefix: &str) -> Vec<String> {
    fn expand(rest: &str, base: &str, out: &mut Vec<String>) {
        let rest = rest.trim_start();
        if let Some(group) = rest.strip_prefix('{') {
            let (mut depth, mut start) = (0, 0);
            for (k, c) in group.char_indices() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => return expand(&group[start..k], base, out),
                    '}' => depth -= 1,
                    ',' if depth == 0 => {
                        expand(&group[start..k], base, out);
                        start = k + 1;
                    }
                    _ => {}
                }
            }
            return;
        }
        let seg: String = rest
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        let path = match (base.is_empty(), seg.is_empty()) {
            (_, true) => base.to_string(),
            (true, false) => seg.clone(),
            (false, false) => format!("{base}::{seg}"),
        };
        match rest[seg.len()..].strip_prefix("::") {
            Some(next) if !seg.is_empty() => expand(next, &path, out),
            _ if !path.is_empty() => out.push(path),
            _ => {}
        }
    }
    let mut out = Vec::new();
    for (i, _) in text.match_indices(prefix) {
        let before = text[..i].chars().last();
        if before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_' || c == ':') {
            continue;
        }
        expand(&text[i + prefix.len()..], "", &mut out);
    }
    out
}

/// The module that `path` (relative to `base`, a module path or the root) names: the
/// longest prefix of `base::path` that is a module.
fn resolve(path: &str, base: &str, modules: &BTreeSet<String>) -> Option<String> {
    let full = if base.is_empty() {
        path.to_string()
    } else {
        format!("{base}::{path}")
    };
    let segs: Vec<&str> = full.split("::").collect();
    (1..=segs.len())
        .rev()
        .map(|k| segs[..k].join("::"))
        .find(|m| modules.contains(m))
}

/// The modules that module `me` uses: through `crate::` and `super::` paths, and every
/// module it declares (a parent uses its children, so a child that uses its parent closes a
/// circle).
fn module_refs(text: &str, me: &str, modules: &BTreeSet<String>) -> BTreeSet<String> {
    let parent = me.rsplit_once("::").map_or("", |(p, _)| p);
    let mut out: BTreeSet<String> = paths_after(text, "crate::")
        .iter()
        .filter_map(|p| resolve(p, "", modules))
        .collect();
    out.extend(
        paths_after(text, "super::")
            .iter()
            .filter_map(|p| resolve(p, parent, modules)),
    );
    let children = modules.iter().filter(|m| {
        m.strip_prefix(me)
            .is_some_and(|r| r.starts_with("::") && !r[2..].contains("::"))
    });
    out.extend(children.cloned());
    out.remove(me);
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

/// No module imports, directly or through others, a module that imports it, nested
/// modules included. The crate root (`lib.rs`) is left out: it declares the modules and
/// re-exports their items, and a module's `crate::Item` through a re-export names the
/// root, not a module.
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
            let text = std::fs::read_to_string(f).unwrap();
            let refs = module_refs(&code(before_tests(&text)), &m, &modules);
            graph.entry(m.clone()).or_default().extend(refs);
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
    let paths = paths_after(
        "use crate::{fit::FitStage, validate::{a, b}};\nlet x = crate::tool();",
        "crate::",
    );
    assert_eq!(
        paths,
        ["fit::FitStage", "validate::a", "validate::b", "tool"].map(String::from)
    );
    // A child's `super::sibling::X` names the sibling, its `super::X` the parent; a parent
    // uses its children.
    let modules: BTreeSet<String> = ["pem", "pem::filter", "pem::problem", "clock"]
        .map(String::from)
        .into_iter()
        .collect();
    let refs = module_refs(
        "use super::filter::Innov; use super::Thing; use crate::clock::X;",
        "pem::problem",
        &modules,
    );
    assert_eq!(
        refs,
        ["clock", "pem", "pem::filter"]
            .map(String::from)
            .into_iter()
            .collect()
    );
    let refs = module_refs("", "pem", &modules);
    assert_eq!(
        refs,
        ["pem::filter", "pem::problem"]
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

/// The functions that may be longer than 100 lines, and why (at most five).
const LONG_FUNCTIONS: [(&str, &str, &str); 3] = [
    (
        "pipeline/src/schema.rs",
        "check",
        "a JSON Schema validator: one match over the keywords it knows, read as a table",
    ),
    (
        "ident/src/lm.rs",
        "next_iter",
        "one Levenberg–Marquardt iteration, step by step in the order of the algorithm",
    ),
    (
        "ingest/src/mcap_read.rs",
        "read_bytes",
        "the MCAP reader's one pass over records, every check before the bytes reach the mcap crate",
    ),
];

/// Every function of the library and binary sources, outside their test modules: the file
/// (relative to `crates/`), the name, the line and the length in lines.
fn functions() -> Vec<(String, String, usize, usize)> {
    let mut out = Vec::new();
    for f in sources(&crates_dir()) {
        let rel = f
            .strip_prefix(crates_dir())
            .unwrap()
            .to_string_lossy()
            .replace('\\', "/");
        if !rel.contains("/src/") {
            continue;
        }
        let text = std::fs::read_to_string(&f).unwrap();
        let lines: Vec<&str> = before_tests(&text).lines().collect();
        for (i, l) in lines.iter().enumerate() {
            let t = l.trim_start();
            let Some(rest) = ["fn ", "pub fn ", "pub(crate) fn ", "pub(super) fn "]
                .iter()
                .find_map(|p| t.strip_prefix(p))
            else {
                continue;
            };
            if t.ends_with(';') {
                continue;
            }
            let name: String = rest
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            let indent = &l[..l.len() - t.len()];
            let close = format!("{indent}}}");
            let end = lines[i..]
                .iter()
                .position(|m| *m == close)
                .map_or(lines.len(), |k| i + k);
            out.push((rel.clone(), name, i + 1, end - i + 1));
        }
    }
    out
}

#[test]
fn the_binary_is_small_and_functions_are_short() {
    let cli: usize = sources(&crates_dir().join("cli/src"))
        .iter()
        .map(|f| std::fs::read_to_string(f).unwrap().lines().count())
        .sum();
    assert!(cli < 1000, "crates/cli/src has {cli} lines");
    let all = functions();
    assert!(
        all.len() > 500,
        "{} functions found: is the scan broken?",
        all.len()
    );
    let long: Vec<String> = all
        .iter()
        .filter(|(file, name, _, n)| {
            *n > 100
                && !LONG_FUNCTIONS
                    .iter()
                    .any(|(f, fun, _)| f == file && fun == name)
        })
        .map(|(file, name, line, n)| format!("crates/{file}:{line}: `{name}` has {n} lines"))
        .collect();
    assert!(
        long.is_empty(),
        "functions over 100 lines:\n{}",
        long.join("\n")
    );
    // Every exception is still one: a function shortened leaves the list.
    for (file, name, why) in LONG_FUNCTIONS {
        assert!(
            all.iter()
                .any(|(f, n, _, len)| f == file && n == name && *len > 100),
            "{file}: `{name}` ({why}) is no longer over 100 lines: take it off LONG_FUNCTIONS"
        );
    }
}

/// `fit.json`'s warnings, and the data-quality ones inside it, are typed: each an object
/// with a `code` that is one of every `WarningCode`, by its stable name.
#[test]
fn fit_json_warnings_are_typed_with_every_code() {
    let text = std::fs::read_to_string(crates_dir().join("../schemas/fit.schema.json")).unwrap();
    let schema: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(
        schema["properties"]["warnings"]["items"]["$ref"],
        "#/$defs/Warning"
    );
    let w = &schema["$defs"]["Warning"];
    assert_eq!(w["properties"]["code"]["$ref"], "#/$defs/WarningCode");
    let required: Vec<&str> = w["required"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|v| v.as_str())
        .collect();
    assert_eq!(required, ["code", "message"]);
    for key in ["run", "channel", "parameters", "message"] {
        assert!(w["properties"].get(key).is_some(), "Warning lacks `{key}`");
    }
    let codes: Vec<&str> = schema["$defs"]["WarningCode"]["oneOf"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|v| v["const"].as_str())
        .collect();
    let all: Vec<&str> = sandvib_model::WarningCode::ALL
        .iter()
        .map(|c| c.as_str())
        .collect();
    assert_eq!(codes, all);
}

/// The repository is self-contained: no test, example, benchmark, pipeline or CI script reads
/// the published data beside the clone (`../shared`); the data it tests against is copied
/// into `data-samples/`. Prose may name the published source; a path to it may not appear.
#[test]
fn nothing_reads_the_published_data_beside_the_clone() {
    let root = crates_dir().join("..");
    let mut files: Vec<PathBuf> = sources(&crates_dir());
    for dir in ["pipelines", "data-samples", ".ci", "fuzz", "benches"] {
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
