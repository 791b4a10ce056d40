//! `momac topic list | echo | hz`: the channels of a running pipeline, as `ros2 topic` shows
//! a ROS graph's. Each joins the run's iceoryx2 domain as an ordinary subscriber with the
//! channel's own QoS — overflow is safe, so a slow terminal loses its own samples (and says
//! how many) and never holds a publisher back. `list` reads the domain's service files first
//! and subscribes only to channels that exist, so it creates nothing in a run.

mod channels;
mod rate;

use std::collections::HashMap;
use std::io::Write;
use std::time::Duration;

use anyhow::{Context, anyhow};
use momac_harness::{
    Failure, Process, ServiceInfo, ServicePattern, Wake, iox_config, list_services, monotonic_ns,
};
use momac_recording_schema::missed::MissedCounter;
use momac_types::msg;

use crate::operator::positive_seconds;
use channels::{Known, Probe, Shown};
use rate::{Periods, RateSummary};

/// Arguments of `momac topic`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    #[command(subcommand)]
    command: TopicCommand,
}

#[derive(Debug, clap::Subcommand)]
enum TopicCommand {
    /// Every channel of the run: type, publishers, subscribers, rate.
    List(ListArgs),
    /// Print each message of one channel, as the recording's JSON.
    Echo(EchoArgs),
    /// A channel's rate and the jitter of its period, once a second.
    Hz(HzArgs),
}

#[derive(Debug, clap::Args)]
struct ListArgs {
    #[command(flatten)]
    domain: crate::domain::Domain,
    /// How long to listen to measure each channel's rate, s.
    #[arg(long = "window-s", default_value = "1", value_name = "S", value_parser = positive_seconds)]
    window: Duration,
    /// One JSON array instead of the table.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Args)]
struct EchoArgs {
    #[command(flatten)]
    domain: crate::domain::Domain,
    /// The channel: its topic (`/control/command`), or its service (`control/command`).
    name: String,
    /// One compact JSON object per line (JSON Lines), without the `---` headers.
    #[arg(long)]
    json: bool,
    /// Stop after this many messages.
    #[arg(long, value_name = "N")]
    count: Option<u64>,
}

#[derive(Debug, clap::Args)]
struct HzArgs {
    #[command(flatten)]
    domain: crate::domain::Domain,
    /// The channel: its topic (`/control/command`), or its service (`control/command`).
    name: String,
    /// Periods the figures are taken over (a rolling window).
    #[arg(long, default_value = "100", value_name = "N", value_parser = clap::value_parser!(u64).range(1..=100_000))]
    window: u64,
    /// Time messages by their arrival here instead of their publisher's own stamp (the
    /// capture instant of a frame, the moment a stage published).
    #[arg(long)]
    arrival: bool,
    /// Stop after this many reports.
    #[arg(long, value_name = "N")]
    reports: Option<u64>,
}

pub(crate) fn run(args: &Args) -> Result<(), Failure> {
    match &args.command {
        TopicCommand::List(a) => list(a),
        TopicCommand::Echo(a) => echo(a),
        TopicCommand::Hz(a) => hz(a),
    }
}

fn start(domain: &crate::domain::Domain, name: &str) -> Result<Process, Failure> {
    let mut opts = domain.process_options(name);
    opts.session = None; // a tool's latency is no part of the run's
    Process::start(opts).map_err(Failure::Runtime)
}

fn resolve(name: &str) -> Result<&'static Known, Failure> {
    channels::resolve(name).ok_or_else(|| Failure::Usage(anyhow!(channels::unknown(name))))
}

/// The instant a message counts at: its own stamp, or its arrival when asked (or when it
/// has no stamp).
fn instant_ns(m: &dyn Shown, arrival: bool) -> u64 {
    match m.stamp_ns() {
        0 => monotonic_ns(),
        _ if arrival => monotonic_ns(),
        t => t,
    }
}

/// One row of `momac topic list`.
#[derive(Debug, serde::Serialize)]
struct Row {
    service: String,
    pattern: &'static str,
    #[serde(rename = "type")]
    type_name: String,
    topics: Vec<&'static str>,
    publishers: Option<usize>,
    subscribers: Option<usize>,
    rate_hz: Option<f64>,
    messages: u64,
    note: Option<String>,
}

fn type_of(info: &ServiceInfo) -> String {
    match info.user_header_type.as_str() {
        "" | "()" => info.payload_type.clone(),
        header => format!("{header} + {}", info.payload_type),
    }
}

