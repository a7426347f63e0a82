//! The JSON Schemas of the reports, and a validator for the part of JSON Schema 2020-12
//! that they use.
//!
//! The schemas are generated from the types ([`schemars`]) and committed in `schemas/` for
//! readers of the files that do not read Rust; a test keeps the committed files equal to
//! the generated ones, and checks that a pipeline run's outputs validate against them.
//!
//! Why an own validator instead of the `jsonschema` crate: that crate's regex and hashing
//! dependencies unify features with polars' in `cargo test --workspace` and would compile
//! polars a second time (issue 13, item 6). The schemas that `schemars` writes for these
//! types use a dozen keywords; [`validate`] implements exactly those and refuses a schema
//! with any other assertion keyword, so that it never passes a document by not knowing a
//! rule.

use serde_json::Value;

/// A report with a committed schema: its file name in `schemas/` and the generated schema.
pub fn all() -> Vec<(&'static str, Value)> {
    fn of<T: schemars::JsonSchema>() -> Value {
        serde_json::to_value(schemars::schema_for!(T)).expect("a schema serializes")
    }
    vec![
        ("fit.schema.json", of::<crate::FitReport>()),
        ("validation.schema.json", of::<crate::ValidationReport>()),
        ("summary.schema.json", of::<crate::Summary>()),
    ]
}

/// Keywords that only annotate: they assert nothing.
const ANNOTATIONS: [&str; 9] = [
    "$schema",
    "$defs",
    "title",
    "description",
    "format",
    "default",
    "examples",
    "deprecated",
    "readOnly",
];

/// Every way `instance` breaks `schema`, each as `path: what`; empty when it validates.
/// `$ref` is resolved against `schema`'s own `$defs` (`#/$defs/Name`).
pub fn validate(schema: &Value, instance: &Value) -> Vec<String> {
    let mut errors = Vec::new();
    check(schema, schema, instance, "$", &mut errors);
    errors
}

fn type_matches(name: &str, v: &Value) -> bool {
    match name {
        "null" => v.is_null(),
        "boolean" => v.is_boolean(),
        "string" => v.is_string(),
        "array" => v.is_array(),
        "object" => v.is_object(),
        "number" => v.is_number(),
        "integer" => {
            v.is_i64()
                || v.is_u64()
                || v.as_f64()
                    .is_some_and(|x| x.is_finite() && x.fract() == 0.0)
        }
        _ => false,
    }
}

fn check(root: &Value, schema: &Value, v: &Value, at: &str, errors: &mut Vec<String>) {
    let s = match schema {
        Value::Bool(true) => return,
        Value::Bool(false) => {
            errors.push(format!("{at}: no value is allowed here"));
            return;
        }
        Value::Object(s) => s,
        other => {
            errors.push(format!(
                "{at}: the schema is not an object or a boolean: {other}"
            ));
            return;
        }
    };
    for (key, k) in s {
        match key.as_str() {
            "type" => {
                let names: Vec<&str> = match k {
                    Value::String(t) => vec![t.as_str()],
                    Value::Array(ts) => ts.iter().filter_map(Value::as_str).collect(),
                    _ => vec![],
                };
                if !names.iter().any(|t| type_matches(t, v)) {
                    errors.push(format!("{at}: {v} is not of type {}", names.join(" or ")));
                }
            }
            "enum" => {
                if !k.as_array().is_some_and(|a| a.contains(v)) {
                    errors.push(format!("{at}: {v} is not one of {k}"));
                }
            }
            "const" => {
                if k != v {
                    errors.push(format!("{at}: {v} is not {k}"));
                }
            }
            "$ref" => match k.as_str().and_then(|r| r.strip_prefix("#/$defs/")) {
                Some(name) => match root.get("$defs").and_then(|d| d.get(name)) {
                    Some(target) => check(root, target, v, at, errors),
                    None => errors.push(format!("{at}: the schema has no $defs/{name}")),
                },
                None => errors.push(format!("{at}: unsupported $ref {k}")),
            },
            "anyOf" | "oneOf" => {
                let subs = k.as_array().map(Vec::as_slice).unwrap_or_default();
                let n = subs
                    .iter()
                    .filter(|sub| validate_at(root, sub, v, at).is_empty())
                    .count();
                if n == 0 || (key == "oneOf" && n > 1) {
                    errors.push(format!("{at}: {v} matches {n} of the {key} alternatives"));
                }
            }
            "allOf" => {
                for sub in k.as_array().map(Vec::as_slice).unwrap_or_default() {
                    check(root, sub, v, at, errors);
                }
            }
            "properties" => {
                if let (Some(props), Some(obj)) = (k.as_object(), v.as_object()) {
                    for (name, sub) in props {
                        if let Some(x) = obj.get(name) {
                            check(root, sub, x, &format!("{at}.{name}"), errors);
                        }
                    }
                }
            }
            "required" => {
                if let (Some(req), Some(obj)) = (k.as_array(), v.as_object()) {
                    for name in req.iter().filter_map(Value::as_str) {
                        if !obj.contains_key(name) {
                            errors.push(format!("{at}: required `{name}` is missing"));
                        }
                    }
                }
            }
            "additionalProperties" => {
                if let Some(obj) = v.as_object() {
                    let declared = s.get("properties").and_then(Value::as_object);
                    for (name, x) in obj {
                        if !declared.is_some_and(|d| d.contains_key(name)) {
                            check(root, k, x, &format!("{at}.{name}"), errors);
                        }
                    }
                }
            }
            "items" => {
                if let Some(arr) = v.as_array() {
                    let skip = s
                        .get("prefixItems")
                        .and_then(Value::as_array)
                        .map_or(0, Vec::len);
                    for (i, x) in arr.iter().enumerate().skip(skip) {
                        check(root, k, x, &format!("{at}[{i}]"), errors);
                    }
                }
            }
            "prefixItems" => {
                if let (Some(subs), Some(arr)) = (k.as_array(), v.as_array()) {
                    for (i, (sub, x)) in subs.iter().zip(arr).enumerate() {
                        check(root, sub, x, &format!("{at}[{i}]"), errors);
                    }
                }
            }
            "minItems" | "maxItems" => {
                if let (Some(n), Some(arr)) = (k.as_u64(), v.as_array()) {
                    let len = arr.len() as u64;
                    if (key == "minItems" && len < n) || (key == "maxItems" && len > n) {
                        errors.push(format!("{at}: {len} items, {key} is {n}"));
                    }
                }
            }
            "minimum" | "maximum" => {
                if let (Some(bound), Some(x)) = (k.as_f64(), v.as_f64())
                    && ((key == "minimum" && x < bound) || (key == "maximum" && x > bound))
                {
                    errors.push(format!("{at}: {x} is outside its {key} {bound}"));
                }
            }
            other if ANNOTATIONS.contains(&other) => {}
            other => errors.push(format!(
                "{at}: the schema uses `{other}`, which this validator does not implement"
            )),
        }
    }
}

