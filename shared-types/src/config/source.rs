//! Reading a TOML file so that every error can say where: file, dotted key and line.

use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use toml_edit::{Item, Value};

/// One thing wrong in a configuration file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    /// Dotted key path (`arm.l1_mm`, `left.fc_px[1]`), when known.
    pub key: Option<String>,
    /// 1-based line in the file, when known.
    pub line: Option<usize>,
    /// What is wrong, and what would be right.
    pub message: String,
}

/// A configuration file that could not be used. Lists every problem found, each with its key
/// and line, so one edit fixes them all.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct ConfigError {
    /// The file.
    pub file: PathBuf,
    /// What is wrong with it (at least one).
    pub problems: Vec<Problem>,
}

impl std::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (i, p) in self.problems.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{}", self.file.display())?;
            if let Some(line) = p.line {
                write!(f, ":{line}")?;
            }
            write!(f, ": ")?;
            if let Some(key) = &p.key {
                write!(f, "`{key}`: ")?;
            }
            write!(f, "{}", p.message)?;
        }
        Ok(())
    }
}

impl ConfigError {
    /// An error about the file as a whole (cannot read it, or a cross-file inconsistency).
    pub fn whole_file(file: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self {
            file: file.into(),
            problems: vec![Problem {
                key: None,
                line: None,
                message: message.into(),
            }],
        }
    }

    /// Whether any problem names `key`.
    pub fn mentions(&self, key: &str) -> bool {
        self.problems.iter().any(|p| p.key.as_deref() == Some(key))
    }
}

/// A parsed TOML file kept with its text, so validation can point at lines.
pub struct Source {
    path: PathBuf,
    text: String,
    doc: Option<toml_edit::Document<String>>,
}

impl Source {
    /// Reads a file.
    pub fn read(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .map_err(|e| ConfigError::whole_file(path, format!("cannot read: {e}")))?;
        Ok(Self::from_text(path, text))
    }

    /// A file given as text (`path` is only used in messages).
    pub fn from_text(path: impl Into<PathBuf>, text: impl Into<String>) -> Self {
        let text = text.into();
        let doc = toml_edit::Document::parse(text.clone()).ok();
        Self {
            path: path.into(),
            text,
            doc,
        }
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Deserialises the raw (unvalidated) structure; syntax errors, wrong types, unknown and
    /// missing keys come back with their line and, where it can be found, their key.
    pub fn parse<T: DeserializeOwned>(&self) -> Result<T, ConfigError> {
        toml::from_str(&self.text).map_err(|e| {
            let span = e.span();
            let key = span.as_ref().and_then(|s| self.key_at(s.start));
            let line = span.map(|s| self.line_of(s.start));
            ConfigError {
                file: self.path.clone(),
                problems: vec![Problem {
                    key,
                    line,
                    message: e.message().trim().to_string(),
                }],
            }
        })
    }

    /// The 1-based line of a byte offset.
    pub fn line_of(&self, offset: usize) -> usize {
        let end = offset.min(self.text.len());
        1 + self.text.as_bytes()[..end]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
    }

    /// The line where a dotted key (`a.b`, `a.b[2]`) is written, if it is.
    pub fn line_of_key(&self, key: &str) -> Option<usize> {
        let doc = self.doc.as_ref()?;
        let path = split_key(key);
        let span = span_in_item(doc.as_item(), &path)?;
        Some(self.line_of(span.start))
    }

    /// The deepest dotted key whose key or value covers `offset`.
    fn key_at(&self, offset: usize) -> Option<String> {
        let doc = self.doc.as_ref()?;
        let mut best = None;
        deepest_in_item(doc.as_item(), offset, String::new(), &mut best);
        best
    }

    /// Builds the error for a list of validation problems given as `(key, message)`.
    pub fn invalid(&self, problems: Vec<(String, String)>) -> ConfigError {
        ConfigError {
            file: self.path.clone(),
            problems: problems
                .into_iter()
                .map(|(key, message)| Problem {
                    line: self.line_of_key(&key),
                    key: Some(key),
                    message,
                })
                .collect(),
        }
    }
}

/// `a.b[2].c` → `["a", "b", "2", "c"]`.
fn split_key(key: &str) -> Vec<String> {
    key.split('.')
        .flat_map(|part| part.split(['[', ']']).filter(|s| !s.is_empty()))
        .map(str::to_string)
        .collect()
}

fn span_in_item(item: &Item, path: &[String]) -> Option<Range<usize>> {
    let Some((first, rest)) = path.split_first() else {
        return item.span();
    };
    match item {
        Item::Table(t) => {
            let (k, child) = t.get_key_value(first)?;
            if rest.is_empty() {
                k.span().or_else(|| child.span())
            } else {
                span_in_item(child, rest)
            }
        }
        Item::Value(v) => span_in_value(v, path),
        Item::ArrayOfTables(a) => {
            let child = a.get(first.parse().ok()?)?;
            span_in_item(&Item::Table(child.clone()), rest).or_else(|| child.span())
        }
        Item::None => None,
    }
}

fn span_in_value(value: &Value, path: &[String]) -> Option<Range<usize>> {
    let Some((first, rest)) = path.split_first() else {
        return value.span();
    };
    match value {
        Value::InlineTable(t) => {
            let (k, child) = t.get_key_value(first)?;
            let child = child.as_value()?;
            if rest.is_empty() {
                k.span().or_else(|| child.span())
            } else {
                span_in_value(child, rest)
            }
        }
        Value::Array(a) => span_in_value(a.get(first.parse().ok()?)?, rest),
        _ => None,
    }
}

fn contains(span: Option<Range<usize>>, offset: usize) -> bool {
    span.is_some_and(|s| s.start <= offset && offset < s.end.max(s.start + 1))
}

fn join(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_string()
    } else {
        format!("{prefix}.{key}")
    }
}