fn list(args: &ListArgs) -> Result<(), Failure> {
    let prefix = &args.domain.iox_prefix;
    let config = iox_config(prefix, args.domain.iox_root.as_deref()).map_err(Failure::Usage)?;
    // Read before this tool's own node exists: what is listed is the run's, not ours.
    let services = list_services(&config).map_err(Failure::Runtime)?;
    if !services
        .iter()
        .any(|s| s.pattern == ServicePattern::PublishSubscribe)
    {
        return Err(Failure::Runtime(anyhow!(
            "no channels in iceoryx2 prefix {prefix:?}{}: is a run going, and is this its launch file's iox_prefix (--iox-prefix) and root (--iox-root)?",
            args.domain
                .iox_root
                .as_ref()
                .map(|r| format!(" (root {})", r.display()))
                .unwrap_or_default()
        )));
    }
    let process = start(&args.domain, "momac-topic")?;
    let mut rows = Vec::new();
    let mut probes: Vec<(usize, Box<dyn Probe>)> = Vec::new();
    for info in &services {
        let known = channels::of_service(&info.name);
        if info.pattern == ServicePattern::Event && known.is_some() {
            continue; // a channel's wake-ups: part of its row
        }
        let mut row = Row {
            service: info.name.clone(),
            pattern: info.pattern.as_str(),
            type_name: type_of(info),
            topics: known.map(|k| k.topics.to_vec()).unwrap_or_default(),
            publishers: None,
            subscribers: None,
            rate_hz: None,
            messages: 0,
            note: None,
        };
        match known {
            Some(k) if info.pattern == ServicePattern::PublishSubscribe => {
                match k.subscribe(&process) {
                    Ok(p) => probes.push((rows.len(), p)),
                    Err(e) => row.note = Some(format!("not read: {e:#}")),
                }
            }
            _ => row.note = Some("not a momac channel: type unknown here".to_string()),
        }
        rows.push(row);
    }
    let start_ns = monotonic_ns();
    let mut counts = vec![0u64; probes.len()];
    {
        let mut lp = process.event_loop();
        let tokens: Vec<_> = probes.iter().map(|(_, p)| p.watch(&mut lp)).collect();
        let end = lp.after(args.window);
        lp.run(|lp, wake| {
            match wake {
                Wake::Timer(t) if t == end => lp.stop(),
                Wake::Message(t) => {
                    if let Some(k) = tokens.iter().position(|x| *x == t) {
                        probes[k].1.drain(&mut |m| {
                            let at = instant_ns(m, false);
                            // A history sample from before we joined is a value, not a rate.
                            if at >= start_ns {
                                counts[k] += 1;
                            }
                        });
                    }
                }
                _ => {}
            }
            Ok(())
        })
        .map_err(Failure::Runtime)?;
    }
    let window_s = args.window.as_secs_f64();
    for ((row, probe), &n) in probes.iter().zip(&counts) {
        let r = &mut rows[*row];
        let own_publisher = usize::from(
            [
                msg::stats::HEARTBEAT_CHANNEL.service,
                msg::stats::STATS_CHANNEL.service,
            ]
            .contains(&probe.channel().channel.service),
        );
        // Not counting this tool: its probe, and its own heartbeat and stats publishers.
        r.publishers = Some(probe.publishers().saturating_sub(own_publisher));
        r.subscribers = Some(probe.subscribers().saturating_sub(1));
        r.messages = n;
        // Messages over the window: with several publishers (every process's heartbeat) the
        // periods interleave, and a count is the only rate that means anything.
        r.rate_hz = Some(n as f64 / window_s);
    }
    drop(probes);
    process.shutdown();
    let mut out = std::io::stdout().lock();
    let written = if args.json {
        serde_json::to_writer_pretty(&mut out, &rows)
            .map_err(anyhow::Error::from)
            .and_then(|()| writeln!(out).map_err(Into::into))
    } else {
        write_table(&mut out, prefix, window_s, &rows)
    };
    quiet_on_broken_pipe(written)
}

/// A closed pipe (`| head`) ends the output as it ends any Unix tool's: no error.
fn quiet_on_broken_pipe(r: anyhow::Result<()>) -> Result<(), Failure> {
    match r {
        Err(e)
            if e.downcast_ref::<std::io::Error>()
                .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe) =>
        {
            Ok(())
        }
        r => r.map_err(Failure::Runtime),
    }
}

