//! The serial port itself (`serialport`, default features off): open it raw at the configured
//! baud, read what is there without blocking, write a frame and wait until the driver has taken
//! them. Any failure of the device is reported as [`PortError`] so the caller can drop
//! the port and reopen it with backoff — a USB unplug, a robot reset or a restarted `sim` is
//! not a crash.

use std::io::{ErrorKind, Write};
use std::os::fd::{AsRawFd, RawFd};
use std::path::{Path, PathBuf};
use std::time::Duration;

use serialport::{SerialPort, TTYPort};

/// Why the port cannot be used (the caller drops it and retries later).
#[derive(Debug, thiserror::Error)]
pub enum PortError {
    /// Opening failed (no such device yet, permissions, busy).
    #[error("cannot open {path} at {baud} baud: {source}")]
    Open {
        /// The device.
        path: PathBuf,
        /// The rate asked for.
        baud: u32,
        /// What the OS said.
        #[source]
        source: serialport::Error,
    },
    /// The device went away or failed while in use.
    #[error("{path}: {source}")]
    Io {
        /// The device.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// The other end hung up (a pty's master closed: `sim` exited).
    #[error("{path}: hung up")]
    HungUp {
        /// The device.
        path: PathBuf,
    },
}

/// An open serial port.
pub struct Port {
    tty: TTYPort,
    path: PathBuf,
}

/// How long a write may wait for the driver to take the bytes before the port counts as gone:
/// a frame is < 100 bytes (< 30 ms at 38400 baud), so a second means the device is stuck.
const WRITE_TIMEOUT: Duration = Duration::from_secs(1);

impl Port {
    /// Opens `path` at `baud`, 8N1, no flow control, raw, exclusive.
    pub fn open(path: &Path, baud: u32) -> Result<Self, PortError> {
        let tty = serialport::new(path.to_string_lossy(), baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .timeout(WRITE_TIMEOUT)
            .open_native()
            .map_err(|source| PortError::Open {
                path: path.to_owned(),
                baud,
                source,
            })?;
        Ok(Self {
            tty,
            path: path.to_owned(),
        })
    }

    /// The file descriptor to wait on for readability.
    pub fn raw_fd(&self) -> RawFd {
        self.tty.as_raw_fd()
    }

    /// The device path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Reads what is available now into `buf` (0 if nothing). Never blocks: call it when the
    /// descriptor is readable. Fewer bytes than `buf` holds means the driver's queue was
    /// drained: no need to call again before the next readable wake.
    pub fn read_available(&mut self, buf: &mut [u8]) -> Result<usize, PortError> {
        let available = self.tty.bytes_to_read().map_err(|e| self.io(e.into()))? as usize;
        if available == 0 {
            // Readable with nothing to read: the other end hung up (POLLHUP on a pty, a vanished
            // USB adapter) — or a spurious wake; a zero-byte read tells which.
            return match self.poll_hangup() {
                true => Err(PortError::HungUp {
                    path: self.path.clone(),
                }),
                false => Ok(0),
            };
        }
        let n = available.min(buf.len());
        // Straight read(2): the bytes are there (FIONREAD said so), so it returns at once;
        // `serialport`'s `Read` would first poll(2) for them with its timeout — a syscall per
        // wake for nothing, on a path that runs hundreds of times a second.
        // SAFETY: `buf[..n]` is valid writable memory of `n` bytes for the duration of the
        // call, and the descriptor is the open tty this `Port` owns.
        let got = unsafe { libc::read(self.raw_fd(), buf.as_mut_ptr().cast(), n) };
        match got {
            0 => Err(PortError::HungUp {
                path: self.path.clone(),
            }),
            n if n > 0 => Ok(n as usize),
            _ => {
                let e = std::io::Error::last_os_error();
                match e.kind() {
                    ErrorKind::Interrupted | ErrorKind::WouldBlock => Ok(0),
                    _ => Err(self.io(e)),
                }
            }
        }
    }

    /// Writes the whole frame: returns when the driver has taken its last byte. The caller
    /// stamps the time after this returns — "the command's last byte handed to the port".
    ///
    /// Deliberately no `tcdrain` (`flush`): waiting for the UART to shift the bytes out would
    /// block the bridge for the whole wire time (5.7 ms per command at 38400 baud), and on a
    /// pseudo-terminal it waits for the other end to read, which can be for ever. The wire
    /// time shows in the ack round trip instead.
    pub fn write_frame(&mut self, bytes: &[u8]) -> Result<(), PortError> {
        self.tty.write_all(bytes).map_err(|e| self.io(e))
    }

    fn io(&self, source: std::io::Error) -> PortError {
        PortError::Io {
            path: self.path.clone(),
            source,
        }
    }

    /// Whether the descriptor reports a hang-up right now (non-blocking poll).
    fn poll_hangup(&self) -> bool {
        let mut pfd = libc::pollfd {
            fd: self.raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: `pfd` is a valid, initialised pollfd array of length 1 on our stack; a zero
        // timeout makes the call non-blocking.
        let n = unsafe { libc::poll(&mut pfd, 1, 0) };
        n > 0 && pfd.revents & (libc::POLLHUP | libc::POLLERR | libc::POLLNVAL) != 0
    }
}
