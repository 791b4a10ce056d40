//! The keys of `controller.toml` that may change while the pipeline runs, and the one check
//! of such a change.
//!
//! A viewer (or `momac set`) asks for `key = value` on `config/update`; the process that owns
//! the key ([`Tunable::owner`]) edits its own copy of the controller file's text at that key
//! ([`apply_update`]), parses the edited text with the loader ([`parse_controller`] and the
//! cross-file checks of [`Config::load`]), and applies the result between two steps. So a
//! value is accepted live exactly when a file holding it would load, and it is refused with
//! the loader's own words. A restarted process starts from its file again: a change made while
//! running lasts until the process ends.
//!
//! Each owner keeps its own copy of the text and edits only its own keys; keys whose rules
//! read each other (`segment.min_area_px` and `max_area_px`, `prediction.alpha` and `beta`,
//! `platform.max_turn_mm_s` and the search rotation) therefore share an owner.
//!
//! The table is [`TUNABLE`]; the README's "Tuning while running" lists the same keys (a test
//! keeps them equal).
//!
//! ```
//! use momac_types::config::tunable::{Owner, apply_update, tunable};
//! use momac_types::config::{Config, ConfigPaths};
//!
//! # let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
//! let paths = ConfigPaths::in_dir(dir);
//! let config = Config::load(&paths)?;
//! let text = std::fs::read_to_string(&paths.controller)?;
//! assert_eq!(tunable("segment.threshold").map(|t| t.owner), Some(Owner::Segment));
//!
//! let (edited, controller) = apply_update(&config, &text, "segment.threshold", "180")?;
//! assert_eq!(controller.segment.threshold(), 180);
//! assert!(edited.contains("threshold = 180 "));
//!
//! let refused = apply_update(&config, &text, "segment.threshold", "300").unwrap_err();
//! assert!(refused.starts_with("`segment.threshold`: must be 0..=254"), "{refused}");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use toml_edit::{DocumentMut, Item, Value};

use super::controller_file::parse_controller;
use super::set::Config;
use super::source::{ConfigError, Source};
use super::typed::ControllerConfig;

/// The process that applies a key (and answers for it on `config/status`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Owner {
    /// `segment`: threshold and blob selection, from the next frame it segments.
    Segment,
    /// `triangulate`: the velocity filter, the elongation rule and the skew compensation,
    /// from the next blob pair it triangulates.
    Triangulate,
    /// `control`: the platform laws and the sequencer, from the next command.
    Control,
}

impl Owner {
    /// Every owner.
    pub const ALL: [Owner; 3] = [Owner::Segment, Owner::Triangulate, Owner::Control];

    /// The process's name (its binary's, and its default iceoryx2 node name).
    pub fn process_name(&self) -> &'static str {
        match self {
            Owner::Segment => "segment",
            Owner::Triangulate => "triangulate",
            Owner::Control => "control",
        }
    }

    /// Whether it applies a change from a frame on (`ConfigStatus::applied_from_frame_seq`
    /// names it); `control` applies it from its next command instead, and says 0.
    pub fn is_per_frame(&self) -> bool {
        matches!(self, Owner::Segment | Owner::Triangulate)
    }
}

impl std::fmt::Display for Owner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.process_name())
    }
}

/// What kind of TOML value a key takes (what a parameter panel shows, and how it writes it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A TOML integer (`180`).
    Integer,
    /// A TOML float (`2.5`; an integer literal, `150`, is taken as well).
    Float,
    /// One of these strings (`"kalman"`).
    Choice(&'static [&'static str]),
    /// `true` or `false`.
    Bool,
}

impl std::fmt::Display for Kind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Kind::Integer => f.write_str("integer"),
            Kind::Float => f.write_str("float"),
            Kind::Bool => f.write_str("bool"),
            Kind::Choice(choices) => {
                for (i, c) in choices.iter().enumerate() {
                    if i > 0 {
                        f.write_str(" | ")?;
                    }
                    write!(f, "\"{c}\"")?;
                }
                Ok(())
            }
        }
    }
}

/// One key that may change while running.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tunable {
    /// The dotted key of `controller.toml` (`segment.threshold`).
    pub key: &'static str,
    /// Who applies it.
    pub owner: Owner,
    /// Its value's kind.
    pub kind: Kind,
    /// What it does, one line.
    pub doc: &'static str,
}

