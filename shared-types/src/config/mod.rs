//! Configuration files: `robot.toml`, `rig.toml`, `controller.toml`, `timing.toml`.
//!
//! Two stages, as ripgrep's `LowArgs → HiArgs`: serde reads a raw struct that mirrors the file
//! (unknown keys are errors), then `validate` turns it into the typed config, checking ranges and
//! fields against each other. Every error names the file, the key and its line.

mod typed;

pub use typed::*;
