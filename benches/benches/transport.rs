//! One-way latency of a frame from one process to another: iceoryx2 zero-copy
//! (loan a shared-memory sample, write, send, notify; the receiver reads it in place) against
//! a copy through a Unix domain socket (SOCK_STREAM) and through a pipe, at 300 KB, 1 MB and
//! 4 MB.
//!
//! Two real processes: the bench binary re-executes itself as the receiver
//! (`--transport-child …`, one child per frame size) and is the sender. The sender stamps
//! CLOCK_MONOTONIC into the payload's first 8 bytes just before it sends; the receiver takes
//! the time once it has read every byte (a sum of the payload's 8-byte words, the same work
//! for all three transports, checked against what the sender wrote), and acknowledges with the
//! latency on its stdout. The three transports take turns message by message, so every row of
//! a table is measured in the same processes over the same seconds: on a noisy shared machine
//! only medians and ratios mean anything. Every receiver blocks (listener wait, `read`) between
//! messages; the sender waits for the acknowledgement, then 2 ms, before the next, so queues
//! never fill and the receiver is asleep when a frame is sent.
//!
//! `cargo bench -p momac-benches --bench transport` (`-- --test`: a few messages, figures
//! meaningless).

use std::fs::File;
use std::io::{BufRead, BufReader, Read, Write};
use std::os::fd::AsFd;
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, ExitCode, Stdio};
use std::time::Duration;

use anyhow::{Context, Result, anyhow, bail, ensure};
use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use momac_benches::results::{self, Results, Table};
use momac_harness::{iox_config, monotonic_ns, remove_prefix_files};
use momac_types::display::us_1dp;

/// The hidden argument that makes this binary the receiver.
const CHILD_ARG: &str = "--transport-child";
/// Frame sizes, bytes (multiples of 8: the receiver sums 8-byte words).
const SIZES_BYTES: [usize; 3] = [300_000, 1_000_000, 4_000_000];
/// Pause between the acknowledgement of one message and the next send.
const GAP: Duration = Duration::from_millis(2);
/// How long the receiver waits for a frame before it gives up (the sender died).
const RECEIVE_TIMEOUT: Duration = Duration::from_secs(10);

/// The transports, in the order they take turns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Iceoryx2,
    Uds,
    Pipe,
}

const KINDS: [Kind; 3] = [Kind::Iceoryx2, Kind::Uds, Kind::Pipe];

impl Kind {
    /// Message `i` goes through this transport.
    fn of_message(i: usize) -> Kind {
        KINDS[i % KINDS.len()]
    }

    fn label(self) -> &'static str {
        match self {
            Kind::Iceoryx2 => "iceoryx2 zero-copy",
            Kind::Uds => "Unix domain socket (stream)",
            Kind::Pipe => "pipe",
        }
    }
}