fn deepest_in_item(item: &Item, offset: usize, prefix: String, best: &mut Option<String>) {
    match item {
        Item::Table(t) => {
            for (k, child) in t.iter() {
                let path = join(&prefix, k);
                if contains(t.key(k).and_then(|k| k.span()), offset)
                    || contains(child.span(), offset)
                {
                    *best = Some(path.clone());
                }
                deepest_in_item(child, offset, path, best);
            }
        }
        Item::Value(v) => deepest_in_value(v, offset, prefix, best),
        Item::ArrayOfTables(a) => {
            for (i, t) in a.iter().enumerate() {
                deepest_in_item(
                    &Item::Table(t.clone()),
                    offset,
                    format!("{prefix}[{i}]"),
                    best,
                );
            }
        }
        Item::None => {}
    }
}

fn deepest_in_value(value: &Value, offset: usize, prefix: String, best: &mut Option<String>) {
    match value {
        Value::InlineTable(t) => {
            for (k, child) in t.iter() {
                let path = join(&prefix, k);
                if contains(t.key(k).and_then(|k| k.span()), offset)
                    || contains(child.span(), offset)
                {
                    *best = Some(path.clone());
                }
                deepest_in_value(child, offset, path, best);
            }
        }
        Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                let path = format!("{prefix}[{i}]");
                if contains(v.span(), offset) {
                    *best = Some(path.clone());
                }
                deepest_in_value(v, offset, path, best);
            }
        }
        _ => {}
    }
}

/// What [`ConfigError::file`] says for a value set in code rather than read from a file.
pub const IN_CODE: &str = "(set in code)";

/// Collects validation problems as `(dotted key, message)`.
#[derive(Debug, Default)]
pub struct Checker {
    problems: Vec<(String, String)>,
}

impl Checker {
    /// Records a problem with `key` unless `ok`.
    pub fn require(&mut self, ok: bool, key: &str, message: impl FnOnce() -> String) {
        if !ok {
            self.problems.push((key.to_string(), message()));
        }
    }

    /// A finite number strictly above `min`.
    pub fn above(&mut self, key: &str, value: f64, min: f64, unit: &str) {
        self.require(value.is_finite() && value > min, key, || {
            format!("must be a finite number above {min} {unit} (got {value})")
        });
    }

    /// A finite number in `[min, max]`.
    pub fn within(&mut self, key: &str, value: f64, min: f64, max: f64, unit: &str) {
        self.require(
            value.is_finite() && (min..=max).contains(&value),
            key,
            || format!("must be between {min} and {max} {unit} (got {value})"),
        );
    }

    /// A finite number.
    pub fn finite(&mut self, key: &str, value: f64) {
        self.require(value.is_finite(), key, || {
            format!("must be a finite number (got {value})")
        });
    }

