//! Tuning while running: what a process that owns keys of `controller.toml` does with a
//! `config/update`, written once for `segment`, `triangulate` and `control`.
//!
//! The process watches its [`Tuner`] in its event loop like any subscription; on a wake it
//! calls [`Tuner::poll`] with the first frame it has not processed yet. The tuner ignores the
//! keys the process does not own, checks the others against its own copy of the controller
//! file's text with the loader's checks ([`apply_update`]), publishes the `config/status`
//! (accepted from that frame, or refused and why), logs both, and hands back the new
//! configuration for the process to apply before its next step — never in the middle of one.
//! Each accepted edit is kept in that text, so the next update is checked against the file as
//! it now stands. A restarted process starts from its file again: an update is never
//! replayed (the channel keeps no history).
//!
//! [`Tuning`] is the decision without the ports, for tests and for anything that replays
//! recorded updates.

use std::cell::RefCell;
use std::path::Path;

use anyhow::{Context, Result, bail};
use momac_types::config::tunable::{Owner, apply_update, tunable};
use momac_types::config::{Config, ControllerConfig, Source, parse_controller};
use momac_types::msg::{ConfigStatus, ConfigUpdate};

use crate::ports::{HasWake, Pub, Sub, SubWake};
use crate::process::Process;

/// What one update came to.
#[derive(Debug, Clone, PartialEq)]
pub enum Decision {
    /// A key this process does not own (or no key at all): another process answers.
    NotMine,
    /// Applied: the status to publish, and the configuration to run with from now on.
    Accepted {
        /// The answer (`applied_from_frame_seq` set for a per-frame owner, 0 for control).
        status: ConfigStatus,
        /// The whole controller configuration with the change.
        controller: Box<ControllerConfig>,
    },
    /// Refused: the status to publish (its reason cut to the message's capacity) and the
    /// whole reason.
    Refused {
        /// The answer.
        status: ConfigStatus,
        /// Why, in the loader's words.
        reason: String,
    },
}

/// The decision part of a [`Tuner`]: the owner's keys, its copy of the controller file's text
/// and its configuration as tuned so far. No ports.
#[derive(Debug, Clone)]
pub struct Tuning {
    owner: Owner,
    name: String,
    config: Config,
    text: String,
}

impl Tuning {
    /// Process `name` owning `owner`'s keys, running with `config`, loaded from a controller
    /// file whose text is `controller_text`.
    pub fn new(name: &str, owner: Owner, config: Config, controller_text: String) -> Self {
        Self {
            owner,
            name: name.to_string(),
            config,
            text: controller_text,
        }
    }

    /// Decides on `update` at `now_ns`; `from_frame_seq` is the first frame the process has
    /// not processed yet (ignored for an owner that is not per frame: its status says 0). An
    /// accepted edit is kept: the next update is checked against the edited text.
    pub fn decide(&mut self, update: &ConfigUpdate, from_frame_seq: u64, now_ns: u64) -> Decision {
        let key = update.key();
        if tunable(key).is_none_or(|t| t.owner != self.owner) {
            return Decision::NotMine;
        }
        match apply_update(&self.config, &self.text, key, update.value()) {
            Ok((text, controller)) => {
                self.text = text;
                self.config.controller = controller.clone();
                let from = if self.owner.is_per_frame() {
                    from_frame_seq
                } else {
                    0
                };
                Decision::Accepted {
                    status: ConfigStatus::accepted(update, &self.name, from, now_ns),
                    controller: Box::new(controller),
                }
            }
            Err(reason) => Decision::Refused {
                status: ConfigStatus::refused(update, &self.name, &reason, now_ns),
                reason,
            },
        }
    }

    /// The controller file's text with every accepted edit.
    pub fn controller_text(&self) -> &str {
        &self.text
    }

    /// The configuration as tuned so far.
    pub fn config(&self) -> &Config {
        &self.config
    }
}

/// The live-tuning port of an owning process: the `config/update` subscription (watch it in
/// the event loop: `lp.watch(&tuner, None)`), the `config/status` publisher and the
/// [`Tuning`]. Its statuses are not counted in the process's `messages_published`, which
/// stays its stage's output.
pub struct Tuner {
    updates: Sub<ConfigUpdate>,
    statuses: Pub<ConfigStatus>,
    tuning: RefCell<Tuning>,
}

impl std::fmt::Debug for Tuner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tuner")
            .field("tuning", &self.tuning)
            .finish_non_exhaustive()
    }
}

impl HasWake for Tuner {
    fn wake(&self) -> &SubWake {
        self.updates.wake()
    }
}

impl Tuner {
    /// Opens the ports for `process`, owner of `owner`'s keys, which runs with `config` loaded
    /// from the controller file `controller_path` (read again here for its text; it must still
    /// load to `config.controller`).
    pub fn open(
        process: &Process,
        owner: Owner,
        config: &Config,
        controller_path: &Path,
    ) -> Result<Self> {
        let name = process.name();
        let text = std::fs::read_to_string(controller_path)
            .with_context(|| format!("{name}: reading {}", controller_path.display()))?;
        let reread = parse_controller(&Source::from_text(controller_path, text.as_str()));
        if reread.as_ref() != Ok(&config.controller) {
            bail!(
                "{name}: {} changed while {name} started: restart it",
                controller_path.display()
            );
        }
        Ok(Self {
            updates: process.subscriber()?,
            statuses: Pub::open(process.node(), process.stats().clone(), false)?,
            tuning: RefCell::new(Tuning::new(name, owner, config.clone(), text)),
        })
    }