/// How many messages per transport: `(warm-up, measured)`.
fn counts(test_mode: bool) -> (usize, usize) {
    if test_mode { (3, 20) } else { (30, 500) }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    let result = match args.iter().position(|a| a == CHILD_ARG) {
        Some(at) => receiver(&args[at + 1..]),
        None => sender(results::test_mode()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let who = if args.iter().any(|a| a == CHILD_ARG) {
                "transport receiver"
            } else {
                "transport"
            };
            eprintln!("{who}: {e:#}");
            ExitCode::FAILURE
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Shared by both processes.

/// The iceoryx2 services of one frame size: the samples and the wake-up event.
fn service_names(size_bytes: usize) -> Result<(ServiceName, ServiceName)> {
    let data = format!("momac/bench/transport/{size_bytes}");
    let event = format!("{data}/event");
    let name = |s: &str| {
        ServiceName::new(s).map_err(|e| anyhow!("{s:?} is not a valid service name ({e:?})"))
    };
    Ok((name(&data)?, name(&event)?))
}

fn node(config: &Config) -> Result<Node<ipc::Service>> {
    NodeBuilder::new()
        .config(config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| anyhow!("creating iceoryx2 node: {e:?}"))
}

type DataService =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [u8], ()>;
type EventService = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// Both ends open-or-create both services with the same settings.
fn services(node: &Node<ipc::Service>, size_bytes: usize) -> Result<(DataService, EventService)> {
    let (data, event) = service_names(size_bytes)?;
    let data = node
        .service_builder(&data)
        .publish_subscribe::<[u8]>()
        .history_size(0)
        .subscriber_max_buffer_size(2)
        .subscriber_max_borrowed_samples(1)
        .max_publishers(1)
        .max_subscribers(1)
        .open_or_create()
        .map_err(|e| anyhow!("{data}: opening publish-subscribe service: {e:?}"))?;
    let event = node
        .service_builder(&event)
        .event()
        .max_notifiers(1)
        .max_listeners(1)
        .open_or_create()
        .map_err(|e| anyhow!("{event}: opening event service: {e:?}"))?;
    Ok((data, event))
}

/// The receiver's read of the whole frame: the wrapping sum of its 8-byte words.
fn sum_words(payload: &[u8]) -> u64 {
    payload
        .chunks_exact(8)
        .map(|w| u64::from_ne_bytes(w.try_into().expect("chunks of 8 bytes")))
        .fold(0, u64::wrapping_add)
}

/// The byte message `i` is filled with (after its 8-byte stamp).
fn fill_byte(i: usize) -> u8 {
    (i % 251) as u8
}

/// The sum [`sum_words`] must give for message `i` of `size_bytes` stamped `stamp_ns`.
fn expected_sum(i: usize, size_bytes: usize, stamp_ns: u64) -> u64 {
    let word = u64::from_ne_bytes([fill_byte(i); 8]);
    ((size_bytes / 8 - 1) as u64)
        .wrapping_mul(word)
        .wrapping_add(stamp_ns)
}

// ---------------------------------------------------------------------------------------------
// The sender (the bench itself).

/// The iceoryx2 domain of this run: its prefix and root folder, removed when dropped.
struct Domain {
    prefix: String,
    root: PathBuf,
}

impl Domain {
    fn new() -> Domain {
        let pid = std::process::id();
        Domain {
            prefix: format!("mbtransport_{pid}_"),
            root: std::env::temp_dir().join(format!("momac-bench-transport-{pid}")),
        }
    }
}

impl Drop for Domain {
    fn drop(&mut self) {
        std::fs::remove_dir_all(&self.root).ok();
        remove_prefix_files(&self.prefix);
    }
}

/// The receiver process, killed (if still running) and reaped when dropped.
struct ChildGuard(Child);

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if matches!(self.0.try_wait(), Ok(None)) {
            self.0.kill().ok();
        }
        self.0.wait().ok();
    }
}

fn sender(test_mode: bool) -> Result<()> {
    let (warmup, measured) = counts(test_mode);
    let domain = Domain::new();
    let config = iox_config(&domain.prefix, Some(&domain.root))?;
    let mut tables = Vec::new();
    for size_bytes in SIZES_BYTES {
        let latencies = run_size(&config, &domain, size_bytes, warmup, measured)
            .with_context(|| format!("{} frames", size_label(size_bytes)))?;
        tables.push(table(size_bytes, &latencies, warmup, test_mode));
    }
    let results = Results {
        benchmark: "transport".into(),
        test_mode,
        tables,
    };
    results::write(&results).context("writing the results")?;
    drop(domain);
    Ok(())
}

/// The sender's ends of the three transports.
struct SenderPorts {
    publisher: Publisher<ipc::Service, [u8], ()>,
    notifier: Notifier<ipc::Service>,
    uds: UnixStream,
    pipe: ChildStdin,
    /// The UDS and pipe sender's frame buffer (the iceoryx2 sender writes into its loan).
    frame: Vec<u8>,
}

impl SenderPorts {
    /// Writes message `i`'s content, stamps it and sends it through `kind`.
    fn send(&mut self, kind: Kind, i: usize) -> Result<()> {
        let byte = fill_byte(i);
        match kind {
            Kind::Iceoryx2 => {
                let sample = self
                    .publisher
                    .loan_slice_uninit(self.frame.len())
                    .map_err(|e| anyhow!("iceoryx2 loan of {} B: {e:?}", self.frame.len()))?;
                let mut sample = sample.write_from_fn(|_| byte);
                sample.payload_mut()[..8].copy_from_slice(&monotonic_ns().to_ne_bytes());
                sample.send().map_err(|e| anyhow!("iceoryx2 send: {e:?}"))?;
                self.notifier
                    .notify()
                    .map_err(|e| anyhow!("iceoryx2 notify: {e:?}"))?;
            }
            Kind::Uds | Kind::Pipe => {
                self.frame.fill(byte);
                self.frame[..8].copy_from_slice(&monotonic_ns().to_ne_bytes());
                let out: &mut dyn Write = if kind == Kind::Uds {
                    &mut self.uds
                } else {
                    &mut self.pipe
                };
                out.write_all(&self.frame)
                    .with_context(|| format!("{} write", kind.label()))?;
            }
        }
        Ok(())
    }
}

/// Runs one receiver for frames of `size_bytes`: `warmup + measured` messages per transport,
/// taking turns. Returns the measured one-way latencies, ns, per transport (in [`KINDS`]
/// order).
fn run_size(
    config: &Config,
    domain: &Domain,
    size_bytes: usize,
    warmup: usize,
    measured: usize,
) -> Result<[Vec<u64>; 3]> {
    let node = node(config)?;
    let (data, event) = services(&node, size_bytes)?;
    let publisher = data
        .publisher_builder()
        .initial_max_slice_len(size_bytes)
        .max_loaned_samples(1)
        .create()
        .map_err(|e| anyhow!("creating iceoryx2 publisher: {e:?}"))?;
    let notifier = event
        .notifier_builder()
        .create()
        .map_err(|e| anyhow!("creating iceoryx2 notifier: {e:?}"))?;
    let socket_path = domain.root.join(format!("uds-{size_bytes}.sock"));
    let listener = UnixListener::bind(&socket_path)
        .with_context(|| format!("binding {}", socket_path.display()))?;
    let total = (warmup + measured) * KINDS.len();

    let exe = std::env::current_exe().context("finding the bench binary")?;
    let mut child = ChildGuard(
        Command::new(&exe)
            .arg(CHILD_ARG)
            .arg(size_bytes.to_string())
            .arg(&domain.prefix)
            .arg(&domain.root)
            .arg(&socket_path)
            .arg(total.to_string())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("starting the receiver {}", exe.display()))?,
    );
    let pipe = child.0.stdin.take().context("receiver stdin")?;
    let mut acks = BufReader::new(child.0.stdout.take().context("receiver stdout")?);
    // The receiver connects to the socket before it says ready, so accept does not block.
    let ready = read_ack(&mut acks)?;
    ensure!(ready == "ready", "receiver said {ready:?} instead of ready");
    let (uds, _) = listener
        .accept()
        .context("accepting the receiver's connection")?;
    let mut ports = SenderPorts {
        publisher,
        notifier,
        uds,
        pipe,
        frame: vec![0; size_bytes],
    };

    let mut latencies_ns: [Vec<u64>; 3] = Default::default();
    for i in 0..total {
        std::thread::sleep(GAP);
        let kind = Kind::of_message(i);
        ports.send(kind, i)?;
        let ack = read_ack(&mut acks)?;
        let latency_ns: u64 = ack
            .parse()
            .with_context(|| format!("receiver's acknowledgement {ack:?} of message {i}"))?;
        if i >= warmup * KINDS.len() {
            latencies_ns[KINDS.iter().position(|&k| k == kind).expect("a kind")].push(latency_ns);
        }
    }
    // End of input for the receiver's reads; it exits.
    drop(ports);
    let status = child.0.wait().context("waiting for the receiver")?;
    ensure!(status.success(), "receiver exited with {status}");
    for l in &mut latencies_ns {
        l.sort_unstable();
    }
    Ok(latencies_ns)
}

