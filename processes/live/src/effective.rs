//! The controller file as the run ends: `controller.toml` with every change its owners
//! accepted while running, written to the session folder after each change
//! ([`EFFECTIVE_FILE`]), so a run tuned from a viewer can be repeated from its files.

use std::path::{Path, PathBuf};

use anyhow::{Context as _, Result};
use toml_edit::{DocumentMut, Item, Value};

/// The file's name in the session folder.
pub const EFFECTIVE_FILE: &str = "controller.effective.toml";

/// The edited controller file.
#[derive(Debug)]
pub struct EffectiveConfig {
    doc: DocumentMut,
    path: PathBuf,
}

impl EffectiveConfig {
    /// `controller_text` as loaded, to be written as `dir/controller.effective.toml`.
    ///
    /// # Errors
    ///
    /// The text is not TOML (it was loaded and checked, so this does not happen).
    pub fn new(controller_text: &str, dir: &Path) -> Result<Self> {
        Ok(Self {
            doc: controller_text
                .parse()
                .context("controller.toml is not TOML")?,
            path: dir.join(EFFECTIVE_FILE),
        })
    }

    /// Where it is written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// `key` (dotted) is now `literal`, keeping the line's comment; then the file is written
    /// (to a temporary name, then renamed: never half written).
    ///
    /// # Errors
    ///
    /// The literal is not a TOML value, the key's table is missing, or the file cannot be
    /// written.
    pub fn apply(&mut self, key: &str, literal: &str) -> Result<()> {
        let value: Value = literal
            .parse()
            .with_context(|| format!("{key} = {literal} is not a TOML value"))?;
        let (tables, last) = key.rsplit_once('.').unwrap_or(("", key));
        let mut item = self.doc.as_item_mut();
        for part in tables.split('.').filter(|p| !p.is_empty()) {
            item = item
                .get_mut(part)
                .with_context(|| format!("controller.toml has no table for {key}"))?;
        }
        let table = item
            .as_table_like_mut()
            .with_context(|| format!("{tables} in controller.toml is not a table"))?;
        match table.get_mut(last) {
            Some(Item::Value(old)) => {
                let decor = old.decor().clone();
                *old = value;
                *old.decor_mut() = decor;
            }
            _ => {
                table.insert(last, Item::Value(value));
            }
        }
        let tmp = self.path.with_extension("toml.tmp");
        std::fs::write(&tmp, self.doc.to_string())
            .and_then(|()| std::fs::rename(&tmp, &self.path))
            .with_context(|| format!("writing {}", self.path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accepted_changes_are_written_keeping_the_comments() {
        let dir = tempfile::tempdir().unwrap();
        let text = "[segment]\nthreshold = 200             # pixels strictly brighter\n\n[platform]\nmax_speed_mm_s = 100.0\n";
        let mut e = EffectiveConfig::new(text, dir.path()).unwrap();
        assert!(!e.path().exists(), "nothing changed, nothing written");
        e.apply("segment.threshold", "180").unwrap();
        e.apply("platform.max_speed_mm_s", "80.0").unwrap();
        let got = std::fs::read_to_string(e.path()).unwrap();
        assert!(
            got.contains("threshold = 180             # pixels strictly brighter"),
            "{got}"
        );
        assert!(got.contains("max_speed_mm_s = 80.0"), "{got}");
        assert!(e.apply("nope.key", "1").is_err());
        assert!(e.apply("segment.threshold", "not toml ]").is_err());
    }
}