    /// Records a problem unconditionally.
    pub fn problem(&mut self, key: &str, message: impl Into<String>) {
        self.problems.push((key.to_string(), message.into()));
    }

    /// Whether nothing is wrong so far.
    pub fn is_clean(&self) -> bool {
        self.problems.is_empty()
    }

    /// For a value set in code (the typed configs' `with_*` setters): `Ok(value)` if nothing
    /// was recorded, else the error naming every key, with [`IN_CODE`] for the file.
    pub fn in_code<T>(self, value: impl FnOnce() -> T) -> Result<T, ConfigError> {
        if self.problems.is_empty() {
            return Ok(value());
        }
        Err(ConfigError {
            file: PathBuf::from(IN_CODE),
            problems: self
                .problems
                .into_iter()
                .map(|(key, message)| Problem {
                    key: Some(key),
                    line: None,
                    message,
                })
                .collect(),
        })
    }

    /// `Ok(value)` if nothing was recorded, else the error naming every key and line.
    pub fn finish<T>(self, source: &Source, value: impl FnOnce() -> T) -> Result<T, ConfigError> {
        if self.problems.is_empty() {
            Ok(value())
        } else {
            Err(source.invalid(self.problems))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "top = 1\n[arm]\nl1_mm = 300.0\nl2_mm = \"long\"\n\n[left]\nfc_px = [1.0,\n  2.0]\nk = { a = 1, b = 2 }\n";

    #[derive(serde::Deserialize, Debug)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Arm {
        l1_mm: f64,
        l2_mm: f64,
    }

    #[test]
    fn lines_of_keys_nested_arrays_and_inline_tables() {
        let s = Source::from_text("x.toml", TEXT);
        assert_eq!(s.line_of_key("top"), Some(1));
        assert_eq!(s.line_of_key("arm"), Some(2));
        assert_eq!(s.line_of_key("arm.l1_mm"), Some(3));
        assert_eq!(s.line_of_key("left.fc_px[1]"), Some(8));
        assert_eq!(s.line_of_key("left.k.b"), Some(9));
        assert_eq!(s.line_of_key("left.nope"), None);
    }

    #[test]
    fn type_errors_name_key_and_line() {
        #[derive(serde::Deserialize, Debug)]
        #[allow(dead_code)]
        struct Top {
            top: i64,
            arm: Arm,
            left: toml::Value,
        }
        let s = Source::from_text("x.toml", TEXT);
        let err = s.parse::<Top>().unwrap_err();
        let p = &err.problems[0];
        assert_eq!(p.line, Some(4), "{err}");
        assert_eq!(p.key.as_deref(), Some("arm.l2_mm"), "{err}");
        assert!(
            err.to_string().starts_with("x.toml:4: `arm.l2_mm`: "),
            "{err}"
        );
    }

    #[test]
    fn unknown_keys_are_errors_with_their_line() {
        let s = Source::from_text("x.toml", "l1_mm = 1.0\nl2_mm = 2.0\nl3_mm = 3.0\n");
        let err = s.parse::<Arm>().unwrap_err();
        assert_eq!(err.problems[0].line, Some(3), "{err}");
        assert!(err.problems[0].message.contains("l3_mm"), "{err}");
    }

    #[test]
    fn checker_collects_every_problem() {
        let s = Source::from_text("x.toml", TEXT);
        let mut c = Checker::default();
        c.above("arm.l1_mm", -1.0, 0.0, "mm");
        c.within("left.fc_px[1]", 5.0, 0.0, 1.0, "px");
        c.finite("top", 1.0);
        let err = c.finish(&s, || ()).unwrap_err();
        assert_eq!(err.problems.len(), 2);
        assert_eq!(err.problems[0].line, Some(3));
        assert_eq!(err.problems[1].line, Some(8));
        assert!(
            err.to_string()
                .contains("x.toml:8: `left.fc_px[1]`: must be between")
        );
    }

    #[test]
    fn syntax_errors_have_a_line() {
        let s = Source::from_text("x.toml", "a = 1\nb = = 2\n");
        let err = s.parse::<toml::Value>().unwrap_err();
        assert_eq!(err.problems[0].line, Some(2), "{err}");
    }
}