fn write_table(
    out: &mut impl Write,
    prefix: &str,
    window_s: f64,
    rows: &[Row],
) -> anyhow::Result<()> {
    let width =
        |f: &dyn Fn(&Row) -> usize, min: usize| rows.iter().map(f).max().unwrap_or(0).max(min);
    let w_service = width(&|r| r.service.len(), 7);
    let w_type = width(&|r| r.type_name.len(), 4);
    writeln!(
        out,
        "iceoryx2 prefix {prefix:?}, rates over {window_s} s (publishers and subscribers not counting this tool)"
    )?;
    writeln!(
        out,
        "{:<w_service$}  {:<w_type$}  {:>4}  {:>4}  {:>9}  TOPICS",
        "SERVICE", "TYPE", "PUB", "SUB", "RATE"
    )?;
    let count = |c: Option<usize>| c.map_or("?".to_string(), |c| c.to_string());
    for r in rows {
        let rate = match r.rate_hz {
            Some(hz) => format!("{hz:.1} Hz"),
            None => "?".to_string(),
        };
        let topics = if r.topics.is_empty() {
            "-".to_string()
        } else {
            r.topics.join(" ")
        };
        let kind = if r.pattern == ServicePattern::PublishSubscribe.as_str() {
            r.type_name.clone()
        } else {
            format!("({})", r.pattern)
        };
        writeln!(
            out,
            "{:<w_service$}  {:<w_type$}  {:>4}  {:>4}  {:>9}  {topics}{}",
            r.service,
            kind,
            count(r.publishers),
            count(r.subscribers),
            rate,
            r.note
                .as_ref()
                .map(|n| format!("  [{n}]"))
                .unwrap_or_default()
        )?;
    }
    Ok(())
}

/// The pretty form of one JSON message (its mirror's bytes are compact).
fn pretty(json: &[u8]) -> anyhow::Result<String> {
    let v: serde_json::Value = serde_json::from_slice(json).context("the mirror's JSON")?;
    Ok(serde_json::to_string_pretty(&v)?)
}

fn echo(args: &EchoArgs) -> Result<(), Failure> {
    let known = resolve(&args.name)?;
    let json_mirror = !known.topics.is_empty();
    if args.json && !json_mirror {
        return Err(Failure::Usage(anyhow!(
            "{} is not recorded, so it has no JSON mirror: leave out --json for its fields",
            known.channel.service
        )));
    }
    let process = start(&args.domain, "momac-topic")?;
    let probe = known.subscribe(&process).map_err(Failure::Runtime)?;
    if probe.publishers() == 0 {
        eprintln!(
            "waiting for a publisher on {} (iceoryx2 prefix {:?}) …",
            known.channel.service, args.domain.iox_prefix
        );
    }
    let name = known
        .topics
        .first()
        .copied()
        .unwrap_or(known.channel.service);
    let mut missed = MissedCounter::new();
    let mut shown = 0u64;
    let mut failed = None;
    let exit = {
        let mut lp = process.event_loop();
        let token = probe.watch(&mut lp);
        let mut out = std::io::stdout().lock();
        lp.run(|lp, wake| {
            if wake != Wake::Message(token) {
                return Ok(());
            }
            probe.drain(&mut |m| {
                if failed.is_some() || args.count.is_some_and(|n| shown >= n) {
                    return;
                }
                missed.observe(name, m.trace());
                let text = match (m.json(), args.json) {
                    (Some(j), true) => String::from_utf8_lossy(&j).into_owned(),
                    (Some(j), false) => match pretty(&j) {
                        Ok(p) => format!(
                            "--- {name} #{} from pid {}\n{p}",
                            m.trace().publish_seq,
                            m.trace().publisher_pid
                        ),
                        Err(e) => {
                            failed = Some(e);
                            return;
                        }
                    },
                    (None, _) => format!(
                        "--- {name} #{} from pid {}\n{}",
                        m.trace().publish_seq,
                        m.trace().publisher_pid,
                        m.debug()
                    ),
                };
                if let Err(e) = writeln!(out, "{text}").and_then(|()| out.flush()) {
                    failed = Some(e.into());
                    return;
                }
                shown += 1;
            });
            if failed.is_some() || args.count.is_some_and(|n| shown >= n) {
                lp.stop();
            }
            Ok(())
        })
    };
    drop(probe);
    process.shutdown();
    exit.map_err(Failure::Runtime)?;
    if let Some(e) = failed {
        return quiet_on_broken_pipe(Err(e));
    }
    report_missed(name, &missed);
    Ok(())
}

/// What this subscription lost to overflow (gaps in its publishers' own sequences), on
/// stderr: a slow terminal is told, the pipeline never notices.
fn report_missed(name: &str, missed: &MissedCounter) {
    let n = missed.missed(name);
    if n > 0 {
        eprintln!(
            "{name}: this subscription missed {n} message(s) (it fell behind; the pipeline did not)"
        );
    }
}

/// One line of `momac topic hz`.
fn hz_line(name: &str, s: Option<RateSummary>, new: u64, lost: u64) -> String {
    match s {
        _ if new == 0 => format!("{name}: no new messages"),
        None => format!("{name}: 1 message, no period yet"),
        Some(s) => format!(
            "{name}: {:.2} Hz  period {:.2} ms  min {:.2}  max {:.2}  jitter (std dev) {:.2} ms  over {} periods{}",
            s.rate_hz,
            s.mean_ms,
            s.min_ms,
            s.max_ms,
            s.std_dev_ms,
            s.periods,
            if lost > 0 {
                format!("  ({lost} missed by this subscription)")
            } else {
                String::new()
            }
        ),
    }
}

