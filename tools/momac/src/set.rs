//! `momac set KEY=VALUE …`: changes keys of `controller.toml` in a running pipeline.
//!
//! Each update goes out on `config/update` in the run's iceoryx2 prefix; the process that owns
//! the key (`momac_types::config::tunable`) checks it as loading the file would, applies it
//! between two steps and answers on `config/status`, which this prints:
//! `segment: segment.threshold = 180 (from frame 1234)` or `refused: <reason>`. The running
//! processes keep the change until they end; a restarted one starts from its file again, and
//! the file itself is never written. `--list` prints the keys that can be set.
//!
//! Exit 0 when every update was applied, 2 when one was refused or the command line names a
//! key that cannot be set, 1 when an owner did not answer within the timeout.

use std::time::Duration;

use anyhow::{Context, anyhow};
use momac_harness::{Failure, Process, Wake, applies_from, monotonic_ns};
use momac_types::config::tunable::{Owner, TUNABLE, Tunable, tunable};
use momac_types::msg::tuning::{KEY_BYTES, REASON_BYTES, VALUE_BYTES};
use momac_types::msg::{ConfigStatus, ConfigUpdate};

/// Arguments of `momac set`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// The changes: `segment.threshold=180`, `prediction.method=kalman` (a choice may be
    /// given without its quotes).
    #[arg(value_name = "KEY=VALUE", required_unless_present = "list")]
    updates: Vec<String>,
    /// Print the keys that can be set while running, their owner and kind, and stop.
    #[arg(long)]
    list: bool,
    #[command(flatten)]
    domain: crate::domain::Domain,
    /// How long to wait for the owners' answers, s.
    #[arg(long, default_value_t = 3.0, value_name = "S")]
    timeout_s: f64,
}

/// The updates of the command line, each with its key's entry.
fn updates(args: &Args) -> Result<Vec<(&'static Tunable, ConfigUpdate)>, Failure> {
    let base = std::process::id().wrapping_shl(8);
    let stamp_ns = monotonic_ns();
    args.updates
        .iter()
        .enumerate()
        .map(|(i, arg)| {
            let usage = |m: String| Failure::Usage(anyhow!(m));
            let (key, typed) = arg
                .split_once('=')
                .ok_or_else(|| usage(format!("`{arg}`: expected KEY=VALUE")))?;
            let key = key.trim();
            let t = tunable(key).ok_or_else(|| {
                usage(format!(
                    "`{key}` is not tunable while running (`momac set --list` lists the keys that are)"
                ))
            })?;
            let value = t.literal(typed);
            let update = ConfigUpdate::new(base.wrapping_add(i as u32), key, &value, stamp_ns)
                .ok_or_else(|| {
                    usage(format!(
                        "`{key}={value}`: a value is at most {VALUE_BYTES} bytes (a key {KEY_BYTES})"
                    ))
                })?;
            Ok((t, update))
        })
        .collect()
}

/// The table `--list` prints.
fn list() -> String {
    let width = TUNABLE.iter().map(|t| t.key.len()).max().unwrap_or(0);
    TUNABLE
        .iter()
        .map(|t| {
            format!(
                "{:<width$}  {:<11}  {}: {}\n",
                t.key, t.owner, t.kind, t.doc
            )
        })
        .collect()
}

/// A refusal's reason as printed: one that fills the message's field was probably cut there.
fn shown_reason(reason: &str) -> String {
    // A cut at a character boundary leaves up to 3 bytes of the field empty.
    if reason.len() + 3 >= REASON_BYTES {
        format!("{reason}… (cut: the owner's log has it whole)")
    } else {
        reason.to_string()
    }
}

/// The owners that did not answer, for the timeout's message: `segment`, `segment, control`.
fn silent_owners(owners: impl Iterator<Item = Owner>) -> String {
    let mut names: Vec<&str> = Vec::new();
    for o in owners {
        if !names.contains(&o.process_name()) {
            names.push(o.process_name());
        }
    }
    names.join(", ")
}

