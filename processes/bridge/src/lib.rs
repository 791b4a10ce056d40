//! # momac-bridge
//!
//! The only code that touches the robot: the PC end of the serial protocol
//! (`docs/protocol.md`). The `bridge` process (`processes/bridge/bin`) wires it to shared
//! memory; this library has no IPC and is tested without it.
//!
//! - [`link`]: the protocol state machine, sans I/O — handshake, sequence numbers, acks and
//!   their round trip, the laws sent after each handshake, the command watchdog;
//! - [`convert`]: rim mm/s ↔ back-EMF counts, gains ↔ firmware integers, telemetry;
//! - [`port`]: the serial device (open raw at the configured baud, non-blocking reads, writes
//!   that return when the driver has the bytes);
//! - [`connection`]: the port's life around the link, sans I/O — opening, losing and
//!   reopening it with backoff, pausing its read watch while a frame crosses the line, the
//!   link's timers, the command latency;
//! - [`hold`]: the operator's Stop and Resume — their order, and the session file that makes
//!   a hold outlive a restarted bridge;
//! - [`backoff`]: reopening a lost port without a busy loop;
//! - [`end_to_end`]: a command on the wire counted per command and, the first of its frame,
//!   per frame.
//!
//! ```
//! use std::time::Duration;
//! use momac_bridge::link::{Link, LinkConfig, LinkState};
//! use momac_types::config::{ControllerConfig, RobotConfig};
//!
//! let config = LinkConfig {
//!     command_timeout: Duration::from_millis(60),
//!     handshake_timeout: Duration::from_millis(250),
//! };
//! let mut link = Link::new(config, &RobotConfig::default(), &ControllerConfig::default());
//! link.port_opened(1_000);
//! assert!(matches!(link.state(), LinkState::Handshaking { .. }));
//! let hello = link.next_frame().unwrap(); // the first frame on a fresh port is Hello
//! assert_eq!(*hello.bytes().last().unwrap(), 0x00); // COBS frame delimiter
//! ```
#![warn(missing_docs)]

pub mod backoff;
pub mod connection;
pub mod convert;
pub mod end_to_end;
pub mod hold;
pub mod link;
pub mod port;