/// The receiver's next stdout line (EOF, i.e. the receiver died, is an error).
fn read_ack(acks: &mut BufReader<ChildStdout>) -> Result<String> {
    let mut line = String::new();
    let n = acks
        .read_line(&mut line)
        .context("reading the receiver's stdout")?;
    ensure!(n > 0, "the receiver exited early (see its error above)");
    Ok(line.trim_end().to_string())
}

fn size_label(size_bytes: usize) -> String {
    if size_bytes >= 1_000_000 {
        format!("{} MB", size_bytes / 1_000_000)
    } else {
        format!("{} KB", size_bytes / 1_000)
    }
}

fn table(size_bytes: usize, sorted_ns: &[Vec<u64>; 3], warmup: usize, test_mode: bool) -> Table {
    let reference_p50_ns = results::percentile(&sorted_ns[0], 0.5).max(1);
    let rows = KINDS
        .iter()
        .zip(sorted_ns)
        .map(|(kind, ns)| {
            let p50 = results::percentile(ns, 0.5);
            let p99 = results::percentile(ns, 0.99);
            vec![
                kind.label().to_string(),
                us_1dp(p50),
                us_1dp(p99),
                format!("{:.2}", p50 as f64 / reference_p50_ns as f64),
                results::share_of(p50 as f64, momac_types::thesis::VISION_PERIOD_NS),
            ]
        })
        .collect::<Vec<_>>();
    let mut rows = rows;
    rows.push(results::thesis_row(
        "thesis: vision period 180 ms (for scale)",
        5,
        "100 %",
    ));
    let measured = sorted_ns[0].len();
    let mut notes = vec![
        format!(
            "one-way latency between two processes, from the sender's CLOCK_MONOTONIC stamp \
             (written into the payload's first 8 bytes just before send) to the receiver having \
             read every byte of the payload (a sum of its 8-byte words, the same for all three); \
             {measured} messages per transport after {warmup} warm-up ones, taking turns \
             message by message, each sent 2 ms after the previous one was acknowledged"
        ),
        "iceoryx2: loan_slice_uninit, write, send + event notify; the receiver blocks in the \
         listener's wait and reads the sample in place in shared memory. Unix domain socket \
         (SOCK_STREAM) and pipe: write of the frame; the receiver blocks in read into its own \
         buffer (kernel default buffer sizes), then sums. Writing the frame's content is not \
         timed (the same producer work for all three)"
            .to_string(),
        "ratios: p50 / iceoryx2's p50, and p50 against the thesis's vision period (180 ms)"
            .to_string(),
    ];
    if test_mode {
        notes.push("--test run: a few messages, the figures mean nothing".to_string());
    }
    Table {
        title: format!(
            "frame transport, {}: one-way latency, µs",
            size_label(size_bytes)
        ),
        columns: [
            "transport",
            "p50 µs",
            "p99 µs",
            "ratio to iceoryx2 (p50)",
            "p50 / 180 ms",
        ]
        .map(String::from)
        .to_vec(),
        rows,
        notes,
    }
}

