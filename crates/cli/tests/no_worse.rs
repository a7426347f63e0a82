//! Issue 32's "no parameter worse than today by more than 0.5 percentage points" on the open
//! set and the sample set, held for every change after it: each file in `no-worse/` names a
//! committed fit (`pipelines/outputs/NAME/fit.json`, which CI's `.ci/same-outputs.py check`
//! holds equal to what the pipeline writes, so a change that moves it updates it), the truth
//! (inline, or the sand file the logs were generated on) and each parameter's signed error
//! in % when the issue was filed. A new case is a new file.

mod common;

use common::{against_truth, root};

/// One case: the committed output, the truth, the errors before and the allowance.
struct Case {
    name: String,
    output: serde_json::Value,
    truth: toml::Table,
    before: toml::Table,
    allowance_pp: f64,
}

fn cases() -> Vec<Case> {
    let dir = root().join("crates/cli/tests/no-worse");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no cases in {}", dir.display());
    files
        .iter()
        .map(|path| {
            let read = |p: &std::path::Path| {
                std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
            };
            let t: toml::Table = read(path)
                .parse()
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            let table = |v: &toml::Value| v.as_table().unwrap().clone();
            let truth = match (t.get("truth"), t.get("truth_file")) {
                (Some(v), None) => table(v),
                (None, Some(f)) => read(&root().join(f.as_str().unwrap()))
                    .parse()
                    .unwrap_or_else(|e| panic!("{f}: {e}")),
                _ => panic!("{}: give `truth` or `truth_file`", path.display()),
            };
            let output = root().join(t["output"].as_str().unwrap());
            Case {
                name: path.file_stem().unwrap().to_string_lossy().into_owned(),
                output: serde_json::from_str(&read(&output))
                    .unwrap_or_else(|e| panic!("{}: {e}", output.display())),
                truth,
                before: table(&t["before"]),
                allowance_pp: t["allowance_pp"].as_float().unwrap(),
            }
        })
        .collect()
}

fn number(v: &toml::Value) -> f64 {
    v.as_float()
        .or_else(|| v.as_integer().map(|i| i as f64))
        .unwrap()
}

#[test]
fn no_parameter_is_worse_than_at_issue_32s_filing() {
    let mut failures = Vec::new();
    for case in cases() {
        assert_eq!(
            case.before.len(),
            7,
            "{}: seven parameters before",
            case.name
        );
        for (name, before) in &case.before {
            let truth = number(
                case.truth
                    .get(name)
                    .unwrap_or_else(|| panic!("{}: no truth for {name}", case.name)),
            );
            let (err, _, _) = against_truth(&case.output, name, truth);
            let before = number(before);
            let worse = err.abs() - before.abs();
            println!(
                "{} {name}: {before:+.3} % then, {err:+.3} % now ({worse:+.3} pp)",
                case.name
            );
            if worse > case.allowance_pp {
                failures.push(format!(
                    "{}: {name} {err:+.3} % against {before:+.3} % at the filing, {worse:.3} pp worse (allowed {})",
                    case.name, case.allowance_pp
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
