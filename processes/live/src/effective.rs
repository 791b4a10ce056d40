//! The controller file as the run ends: `controller.toml` with every change its owners
//! accepted while running, written to the session folder after each change
//! ([`EFFECTIVE_FILE`]), so a run tuned from a viewer can be repeated from its files. The edit
//! is the owners' own (`tunable::apply_update`: the key's comment kept, the result checked).

use std::path::{Path, PathBuf};

use anyhow::{Context as _, Result};
use momac_types::config::{Config, tunable};

/// The file's name in the session folder.
pub const EFFECTIVE_FILE: &str = "controller.effective.toml";

/// The edited controller file.
#[derive(Debug)]
pub struct EffectiveConfig {
    config: Config,
    text: String,
    path: PathBuf,
}

impl EffectiveConfig {
    /// `controller_text` as loaded (with the rest of `config`, for the cross-file checks), to
    /// be written as `dir/controller.effective.toml`.
    pub fn new(config: &Config, controller_text: &str, dir: &Path) -> Self {
        Self {
            config: config.clone(),
            text: controller_text.to_owned(),
            path: dir.join(EFFECTIVE_FILE),
        }
    }

    /// Where it is written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// `key` is now `literal`; then the file is written (to a temporary name, then renamed:
    /// never half written).
    ///
    /// # Errors
    ///
    /// The change does not apply to the text (an owner accepted what this build would not:
    /// a different build), or the file cannot be written.
    pub fn apply(&mut self, key: &str, literal: &str) -> Result<()> {
        let (text, controller) = tunable::apply_update(&self.config, &self.text, key, literal)
            .map_err(|reason| anyhow::anyhow!("{key} = {literal}: {reason}"))?;
        self.text = text;
        self.config.controller = controller;
        let tmp = self.path.with_extension("toml.tmp");
        std::fs::write(&tmp, &self.text)
            .and_then(|()| std::fs::rename(&tmp, &self.path))
            .with_context(|| format!("writing {}", self.path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::config::ConfigPaths;

    #[test]
    fn accepted_changes_are_written_keeping_the_comments() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config");
        let config = Config::load(&ConfigPaths::in_dir(dir)).unwrap();
        let text = std::fs::read_to_string(format!("{dir}/controller.toml")).unwrap();
        let out = tempfile::tempdir().unwrap();
        let mut e = EffectiveConfig::new(&config, &text, out.path());
        assert!(!e.path().exists(), "nothing changed, nothing written");
        e.apply("segment.threshold", "180").unwrap();
        e.apply("platform.max_speed_mm_s", "80.0").unwrap();
        let got = std::fs::read_to_string(e.path()).unwrap();
        assert!(got.contains("threshold = 180 "), "{got}");
        assert!(
            got.contains("# pixels strictly brighter are the LED"),
            "{got}"
        );
        assert!(got.contains("max_speed_mm_s = 80.0"), "{got}");
        let reloaded = momac_types::config::load_controller(e.path()).unwrap();
        assert_eq!(reloaded.segment.threshold(), 180);
        assert!(e.apply("nope.key", "1").is_err());
        assert!(e.apply("segment.threshold", "300").is_err());
    }
}