    /// Handles every update that arrived: answers those of this process's keys (logged), and
    /// returns the configuration to apply before the next step when any was accepted (the
    /// last one, which holds them all). `from_frame_seq`: the first frame not processed yet.
    pub fn poll(&self, from_frame_seq: u64, now_ns: u64) -> Result<Option<ControllerConfig>> {
        let mut updates = Vec::new();
        self.updates.drain(|u| updates.push(*u));
        let mut tuning = self.tuning.borrow_mut();
        let mut applied = None;
        for update in &updates {
            match tuning.decide(update, from_frame_seq, now_ns) {
                Decision::NotMine => {}
                Decision::Accepted { status, controller } => {
                    tracing::info!(
                        "{}: tuned {} = {} ({})",
                        tuning.name,
                        update.key(),
                        update.value(),
                        applies_from(&status, tuning.owner)
                    );
                    self.statuses.publish(&status)?;
                    applied = Some(*controller);
                }
                Decision::Refused { status, reason } => {
                    tracing::warn!(
                        "{}: refused {} = {}: {reason}",
                        tuning.name,
                        update.key(),
                        update.value()
                    );
                    self.statuses.publish(&status)?;
                }
            }
        }
        Ok(applied)
    }

    /// A copy of the decision state (the text and configuration as tuned so far).
    pub fn tuning(&self) -> Tuning {
        self.tuning.borrow().clone()
    }
}

/// "from frame N" / "from the next command": when an accepted change takes effect.
pub fn applies_from(status: &ConfigStatus, owner: Owner) -> String {
    if owner.is_per_frame() {
        format!("from frame {}", status.applied_from_frame_seq)
    } else {
        "from the next command".to_string()
    }
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use momac_types::config::ConfigPaths;

    use super::*;

    fn shipped() -> (Config, String) {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let paths = ConfigPaths::in_dir(dir);
        let config = Config::load(&paths).unwrap();
        (config, std::fs::read_to_string(&paths.controller).unwrap())
    }

    fn update(id: u32, key: &str, value: &str) -> ConfigUpdate {
        ConfigUpdate::new(id, key, value, 1).unwrap()
    }

    #[test]
    fn an_owner_answers_its_keys_only_and_edits_accumulate() {
        let (config, text) = shipped();
        let mut segment = Tuning::new("segment", Owner::Segment, config.clone(), text.clone());
        assert_eq!(
            segment.decide(&update(1, "prediction.method", "\"kalman\""), 10, 5),
            Decision::NotMine
        );
        assert_eq!(
            segment.decide(&update(2, "segment.tracking_gate_px", "9"), 10, 5),
            Decision::NotMine,
            "no process owns a key that is not tunable"
        );
        let Decision::Accepted { status, controller } =
            segment.decide(&update(3, "segment.threshold", "180"), 10, 5)
        else {
            panic!("refused");
        };
        assert!(status.is_accepted());
        assert_eq!(
            (
                status.applied_from_frame_seq,
                status.request_id,
                status.stamp_ns
            ),
            (10, 3, 5)
        );
        assert_eq!(
            (status.owner.as_str(), status.key(), status.value()),
            ("segment", "segment.threshold", "180")
        );
        assert_eq!(controller.segment.threshold(), 180);
        // The next update is checked against the edited file: both edits are in it.
        let Decision::Accepted { controller, .. } =
            segment.decide(&update(4, "segment.min_area_px", "6"), 12, 6)
        else {
            panic!("refused");
        };
        assert_eq!(
            (
                controller.segment.threshold(),
                controller.segment.min_area_px()
            ),
            (180, 6)
        );
        assert_eq!(segment.config().controller, *controller);
        assert!(segment.controller_text().contains("threshold = 180"));
    }

    #[test]
    fn a_refusal_keeps_the_text_and_says_why() {
        let (config, text) = shipped();
        let mut segment = Tuning::new("segment", Owner::Segment, config.clone(), text.clone());
        let Decision::Refused { status, reason } =
            segment.decide(&update(7, "segment.threshold", "300"), 10, 5)
        else {
            panic!("accepted");
        };
        assert!(!status.is_accepted() && status.applied_from_frame_seq == 0);
        assert!(
            reason.starts_with("`segment.threshold`: must be 0..=254"),
            "{reason}"
        );
        assert!(reason.starts_with(status.reason()) && !status.reason().is_empty());
        assert_eq!(segment.controller_text(), text);
        assert_eq!(segment.config(), &config);
    }

    #[test]
    fn control_applies_from_its_next_command() {
        let (config, text) = shipped();
        let mut control = Tuning::new("control", Owner::Control, config, text);
        let Decision::Accepted { status, controller } =
            control.decide(&update(1, "platform.max_speed_mm_s", "150.0"), 99, 5)
        else {
            panic!("refused");
        };
        assert_eq!(status.applied_from_frame_seq, 0, "not per frame");
        assert_eq!(
            applies_from(&status, Owner::Control),
            "from the next command"
        );
        assert_eq!(controller.platform.max_speed_mm_s(), 150.0);
    }
}
