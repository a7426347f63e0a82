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