// ---------------------------------------------------------------------------------------------
// The receiver (the re-executed binary).

/// The receiver's ends of the three transports.
struct ReceiverPorts {
    subscriber: Subscriber<ipc::Service, [u8], ()>,
    listener: Listener<ipc::Service>,
    uds: UnixStream,
    pipe: File,
    /// Where the UDS and pipe receivers read a frame to.
    frame: Vec<u8>,
}

impl ReceiverPorts {
    /// Blocks until message `i` arrived through `kind` and is read; returns its latency, ns.
    fn receive(&mut self, kind: Kind, i: usize) -> Result<u64> {
        let size_bytes = self.frame.len();
        let (sum, stamp_ns, now_ns) = match kind {
            Kind::Iceoryx2 => {
                let sample = loop {
                    if let Some(s) = self
                        .subscriber
                        .receive()
                        .map_err(|e| anyhow!("iceoryx2 receive: {e:?}"))?
                    {
                        break s;
                    }
                    let woken = self
                        .listener
                        .timed_wait(|_| {}, RECEIVE_TIMEOUT)
                        .map_err(|e| anyhow!("iceoryx2 listener wait: {e:?}"))?;
                    ensure!(woken > 0, "no iceoryx2 frame within {RECEIVE_TIMEOUT:?}");
                };
                let payload = sample.payload();
                ensure!(
                    payload.len() == size_bytes,
                    "iceoryx2 sample of {} B, expected {size_bytes} B",
                    payload.len()
                );
                let sum = sum_words(payload);
                let now_ns = monotonic_ns();
                (sum, stamp(payload), now_ns)
            }
            Kind::Uds | Kind::Pipe => {
                let input: &mut dyn Read = if kind == Kind::Uds {
                    &mut self.uds
                } else {
                    &mut self.pipe
                };
                input
                    .read_exact(&mut self.frame)
                    .with_context(|| format!("{} read", kind.label()))?;
                let sum = sum_words(&self.frame);
                let now_ns = monotonic_ns();
                (sum, stamp(&self.frame), now_ns)
            }
        };
        ensure!(
            sum == expected_sum(i, size_bytes, stamp_ns),
            "message {i} through {}: the payload is not what was sent",
            kind.label()
        );
        Ok(now_ns.saturating_sub(stamp_ns))
    }
}