/// The keywords of `schema`, at any depth, that [`validate`] does not implement.
pub fn unsupported_keywords(schema: &Value) -> Vec<String> {
    const KNOWN: [&str; 16] = [
        "type",
        "enum",
        "const",
        "$ref",
        "anyOf",
        "oneOf",
        "allOf",
        "properties",
        "required",
        "additionalProperties",
        "items",
        "prefixItems",
        "minItems",
        "maxItems",
        "minimum",
        "maximum",
    ];
    let mut out = Vec::new();
    let mut stack = vec![schema];
    while let Some(s) = stack.pop() {
        let Some(obj) = s.as_object() else { continue };
        for (key, k) in obj {
            match key.as_str() {
                "properties" | "$defs" => {
                    stack.extend(k.as_object().into_iter().flat_map(|m| m.values()))
                }
                "anyOf" | "oneOf" | "allOf" | "prefixItems" => {
                    stack.extend(k.as_array().into_iter().flatten())
                }
                "items" | "additionalProperties" => stack.push(k),
                key if KNOWN.contains(&key) || ANNOTATIONS.contains(&key) => {}
                other => out.push(other.to_string()),
            }
        }
    }
    out
}

fn validate_at(root: &Value, schema: &Value, v: &Value, at: &str) -> Vec<String> {
    let mut errors = Vec::new();
    check(root, schema, v, at, &mut errors);
    errors
}

#[cfg(test)]
mod tests {
    use super::validate;
    use serde_json::json;

    /// Each case: a schema, a document, and how many errors it must give.
    #[test]
    fn the_validator_finds_what_breaks_a_schema() {
        let schema = json!({
            "type": "object",
            "properties": {
                "a": {"type": ["number", "null"]},
                "b": {"$ref": "#/$defs/B"},
                "c": {"type": "array", "items": {"type": "integer", "minimum": 0}, "maxItems": 2}
            },
            "required": ["a", "b"],
            "additionalProperties": false,
            "$defs": {"B": {"type": "string", "enum": ["off", "on"]}}
        });
        for (doc, n) in [
            (json!({"a": 1.5, "b": "on", "c": [1, 2]}), 0),
            (json!({"a": null, "b": "off"}), 0),
            (json!({"a": "x", "b": "on"}), 1),
            (json!({"b": "maybe"}), 2),
            (json!({"a": 1, "b": "on", "c": [1, -2, 3]}), 2),
            (json!({"a": 1, "b": "on", "d": 0}), 1),
            (json!([]), 1),
        ] {
            let errors = validate(&schema, &doc);
            assert_eq!(errors.len(), n, "{doc}: {errors:?}");
        }
    }

    #[test]
    fn an_unknown_assertion_keyword_is_an_error_not_a_pass() {
        let errors = validate(&json!({"pattern": "^a"}), &json!("b"));
        assert_eq!(errors.len(), 1, "{errors:?}");
        assert!(errors[0].contains("`pattern`"), "{errors:?}");
    }
}
