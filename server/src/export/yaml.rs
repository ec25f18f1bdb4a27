//! A block-style YAML writer for JSON values, enough for ROS 2 messages. Floats always carry a
//! decimal point and never an exponent, because `ros2 topic pub` reads YAML with PyYAML, whose
//! YAML 1.1 resolver takes `1e-05` for a string; strings are written JSON-quoted, which YAML's
//! double-quoted style reads identically.

use serde_json::Value;

pub fn to_yaml(value: &Value) -> String {
    let mut out = String::new();
    match value {
        Value::Object(map) if !map.is_empty() => write_map(&mut out, map, 0, false),
        Value::Array(items) if !items.is_empty() => write_seq(&mut out, items, 0),
        other => {
            out.push_str(&scalar(other));
            out.push('\n');
        }
    }
    out
}

fn scalar(value: &Value) -> String {
    match value {
        Value::Null => "null".into(),
        Value::Bool(b) => b.to_string(),
        Value::Number(n) => {
            if n.is_f64() {
                let f = n.as_f64().unwrap_or(0.0);
                // Rust's `Display` for f64 is the shortest round-trip decimal, without exponent.
                let s = format!("{f}");
                if s.contains('.') { s } else { format!("{s}.0") }
            } else {
                n.to_string()
            }
        }
        Value::String(s) => serde_json::to_string(s).unwrap_or_else(|_| "\"\"".into()),
        Value::Array(_) => "[]".into(),
        Value::Object(_) => "{}".into(),
    }
}

fn indent(out: &mut String, level: usize) {
    for _ in 0..level {
        out.push_str("  ");
    }
}

/// Keys are written plain when YAML 1.1 and 1.2 both read them back as the same string.
fn key(k: &str) -> String {
    const RESERVED: [&str; 12] = [
        "y", "n", "yes", "no", "on", "off", "true", "false", "null", "nan", "inf", "",
    ];
    let plain = k
        .chars()
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && k.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        && !RESERVED.contains(&k.to_ascii_lowercase().as_str());
    if plain {
        k.to_string()
    } else {
        scalar(&Value::String(k.to_string()))
    }
}

/// Writes `map` at `level`; with `inline_first` the first key continues the current line (the
/// `- ` of a sequence item).
fn write_map(
    out: &mut String,
    map: &serde_json::Map<String, Value>,
    level: usize,
    inline_first: bool,
) {
    for (i, (k, value)) in map.iter().enumerate() {
        if !(inline_first && i == 0) {
            indent(out, level);
        }
        out.push_str(&key(k));
        out.push(':');
        write_value(out, value, level + 1);
    }
}

fn write_seq(out: &mut String, items: &[Value], level: usize) {
    for item in items {
        indent(out, level);
        out.push('-');
        match item {
            Value::Object(m) if !m.is_empty() => {
                out.push(' ');
                write_map(out, m, level + 1, true);
            }
            other => write_value(out, other, level + 1),
        }
    }
}

fn write_value(out: &mut String, value: &Value, level: usize) {
    match value {
        Value::Object(m) if !m.is_empty() => {
            out.push('\n');
            write_map(out, m, level, false);
        }
        Value::Array(a) if !a.is_empty() => {
            out.push('\n');
            write_seq(out, a, level);
        }
        other => {
            out.push(' ');
            out.push_str(&scalar(other));
            out.push('\n');
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    // serde_json maps are ordered by key.
    #[test]
    fn floats_keep_a_point_and_no_exponent() {
        let y = to_yaml(&json!({"a": 1e-7, "b": 3.0, "c": 2, "s": "x: y", "e": []}));
        assert_eq!(y, "a: 0.0000001\nb: 3.0\nc: 2\ne: []\ns: \"x: y\"\n");
    }

    #[test]
    fn nested_sequences_of_maps() {
        let y = to_yaml(&json!({"p": [{"x": 1.5, "q": {"w": 1.0}}, 2], "y": 1}));
        assert_eq!(y, "p:\n  - q:\n      w: 1.0\n    x: 1.5\n  - 2\n\"y\": 1\n");
    }
}
