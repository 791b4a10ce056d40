//! The tunable keys of `controller.toml` as Foxglove parameters: their current values (read from
//! the file, then as the owners accept changes), and a viewer's value turned into the TOML
//! literal the owning process checks exactly as it checks the file.

use foxglove::websocket::{Parameter, ParameterType, ParameterValue};
use toml_edit::{DocumentMut, Item, Value};

/// The TOML type of a key's value, from the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ValueKind {
    /// An integer.
    Integer,
    /// A float.
    Float,
    /// A string (a choice: `"kalman"`).
    String,
    /// A boolean.
    Bool,
}

/// One tunable key.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    /// The dotted key (`segment.threshold`): the parameter's name.
    pub key: String,
    /// The process that applies it.
    pub owner: &'static str,
    /// Its type.
    pub kind: ValueKind,
    /// Its value, as a TOML literal.
    pub literal: String,
}

/// Every tunable key and its value.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamTable {
    entries: Vec<Entry>,
}

fn item<'a>(doc: &'a DocumentMut, key: &str) -> Option<&'a Item> {
    let mut it = doc.as_item();
    for part in key.split('.') {
        it = it.get(part)?;
    }
    Some(it)
}

impl ParamTable {
    /// The keys of `tunable` (key, owner) with their values in `controller_text`.
    ///
    /// # Errors
    ///
    /// The text is not TOML, or a key is missing or not a plain value (the file passed the
    /// loader, so this is a table out of step with the file's layout).
    pub fn from_controller(
        controller_text: &str,
        tunable: impl IntoIterator<Item = (&'static str, &'static str)>,
    ) -> Result<Self, String> {
        let doc: DocumentMut = controller_text
            .parse()
            .map_err(|e| format!("controller.toml is not TOML: {e}"))?;
        let entries = tunable
            .into_iter()
            .map(|(key, owner)| {
                let value = item(&doc, key)
                    .and_then(Item::as_value)
                    .ok_or_else(|| format!("controller.toml has no value at {key}"))?;
                let kind = match value {
                    Value::Integer(_) => ValueKind::Integer,
                    Value::Float(_) => ValueKind::Float,
                    Value::String(_) => ValueKind::String,
                    Value::Boolean(_) => ValueKind::Bool,
                    _ => {
                        return Err(format!(
                            "{key} in controller.toml is not a number, string or boolean"
                        ));
                    }
                };
                Ok(Entry {
                    key: key.to_owned(),
                    owner,
                    kind,
                    literal: value.clone().decorated("", "").to_string(),
                })
            })
            .collect::<Result<_, String>>()?;
        Ok(Self { entries })
    }

    /// The entry of `key`.
    pub fn entry(&self, key: &str) -> Option<&Entry> {
        self.entries.iter().find(|e| e.key == key)
    }

    /// Every entry.
    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }

    /// The parameters named (all of them for an empty list), with their current values.
    pub fn parameters(&self, names: &[String]) -> Vec<Parameter> {
        self.entries
            .iter()
            .filter(|e| names.is_empty() || names.contains(&e.key))
            .map(parameter)
            .collect()
    }

    /// The owner and TOML literal of a viewer's value for a parameter, or why there is none.
    ///
    /// # Errors
    ///
    /// Not a tunable key, no value, or a value of the wrong type.
    pub fn literal_for(&self, p: &Parameter) -> Result<(&'static str, String), String> {
        let e = self
            .entry(&p.name)
            .ok_or_else(|| format!("{} is not a tunable parameter", p.name))?;
        let value = p
            .value
            .as_ref()
            .ok_or_else(|| format!("{}: no value given", p.name))?;
        let literal = match (e.kind, value) {
            (ValueKind::Integer, ParameterValue::Integer(i)) => i.to_string(),
            (ValueKind::Integer, ParameterValue::Float64(f))
                if f.fract() == 0.0 && f.abs() < 9.0e15 =>
            {
                format!("{}", *f as i64)
            }
            (ValueKind::Float, ParameterValue::Float64(f)) if f.is_finite() => float_literal(*f),
            (ValueKind::Float, ParameterValue::Integer(i)) => float_literal(*i as f64),
            (ValueKind::String, ParameterValue::String(s)) => Value::from(s.as_str()).to_string(),
            (ValueKind::Bool, ParameterValue::Bool(b)) => b.to_string(),
            (kind, v) => {
                return Err(format!(
                    "{} takes {}, not {}",
                    e.key,
                    kind_name(kind),
                    value_name(v)
                ));
            }
        };
        Ok((e.owner, literal))
    }

    /// `key` is now `literal` (its owner accepted it).
    pub fn set(&mut self, key: &str, literal: &str) {
        if let Some(e) = self.entries.iter_mut().find(|e| e.key == key) {
            e.literal = literal.to_owned();
        }
    }
}