fn stamp(payload: &[u8]) -> u64 {
    u64::from_ne_bytes(payload[..8].try_into().expect("8 bytes"))
}

/// `--transport-child SIZE PREFIX ROOT SOCKET MESSAGES`: receives `MESSAGES` frames of `SIZE`
/// bytes, taking turns through the three transports, and writes a line per frame (its
/// latency, ns) to stdout.
fn receiver(args: &[String]) -> Result<()> {
    let [size, prefix, root, socket, total] = args else {
        bail!("usage: {CHILD_ARG} SIZE PREFIX ROOT SOCKET MESSAGES");
    };
    let size_bytes: usize = size.parse().with_context(|| format!("SIZE {size:?}"))?;
    ensure!(
        size_bytes >= 8 && size_bytes.is_multiple_of(8),
        "SIZE {size_bytes} is not a positive multiple of 8"
    );
    let total: usize = total
        .parse()
        .with_context(|| format!("MESSAGES {total:?}"))?;
    let config = iox_config(prefix, Some(Path::new(root)))?;
    let node = node(&config)?;
    let (data, event) = services(&node, size_bytes)?;
    let mut ports = ReceiverPorts {
        subscriber: data
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("creating iceoryx2 subscriber: {e:?}"))?,
        listener: event
            .listener_builder()
            .create()
            .map_err(|e| anyhow!("creating iceoryx2 listener: {e:?}"))?,
        uds: UnixStream::connect(socket).with_context(|| format!("connecting to {socket}"))?,
        // The raw pipe, not `Stdin`'s buffered reader.
        pipe: File::from(
            std::io::stdin()
                .as_fd()
                .try_clone_to_owned()
                .context("stdin")?,
        ),
        frame: vec![0; size_bytes],
    };
    let mut out = std::io::stdout().lock();
    writeln!(out, "ready")?;
    out.flush()?;
    for i in 0..total {
        let latency_ns = ports.receive(Kind::of_message(i), i)?;
        writeln!(out, "{latency_ns}")?;
        out.flush()?;
    }
    Ok(())
}
