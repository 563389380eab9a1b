//! A small JSON Schema checker for the subset the log schemas use: `type` (one or a list),
//! `properties`, `required`, `items`, `minItems`/`maxItems`, `minimum`/`maximum`, `const`,
//! `oneOf`. Enough to prove that what we write is what Foxglove's schemas describe, without a
//! heavyweight validator dependency. Keywords outside this subset are ignored (`title`,
//! `description`, `contentEncoding`, `$comment`).

use serde_json::Value;

/// Check `value` against `schema`; returns every violation as `path: problem`.
pub fn check(schema: &Value, value: &Value) -> Vec<String> {
    let mut out = Vec::new();
    check_at(schema, value, "$", &mut out);
    out
}

/// Parse both texts and [`check`]; a parse failure is reported as a violation.
pub fn check_json(schema_json: &str, value_json: &[u8]) -> Vec<String> {
    let schema: Value = match serde_json::from_str(schema_json) {
        Ok(s) => s,
        Err(e) => return vec![format!("schema is not JSON: {e}")],
    };
    let value: Value = match serde_json::from_slice(value_json) {
        Ok(v) => v,
        Err(e) => return vec![format!("message is not JSON: {e}")],
    };
    check(&schema, &value)
}

fn type_ok(t: &str, v: &Value) -> bool {
    match t {
        "object" => v.is_object(),
        "array" => v.is_array(),
        "string" => v.is_string(),
        "number" => v.is_number(),
        "integer" => v.is_i64() || v.is_u64(),
        "boolean" => v.is_boolean(),
        "null" => v.is_null(),
        _ => true,
    }
}

fn check_at(schema: &Value, v: &Value, path: &str, out: &mut Vec<String>) {
    let Some(s) = schema.as_object() else {
        return;
    };
    match s.get("type") {
        Some(Value::String(t)) if !type_ok(t, v) => {
            out.push(format!("{path}: expected {t}, found {v}"));
            return;
        }
        Some(Value::Array(ts)) if !ts.iter().any(|t| t.as_str().is_some_and(|t| type_ok(t, v))) => {
            out.push(format!("{path}: expected one of {ts:?}, found {v}"));
            return;
        }
        _ => {}
    }
    if let Some(c) = s.get("const")
        && c != v
    {
        out.push(format!("{path}: expected {c}, found {v}"));
    }
    if let Some(Value::Array(alts)) = s.get("oneOf") {
        let n = alts
            .iter()
            .filter(|alt| {
                let mut e = Vec::new();
                check_at(alt, v, path, &mut e);
                e.is_empty()
            })
            .count();
        if n != 1 {
            out.push(format!("{path}: {v} matches {n} of the oneOf alternatives"));
        }
    }
    if let Some(x) = v.as_f64() {
        if let Some(min) = s.get("minimum").and_then(Value::as_f64)
            && x < min
        {
            out.push(format!("{path}: {x} < minimum {min}"));
        }
        if let Some(max) = s.get("maximum").and_then(Value::as_f64)
            && x > max
        {
            out.push(format!("{path}: {x} > maximum {max}"));
        }
    }
    if let Some(obj) = v.as_object() {
        if let Some(Value::Array(req)) = s.get("required") {
            for r in req.iter().filter_map(Value::as_str) {
                if !obj.contains_key(r) {
                    out.push(format!("{path}: required property {r:?} missing"));
                }
            }
        }
        if let Some(Value::Object(props)) = s.get("properties") {
            for (k, sub) in props {
                if let Some(val) = obj.get(k) {
                    check_at(sub, val, &format!("{path}.{k}"), out);
                }
            }
        }
    }
    if let Some(arr) = v.as_array() {
        if let Some(min) = s.get("minItems").and_then(Value::as_u64)
            && (arr.len() as u64) < min
        {
            out.push(format!("{path}: {} items < minItems {min}", arr.len()));
        }
        if let Some(max) = s.get("maxItems").and_then(Value::as_u64)
            && (arr.len() as u64) > max
        {
            out.push(format!("{path}: {} items > maxItems {max}", arr.len()));
        }
        if let Some(items) = s.get("items") {
            for (i, item) in arr.iter().enumerate() {
                check_at(items, item, &format!("{path}[{i}]"), out);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn checker_catches_each_kind_of_violation() {
        let schema = json!({"type":"object","required":["a"],"properties":{
            "a":{"type":"array","items":{"type":"number"},"minItems":2,"maxItems":2},
            "b":{"type":"integer","minimum":0,"maximum":9},
            "c":{"oneOf":[{"const":0},{"const":2}]}}});
        assert!(check(&schema, &json!({"a":[1.0,2.0],"b":3,"c":2})).is_empty());
        assert_eq!(check(&schema, &json!({"b":3})).len(), 1);
        assert_eq!(check(&schema, &json!({"a":[1.0],"b":3})).len(), 1);
        assert_eq!(check(&schema, &json!({"a":[1.0,"x"],"b":10})).len(), 2);
        assert_eq!(
            check(&schema, &json!({"a":[1.0,2.0],"b":1.5,"c":1})).len(),
            2
        );
    }
}