/// Publishes `updates` in the run and waits up to `timeout` for their statuses (in order;
/// `None` where no answer came).
fn exchange(
    args: &Args,
    updates: &[(&'static Tunable, ConfigUpdate)],
    timeout: Duration,
) -> anyhow::Result<Vec<Option<ConfigStatus>>> {
    let opts = args.domain.process_options("momac-set");
    let process = Process::start(opts)?;
    let statuses = process.subscriber::<ConfigStatus>()?;
    let publisher = process.publisher::<ConfigUpdate>()?;
    let mut answers = vec![None; updates.len()];
    {
        let mut lp = process.event_loop();
        let status_token = lp.watch(&statuses, None);
        let give_up = lp.after(timeout);
        for (_, u) in updates {
            publisher.publish(u).context("publishing the update")?;
        }
        lp.run(|lp, wake| {
            match wake {
                Wake::Message(t) if t == status_token => statuses.drain(|s| {
                    let mine = updates
                        .iter()
                        .position(|(_, u)| u.request_id == s.request_id && u.key == s.key);
                    if let Some(i) = mine {
                        answers[i].get_or_insert(*s);
                    }
                }),
                Wake::Timer(t) if t == give_up => {
                    lp.stop();
                    return Ok(());
                }
                _ => return Ok(()),
            };
            if answers.iter().all(Option::is_some) {
                lp.stop();
            }
            Ok(())
        })?;
    }
    drop((statuses, publisher));
    process.shutdown();
    Ok(answers)
}

pub(crate) fn run(args: &Args) -> Result<(), Failure> {
    if args.list {
        print!("{}", list());
        return Ok(());
    }
    if !(args.timeout_s.is_finite() && args.timeout_s > 0.0) {
        return Err(Failure::Usage(anyhow!(
            "--timeout-s {}: must be a positive number of seconds",
            args.timeout_s
        )));
    }
    let updates = updates(args)?;
    let answers = exchange(args, &updates, Duration::from_secs_f64(args.timeout_s))
        .map_err(Failure::Runtime)?;
    let mut refused = 0;
    for ((t, _), answer) in updates.iter().zip(&answers) {
        match answer {
            Some(s) if s.is_accepted() => println!(
                "{}: {} = {} ({})",
                s.owner.as_str(),
                s.key(),
                s.value(),
                applies_from(s, t.owner)
            ),
            Some(s) => {
                refused += 1;
                println!("refused: {}", shown_reason(s.reason()));
            }
            None => {}
        }
    }
    let silent = silent_owners(
        updates
            .iter()
            .zip(&answers)
            .filter(|(_, a)| a.is_none())
            .map(|((t, _), _)| t.owner),
    );
    if !silent.is_empty() {
        return Err(Failure::Runtime(anyhow!(
            "no {silent} answered within {} s: is a run going with --iox-prefix {}?",
            args.timeout_s,
            args.domain.iox_prefix
        )));
    }
    if refused > 0 {
        return Err(Failure::Usage(anyhow!(
            "{refused} of {} update(s) refused",
            updates.len()
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn args(v: &[&str]) -> Args {
        let mut all = vec!["set"];
        all.extend_from_slice(v);
        Cli::try_parse_from(all).unwrap().args
    }

    #[test]
    fn the_command_line_becomes_updates_for_tunable_keys_only() {
        let a = args(&["segment.threshold=180", "prediction.method=kalman"]);
        let u = updates(&a).unwrap();
        assert_eq!(u.len(), 2);
        assert_eq!((u[0].1.key(), u[0].1.value()), ("segment.threshold", "180"));
        assert_eq!(u[1].1.value(), "\"kalman\"");
        assert_ne!(u[0].1.request_id, u[1].1.request_id);
        assert_eq!(u[1].0.owner, Owner::Triangulate);

        let refused = |v: &str| match updates(&args(&[v])) {
            Err(Failure::Usage(e)) => e.to_string(),
            other => panic!("{v}: {other:?}"),
        };
        assert!(refused("segment.threshold").contains("expected KEY=VALUE"));
        assert!(refused("segment.tracking_gate_px=9").contains("not tunable while running"));
        assert!(
            refused(&format!("segment.threshold={}", "1".repeat(60))).contains("at most 48 bytes")
        );
    }

    #[test]
    fn the_list_has_every_key_and_silent_owners_are_named_once() {
        let text = list();
        assert_eq!(text.lines().count(), TUNABLE.len());
        assert!(text.contains("segment.selection") && text.contains("\"scored\""));
        assert_eq!(
            silent_owners([Owner::Segment, Owner::Control, Owner::Segment].into_iter()),
            "segment, control"
        );
        assert!(Cli::try_parse_from(["set"]).is_err(), "an update or --list");
        assert!(args(&["--list"]).list);
    }

    #[test]
    fn a_reason_cut_by_the_message_says_so() {
        assert_eq!(shown_reason("`a`: short"), "`a`: short");
        let long = "x".repeat(REASON_BYTES);
        assert!(shown_reason(&long).ends_with("… (cut: the owner's log has it whole)"));
    }
}