fn hz(args: &HzArgs) -> Result<(), Failure> {
    let known = resolve(&args.name)?;
    let process = start(&args.domain, "momac-topic")?;
    let probe = known.subscribe(&process).map_err(Failure::Runtime)?;
    let name = known
        .topics
        .first()
        .copied()
        .unwrap_or(known.channel.service);
    if probe.publishers() == 0 {
        eprintln!(
            "waiting for a publisher on {} (iceoryx2 prefix {:?}) …",
            known.channel.service, args.domain.iox_prefix
        );
    }
    let window = usize::try_from(args.window).unwrap_or(usize::MAX);
    let mut periods = Periods::new(window.saturating_add(1));
    let mut missed = MissedCounter::new();
    let mut by_publisher: HashMap<u32, u64> = HashMap::new();
    let mut reports = 0u64;
    let mut last_total = 0u64;
    let start_ns = monotonic_ns();
    let exit = {
        let mut lp = process.event_loop();
        let token = probe.watch(&mut lp);
        let tick = lp.every(Duration::from_secs(1));
        lp.run(|lp, wake| {
            match wake {
                Wake::Message(t) if t == token => probe.drain(&mut |m| {
                    let at = instant_ns(m, args.arrival);
                    if at >= start_ns || args.arrival {
                        missed.observe(name, m.trace());
                        *by_publisher.entry(m.trace().publisher_pid).or_default() += 1;
                        periods.push(at);
                    }
                }),
                Wake::Timer(t) if t == tick => {
                    let new = periods.total() - last_total;
                    last_total = periods.total();
                    let mut line = hz_line(name, periods.summary(), new, missed.missed(name));
                    if by_publisher.len() > 1 {
                        line.push_str(&format!(
                            "  [{} publishers: the periods interleave]",
                            by_publisher.len()
                        ));
                    }
                    reports += 1;
                    let mut out = std::io::stdout().lock();
                    // A closed pipe ends hz, as it ends echo.
                    let closed = writeln!(out, "{line}").and_then(|()| out.flush()).is_err();
                    if closed || args.reports.is_some_and(|n| reports >= n) {
                        lp.stop();
                    }
                }
                _ => {}
            }
            Ok(())
        })
    };
    drop(probe);
    process.shutdown();
    exit.map(|_| ()).map_err(Failure::Runtime)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_hz_line_gives_rate_period_and_jitter() {
        let s = RateSummary {
            rate_hz: 29.97,
            mean_ms: 33.37,
            min_ms: 31.0,
            max_ms: 36.5,
            std_dev_ms: 0.8,
            periods: 100,
        };
        let line = hz_line("/control/command", Some(s), 30, 0);
        assert!(line.starts_with("/control/command: 29.97 Hz"), "{line}");
        assert!(line.contains("jitter (std dev) 0.80 ms") && line.contains("over 100 periods"));
        assert!(hz_line("/x", Some(s), 3, 2).contains("2 missed by this subscription"));
        assert_eq!(hz_line("/x", Some(s), 0, 0), "/x: no new messages");
        assert!(hz_line("/x", None, 1, 0).contains("no period yet"));
    }

    #[test]
    fn the_table_names_every_column_and_unknown_counts() {
        let rows = vec![
            Row {
                service: "momac/control/command".into(),
                pattern: ServicePattern::PublishSubscribe.as_str(),
                type_name: "momac::ActuatorCommand".into(),
                topics: vec!["/control/command"],
                publishers: Some(1),
                subscribers: Some(3),
                rate_hz: Some(16.666),
                messages: 17,
                note: None,
            },
            Row {
                service: "theirs/thing".into(),
                pattern: ServicePattern::Event.as_str(),
                type_name: String::new(),
                topics: vec![],
                publishers: None,
                subscribers: None,
                rate_hz: None,
                messages: 0,
                note: Some("not a momac channel: type unknown here".into()),
            },
        ];
        let mut out = Vec::new();
        write_table(&mut out, "run_", 1.0, &rows).unwrap();
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert!(
            lines[1].starts_with("SERVICE") && lines[1].contains("RATE"),
            "{text}"
        );
        assert!(lines[2].contains("momac::ActuatorCommand") && lines[2].contains("16.7 Hz"));
        assert!(lines[2].trim_end().ends_with("/control/command"), "{text}");
        assert!(lines[3].contains("(event)") && lines[3].contains("[not a momac channel"));
    }
}