/// A float as a TOML float literal (`2.0`, not `2`: the loader wants a float).
fn float_literal(f: f64) -> String {
    let s = format!("{f:?}");
    if s.contains(['.', 'e', 'E']) || !f.is_finite() {
        s
    } else {
        format!("{s}.0")
    }
}

fn kind_name(k: ValueKind) -> &'static str {
    match k {
        ValueKind::Integer => "an integer",
        ValueKind::Float => "a number",
        ValueKind::String => "a string",
        ValueKind::Bool => "true or false",
    }
}

fn value_name(v: &ParameterValue) -> String {
    match v {
        ParameterValue::Integer(i) => i.to_string(),
        ParameterValue::Float64(f) => f.to_string(),
        ParameterValue::Bool(b) => b.to_string(),
        ParameterValue::String(s) => format!("{s:?}"),
        _ => "an array or map".to_owned(),
    }
}

fn parameter(e: &Entry) -> Parameter {
    let (r#type, value) = match e.kind {
        ValueKind::Integer => (None, e.literal.parse().ok().map(ParameterValue::Integer)),
        ValueKind::Float => (
            Some(ParameterType::Float64),
            e.literal.parse().ok().map(ParameterValue::Float64),
        ),
        ValueKind::String => (
            None,
            e.literal
                .parse::<Value>()
                .ok()
                .and_then(|v| v.as_str().map(|s| ParameterValue::String(s.to_owned()))),
        ),
        ValueKind::Bool => (None, e.literal.parse().ok().map(ParameterValue::Bool)),
    };
    Parameter {
        name: e.key.clone(),
        r#type,
        value,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "[segment]\nthreshold = 200 # a comment\n[prediction]\nmethod = \"linear\"\nalpha = 0.5\n[triangulation]\nskew_compensation = true\n";

    fn table() -> ParamTable {
        ParamTable::from_controller(
            TEXT,
            [
                ("segment.threshold", "segment"),
                ("prediction.method", "control"),
                ("prediction.alpha", "control"),
                ("triangulation.skew_compensation", "triangulate"),
            ],
        )
        .unwrap()
    }

    fn p(name: &str, value: ParameterValue) -> Parameter {
        Parameter {
            name: name.to_owned(),
            r#type: None,
            value: Some(value),
        }
    }

    #[test]
    fn values_are_read_from_the_file_and_offered_typed() {
        let t = table();
        let all = t.parameters(&[]);
        assert_eq!(all.len(), 4);
        assert_eq!(all[0].value, Some(ParameterValue::Integer(200)));
        assert_eq!(all[1].value, Some(ParameterValue::String("linear".into())));
        assert_eq!(all[2].value, Some(ParameterValue::Float64(0.5)));
        assert_eq!(all[2].r#type, Some(ParameterType::Float64));
        assert_eq!(all[3].value, Some(ParameterValue::Bool(true)));
        assert_eq!(t.parameters(&["prediction.alpha".into()]).len(), 1);
        assert!(ParamTable::from_controller(TEXT, [("segment.nope", "segment")]).is_err());
    }

    #[test]
    fn a_viewers_value_becomes_the_literal_the_owner_checks() {
        let t = table();
        let lit = |name, v| t.literal_for(&p(name, v));
        assert_eq!(
            lit("segment.threshold", ParameterValue::Integer(180)),
            Ok(("segment", "180".into()))
        );
        assert_eq!(
            lit("segment.threshold", ParameterValue::Float64(181.0)),
            Ok(("segment", "181".into()))
        );
        assert!(
            lit("segment.threshold", ParameterValue::Float64(180.5))
                .unwrap_err()
                .contains("takes an integer")
        );
        assert_eq!(
            lit("prediction.alpha", ParameterValue::Integer(1)),
            Ok(("control", "1.0".into()))
        );
        let (_, quoted) = lit(
            "prediction.method",
            ParameterValue::String("kal\"man".into()),
        )
        .unwrap();
        let back: Value = quoted.parse().unwrap();
        assert_eq!(back.as_str(), Some("kal\"man"));
        assert!(lit("segment.nope", ParameterValue::Integer(1)).is_err());
        assert!(
            t.literal_for(&Parameter {
                name: "segment.threshold".into(),
                r#type: None,
                value: None
            })
            .is_err()
        );
        let mut t = t;
        t.set("segment.threshold", "150");
        assert_eq!(
            t.parameters(&["segment.threshold".into()])[0].value,
            Some(ParameterValue::Integer(150))
        );
    }
}