impl Tunable {
    /// The TOML literal for a value as a person types it: a choice's bare word quoted
    /// (`kalman` → `"kalman"`); anything else as it is, trimmed (the owner's check judges it).
    pub fn literal(&self, typed: &str) -> String {
        let typed = typed.trim();
        let bare_word =
            !typed.is_empty() && typed.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
        match self.kind {
            Kind::Choice(_) if bare_word && !matches!(typed, "true" | "false") => {
                format!("\"{typed}\"")
            }
            _ => typed.to_string(),
        }
    }
}

const SELECTIONS: &[&str] = &["global", "largest", "tracking", "scored"];
const PREDICTORS: &[&str] = &["none", "linear", "kalman", "alpha_beta"];

/// The segmentation threshold's key (the recorder keeps what segment can see exact by it).
pub const SEGMENT_THRESHOLD_KEY: &str = "segment.threshold";

/// Every key that may change while running, by owner. A key is here only if its owner really
/// applies it between two steps; the others (the rig, the triangulation method and bounds —
/// segment's stereo check uses them too —, the tracking gate — triangulate's skew compensation
/// bounds its velocity by it —, the joint laws, which the firmware holds) need a restart.
pub const TUNABLE: &[Tunable] = &[
    Tunable {
        key: SEGMENT_THRESHOLD_KEY,
        owner: Owner::Segment,
        kind: Kind::Integer,
        doc: "pixels strictly brighter are the LED, grey level",
    },
    Tunable {
        key: "segment.min_area_px",
        owner: Owner::Segment,
        kind: Kind::Integer,
        doc: "fewer bright pixels: not seen",
    },
    Tunable {
        key: "segment.max_area_px",
        owner: Owner::Segment,
        kind: Kind::Integer,
        doc: "`scored`: larger regions are no LED",
    },
    Tunable {
        key: "segment.selection",
        owner: Owner::Segment,
        kind: Kind::Choice(SELECTIONS),
        doc: "which bright pixels are the blob (a change forgets the tracked blob)",
    },
    Tunable {
        key: "segment.elongation_ratio",
        owner: Owner::Triangulate,
        kind: Kind::Float,
        doc: "major/minor axis above this: elongated target (triangulate's flag)",
    },
    Tunable {
        key: "triangulation.skew_compensation",
        owner: Owner::Triangulate,
        kind: Kind::Bool,
        doc: "move the right blob to the left's instant with its image velocity",
    },
    Tunable {
        key: "prediction.method",
        owner: Owner::Triangulate,
        kind: Kind::Choice(PREDICTORS),
        doc: "the velocity filter (a change starts a new track)",
    },
    Tunable {
        key: "prediction.alpha",
        owner: Owner::Triangulate,
        kind: Kind::Float,
        doc: "alpha-beta filter: position gain",
    },
    Tunable {
        key: "prediction.beta",
        owner: Owner::Triangulate,
        kind: Kind::Float,
        doc: "alpha-beta filter: velocity gain",
    },
    Tunable {
        key: "platform.stop_distance_mm",
        owner: Owner::Control,
        kind: Kind::Float,
        doc: "d_r: where the platform stops from the target",
    },
    Tunable {
        key: "platform.max_speed_mm_s",
        owner: Owner::Control,
        kind: Kind::Float,
        doc: "w_max: the linear law's top speed",
    },
    Tunable {
        key: "platform.angular_width_px",
        owner: Owner::Control,
        kind: Kind::Float,
        doc: "width of the angular law, image columns",
    },
    Tunable {
        key: "platform.linear_width_mm",
        owner: Owner::Control,
        kind: Kind::Float,
        doc: "width of the linear law, distance",
    },
    Tunable {
        key: "platform.max_turn_mm_s",
        owner: Owner::Control,
        kind: Kind::Float,
        doc: "Δw_max: the angular law's top rim speed",
    },
    Tunable {
        key: "platform.track_integral_ms",
        owner: Owner::Control,
        kind: Kind::Float,
        doc: "integral time of the tracking laws (0: none)",
    },
    Tunable {
        key: "sequencer.orient_tolerance_px",
        owner: Owner::Control,
        kind: Kind::Float,
        doc: "oriented: column error below this",
    },
    Tunable {
        key: "sequencer.reach_tolerance_mm",
        owner: Owner::Control,
        kind: Kind::Float,
        doc: "reached: d_T ≤ d_r + this",
    },
    Tunable {
        key: "sequencer.grip_tolerance_mm",
        owner: Owner::Control,
        kind: Kind::Float,
        doc: "the wrist this near the target: on target",
    },
    Tunable {
        key: "sequencer.grip_dwell_ms",
        owner: Owner::Control,
        kind: Kind::Float,
        doc: "on target this long before closing",
    },
    Tunable {
        key: "sequencer.lost_timeout_ms",
        owner: Owner::Control,
        kind: Kind::Float,
        doc: "no fresh estimate this long: lost",
    },
];

