//! The committed schemas in `schemas/` are the ones the types generate. After a change to a
//! report type, `SANDVIB_UPDATE_SCHEMAS=1 cargo test --workspace --test schemas` rewrites
//! them; the diff then shows readers of the files what changed.

use std::path::PathBuf;

fn schemas_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../schemas")
}

#[test]
fn committed_schemas_are_the_generated_ones() {
    let update = std::env::var_os("SANDVIB_UPDATE_SCHEMAS").is_some();
    let mut stale = Vec::new();
    for (file, schema) in sandvib_pipeline::schema::all() {
        let path = schemas_dir().join(file);
        let text = serde_json::to_string_pretty(&schema).unwrap() + "\n";
        if update {
            std::fs::create_dir_all(schemas_dir()).unwrap();
            std::fs::write(&path, &text).unwrap();
            continue;
        }
        match std::fs::read_to_string(&path) {
            Ok(committed) if committed == text => {}
            Ok(_) => stale.push(format!(
                "{} differs from the generated schema",
                path.display()
            )),
            Err(e) => stale.push(format!("{}: {e}", path.display())),
        }
        // The validator implements every keyword the generated schema uses.
        let unknown = sandvib_pipeline::schema::unsupported_keywords(&schema);
        assert!(unknown.is_empty(), "{file} uses {unknown:?}");
    }
    assert!(
        stale.is_empty(),
        "{}\nrun `SANDVIB_UPDATE_SCHEMAS=1 cargo test --workspace --test schemas` and commit schemas/",
        stale.join("\n")
    );
}

/// `history` and `check` read the `fit.json` of earlier test days: a file without the fields
/// added since (an offset's `found`, a vehicle value's `information_ratio_given`) still reads,
/// with those fields at their defaults.
#[test]
fn fit_json_of_earlier_versions_still_reads() {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../pipelines/outputs/sample/fit.json");
    let mut fit: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    // The committed outputs have their time redacted (`.ci/same-outputs.py`).
    fit["wall_time_s"] = serde_json::json!(1.0);
    let mut removed = 0;
    for run in fit["data_quality"].as_array_mut().unwrap() {
        for o in run["offsets"].as_array_mut().unwrap() {
            removed += usize::from(o.as_object_mut().unwrap().remove("found").is_some());
        }
    }
    for v in fit["vehicle"].as_array_mut().unwrap() {
        let v = v.as_object_mut().unwrap();
        removed += usize::from(v.remove("information_ratio_given").is_some());
    }
    assert!(
        removed > 20,
        "{removed} fields removed from {}",
        path.display()
    );
    let text = serde_json::to_string(&fit).unwrap();
    let report = sandvib_pipeline::FitReport::from_json(&text, "fit.json (earlier version)")
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(
        report
            .data_quality
            .iter()
            .flat_map(|q| &q.offsets)
            .all(|o| !o.found)
    );
    assert!(
        report
            .vehicle
            .iter()
            .all(|v| v.information_ratio_given.is_none())
    );
}
