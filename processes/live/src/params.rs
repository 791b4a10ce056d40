//! The tunable keys of `controller.toml` as Foxglove parameters: their current values (read from
//! the file, then as the owners accept changes), and a viewer's value turned into the TOML
//! literal the owning process checks exactly as it checks the file.

use foxglove::websocket::{Parameter, ParameterType, ParameterValue};
use momac_types::config::tunable::{self, Kind, Tunable};
use toml_edit::Value;

/// The type of a key's value, as a Foxglove parameter holds it.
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

impl ParamTable {
    /// The keys of `tunable` with their values in `controller_text`.
    ///
    /// # Errors
    ///
    /// A key has no plain value in the text (the file passed the loader, so this is a table
    /// out of step with the file's layout).
    pub fn from_controller(
        controller_text: &str,
        tunable: &'static [Tunable],
    ) -> Result<Self, String> {
        let entries = tunable
            .iter()
            .map(|t| {
                let literal = tunable::literal_in(controller_text, t.key)
                    .ok_or_else(|| format!("controller.toml has no value at {}", t.key))?;
                let kind = match t.kind {
                    Kind::Integer => ValueKind::Integer,
                    Kind::Float => ValueKind::Float,
                    Kind::Choice(_) => ValueKind::String,
                    Kind::Bool => ValueKind::Bool,
                };
                Ok(Entry {
                    key: t.key.to_owned(),
                    owner: t.owner.process_name(),
                    kind,
                    literal,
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

    fn text() -> String {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/controller.toml");
        std::fs::read_to_string(path).unwrap()
    }

    fn table() -> ParamTable {
        ParamTable::from_controller(&text(), tunable::TUNABLE).unwrap()
    }

    fn p(name: &str, value: ParameterValue) -> Parameter {
        Parameter {
            name: name.to_owned(),
            r#type: None,
            value: Some(value),
        }
    }

    fn value_of(t: &ParamTable, key: &str) -> Option<ParameterValue> {
        t.parameters(&[key.to_owned()]).pop().and_then(|p| p.value)
    }

    #[test]
    fn every_tunable_key_is_offered_typed_with_its_value_in_the_file() {
        let t = table();
        assert_eq!(t.parameters(&[]).len(), tunable::TUNABLE.len());
        assert!(t.parameters(&[]).iter().all(|p| p.value.is_some()));
        assert_eq!(
            value_of(&t, "segment.threshold"),
            Some(ParameterValue::Integer(200))
        );
        assert_eq!(
            value_of(&t, "prediction.method"),
            Some(ParameterValue::String("linear".into()))
        );
        let speed = t
            .parameters(&["platform.max_speed_mm_s".into()])
            .pop()
            .unwrap();
        assert_eq!(speed.value, Some(ParameterValue::Float64(100.0)));
        assert_eq!(speed.r#type, Some(ParameterType::Float64));
        assert_eq!(
            value_of(&t, "triangulation.skew_compensation"),
            Some(ParameterValue::Bool(true))
        );
        assert!(ParamTable::from_controller("[segment]\n", tunable::TUNABLE).is_err());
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
            lit("platform.max_speed_mm_s", ParameterValue::Integer(1)),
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
            value_of(&t, "segment.threshold"),
            Some(ParameterValue::Integer(150))
        );
    }
}