/// The entry of `key` in [`TUNABLE`].
pub fn tunable(key: &str) -> Option<&'static Tunable> {
    TUNABLE.iter().find(|t| t.key == key)
}

/// The file name the reasons and the edited text's errors are checked under.
const CONTROLLER_FILE: &str = "controller.toml";

/// `controller_text` with `key` set to `value_toml` (a TOML literal: `180`, `2.5`, `"kalman"`),
/// and the controller configuration it loads to — checked as loading the file checks it:
/// [`parse_controller`] on the edited text, then the cross-file checks of [`Config::load`]
/// against `config`'s robot and rig (its controller is not used). The edit keeps the file's
/// layout and the key's comment.
///
/// # Errors
///
/// A one-line reason naming the key and the rule (the loader's words, without file and line):
/// a key that is not in [`TUNABLE`] (unknown to the file, or not tunable while running), a
/// value that is not one TOML literal, of the wrong type, or out of range.
pub fn apply_update(
    config: &Config,
    controller_text: &str,
    key: &str,
    value_toml: &str,
) -> Result<(String, ControllerConfig), String> {
    let mut doc: DocumentMut = controller_text
        .parse()
        .map_err(|e| format!("{CONTROLLER_FILE} does not parse: {e}"))?;
    let Some(Item::Value(old)) = item_mut(&mut doc, key) else {
        return Err(format!("`{key}`: no such key in {CONTROLLER_FILE}"));
    };
    if tunable(key).is_none() {
        return Err(format!(
            "`{key}`: not tunable while running (edit {CONTROLLER_FILE} and restart)"
        ));
    }
    let mut new: Value = value_toml
        .trim()
        .parse()
        .map_err(|_| format!("`{key}`: `{value_toml}` is not a TOML value (a string is quoted)"))?;
    *new.decor_mut() = old.decor().clone();
    *old = new;
    let edited = doc.to_string();
    let source = Source::from_text(CONTROLLER_FILE, edited.as_str());
    let controller = parse_controller(&source).map_err(|e| reason(&e))?;
    let checked = Config {
        controller,
        ..config.clone()
    };
    checked.cross_check(&source).map_err(|e| reason(&e))?;
    Ok((edited, checked.controller))
}

/// The TOML literal `key` holds in `controller_text` (`200`, `"scored"`), comments and
/// spacing left out; `None` when the text does not parse or has no such value.
pub fn literal_in(controller_text: &str, key: &str) -> Option<String> {
    let mut doc: DocumentMut = controller_text.parse().ok()?;
    match item_mut(&mut doc, key)? {
        Item::Value(v) => {
            let mut v = v.clone();
            v.decor_mut().clear();
            Some(v.to_string())
        }
        _ => None,
    }
}

/// The item at a dotted key of plain tables (`a.b.c`).
fn item_mut<'d>(doc: &'d mut DocumentMut, key: &str) -> Option<&'d mut Item> {
    let mut item = doc.as_item_mut();
    for part in key.split('.') {
        item = item.as_table_like_mut()?.get_mut(part)?;
    }
    Some(item)
}

/// Every problem as `` `key`: message ``, joined on one line.
fn reason(e: &ConfigError) -> String {
    e.problems
        .iter()
        .map(|p| match &p.key {
            Some(k) => format!("`{k}`: {}", p.message),
            None => p.message.clone(),
        })
        .collect::<Vec<_>>()
        .join("; ")
        .replace('\n', " ")
}

#[cfg(test)]
mod tests;
