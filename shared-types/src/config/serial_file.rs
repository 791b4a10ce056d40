//! `serial.toml`: the serial line between the PC and the robot's main controller, read by both
//! ends of it — `bridge` opens the port, `sim` creates a pseudo-terminal there — so the two
//! can never disagree on the path or the baud rate.

use std::path::PathBuf;
use std::time::Duration;

use serde::Deserialize;

use super::controller_file::millis;
use super::source::{Checker, ConfigError, Source};

/// `serial.toml`: the serial line and how `bridge` keeps it up.
#[derive(Debug, Clone, PartialEq)]
pub struct SerialConfig {
    /// The serial device `bridge` opens (`/dev/ttyUSB0` on the robot). In simulation `sim`
    /// creates a pseudo-terminal and a symlink to it at this path.
    pub port: PathBuf,
    /// Line rate, bits per second, 8N1 (the thesis's main controller: 38400).
    pub baud: u32,
    /// First delay before reopening a lost port; doubles per failed attempt.
    pub reconnect_min: Duration,
    /// The longest delay between two reopening attempts.
    pub reconnect_max: Duration,
    /// How long `bridge` waits for the robot's answer to Hello before asking again.
    pub handshake_timeout: Duration,
}

/// Baud rates a UART (and `serialport`) commonly supports.
pub const STANDARD_BAUDS: [u32; 10] = [
    1200, 2400, 4800, 9600, 19_200, 38_400, 57_600, 115_200, 230_400, 460_800,
];

impl Default for SerialConfig {
    fn default() -> Self {
        Self {
            port: PathBuf::from("/tmp/momac/robot.tty"),
            baud: 38_400,
            reconnect_min: Duration::from_millis(100),
            reconnect_max: Duration::from_secs(2),
            handshake_timeout: Duration::from_millis(250),
        }
    }
}

impl SerialConfig {
    /// Seconds one byte takes on the line: 10 bits (start, 8 data, stop) at `baud`.
    pub fn byte_time(&self) -> Duration {
        Duration::from_secs_f64(10.0 / f64::from(self.baud))
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSerial {
    port: String,
    baud: i64,
    reconnect_min_ms: f64,
    reconnect_max_ms: f64,
    handshake_timeout_ms: f64,
}

/// Parses and validates `serial.toml`.
pub fn parse_serial(source: &Source) -> Result<SerialConfig, ConfigError> {
    let raw: RawSerial = source.parse()?;
    let mut c = Checker::default();
    c.require(!raw.port.trim().is_empty(), "port", || {
        "must name the serial device (e.g. /dev/ttyUSB0)".into()
    });
    c.require(
        STANDARD_BAUDS.iter().any(|&b| i64::from(b) == raw.baud),
        "baud",
        || format!("must be one of {STANDARD_BAUDS:?} (got {})", raw.baud),
    );
    let reconnect_min = millis(
        &mut c,
        "reconnect_min_ms",
        raw.reconnect_min_ms,
        1.0,
        60_000.0,
    );
    let reconnect_max = millis(
        &mut c,
        "reconnect_max_ms",
        raw.reconnect_max_ms,
        1.0,
        600_000.0,
    );
    c.require(
        raw.reconnect_max_ms >= raw.reconnect_min_ms,
        "reconnect_max_ms",
        || {
            format!(
                "must be at least reconnect_min_ms = {} (got {})",
                raw.reconnect_min_ms, raw.reconnect_max_ms
            )
        },
    );
    let handshake_timeout = millis(
        &mut c,
        "handshake_timeout_ms",
        raw.handshake_timeout_ms,
        10.0,
        60_000.0,
    );
    c.finish(source, || SerialConfig {
        port: PathBuf::from(raw.port),
        baud: raw.baud as u32,
        reconnect_min,
        reconnect_max,
        handshake_timeout,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn shipped_file_is_the_default() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/serial.toml");
        let cfg = parse_serial(&Source::read(path).unwrap()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(cfg, SerialConfig::default());
        // SPEC §9: 38400 8N1 is 3840 bytes/s.
        assert!((cfg.byte_time().as_secs_f64() - 1.0 / 3840.0).abs() < 1e-9);
    }

    #[test]
    fn bad_values_name_key_and_line() {
        let text = "port = \"\"\nbaud = 38000\nreconnect_min_ms = 500\nreconnect_max_ms = 100\nhandshake_timeout_ms = 250\n";
        let err = parse_serial(&Source::from_text("serial.toml", text)).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("serial.toml:1: `port`"), "{msg}");
        assert!(
            msg.contains("serial.toml:2: `baud`: must be one of"),
            "{msg}"
        );
        assert!(msg.contains("serial.toml:4: `reconnect_max_ms`"), "{msg}");
    }
}
