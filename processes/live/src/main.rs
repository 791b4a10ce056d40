//! `live`: the running pipeline in Foxglove, live (see the library's docs).
//!
//! Connect the Foxglove app to `ws://127.0.0.1:8765` (README "Watch it live"). Watching only,
//! unless `--allow-control`: then the tunable parameters of `controller.toml` and the services
//! `/momac/stop` and `/momac/resume` are offered.
//!
//! Exit codes: 0 clean stop (SIGINT/SIGTERM), 2 bad configuration or arguments, 1 runtime
//! failure (the address cannot be bound).

use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{Context as _, Result};
use clap::Parser;
use foxglove::WebSocketServerHandle;
use foxglove::websocket::Status;
use momac_harness::wake_queue::{self, Inbox};
use momac_harness::{ConfigArgs, Interest, Process, ProcessOptions, Pub, Wake, monotonic_ns};
use momac_live::bind::BindAddr;
use momac_live::desk::{Desk, HoldDone, SetDone};
use momac_live::effective::EffectiveConfig;
use momac_live::logging::OncePerClient;
use momac_live::params::ParamTable;
use momac_live::server::{self, ControlHandlers, Request, ServerSettings};
use momac_live::sink::{ImageSettings, LiveSink, Observed};
use momac_recorder::channels::Channels;
use momac_recording_schema::clock::EpochClock;
use momac_recording_schema::tap::Tap;
use momac_types::config::{Config, ConfigError, tunable};
use momac_types::msg::{
    ConfigStatus, ConfigUpdate, OperatorAction, OperatorRequest, RequestSource, SnapshotRequest,
    SnapshotTrigger,
};
use tracing::{info, warn};

/// Serves every recorded channel to Foxglove, live.
#[derive(Parser, Debug)]
#[command(name = "live", version, about)]
struct Args {
    #[command(flatten)]
    process: ProcessOptions,
    /// robot.toml / rig.toml for the 3D scene; controller.toml for the parameters.
    #[command(flatten)]
    config: ConfigArgs,
    /// Where to listen, HOST:PORT. Loopback by default; another address (0.0.0.0 for every
    /// interface) lets a laptop on the network connect, and is warned about.
    #[arg(long, default_value = "127.0.0.1:8765", value_name = "HOST:PORT")]
    bind: BindAddr,
    /// Offer the tunable parameters of controller.toml and the services /momac/stop and
    /// /momac/resume. Without it viewers can only watch.
    #[arg(long)]
    allow_control: bool,
    /// Stereo images at most this many times a second (each viewer).
    #[arg(long, default_value_t = 10.0, value_parser = parse_hz)]
    image_hz: f64,
    /// Images this many times smaller on each side: 1, 2 or 4.
    #[arg(long, default_value_t = 1, value_parser = parse_scale)]
    image_scale: u32,
    /// JPEG quality of `…/image/compressed`, 1–100.
    #[arg(long, default_value_t = 75, value_parser = clap::value_parser!(u8).range(1..=100))]
    jpeg_quality: u8,
    /// Messages queued per viewer; a viewer that falls further behind loses the oldest.
    #[arg(long, default_value_t = 256, value_parser = clap::value_parser!(u64).range(8..=65_536))]
    backlog: u64,
    /// The frame tree and scene (`/tf`, `/scene`) at most this often, ms.
    #[arg(long, default_value_t = 50)]
    tf_period_ms: u64,
    /// How long a parameter set, stop or resume waits for its confirmation, ms.
    #[arg(long, default_value_t = 3000, value_parser = clap::value_parser!(u64).range(100..=60_000))]
    confirm_timeout_ms: u64,
}

fn parse_hz(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(hz) if (0.1..=60.0).contains(&hz) => Ok(hz),
        _ => Err(format!("{s:?} is not a rate from 0.1 to 60 Hz")),
    }
}

fn parse_scale(s: &str) -> Result<u32, String> {
    match s {
        "1" | "2" | "4" => Ok(s.parse().unwrap_or(1)),
        _ => Err(format!("{s:?} is not 1, 2 or 4")),
    }
}

fn main() -> ExitCode {
    momac_harness::init_logging_with(Some(Box::new(OncePerClient::new(&["foxglove"]))));
    let args = Args::parse();
    let opts = args.process.clone().named("live");
    let load = || -> Result<Config, ConfigError> { Config::load(&args.config.paths()) };
    momac_harness::exit_code_for(opts, load(), |opts, c| run(&args, opts, c))
}

/// The control side of the loop: the publishers, the open requests, the parameters.
struct Control {
    updates: Pub<ConfigUpdate>,
    operator: Pub<OperatorRequest>,
    snapshots: Pub<SnapshotRequest>,
    desk:
        Desk<foxglove::websocket::SetParametersResponder, foxglove::websocket::service::Responder>,
    params: Arc<Mutex<ParamTable>>,
    effective: Option<EffectiveConfig>,
    timeout: Duration,
}

fn run(args: &Args, opts: ProcessOptions, config: Config) -> Result<()> {
    if let Some(w) = args.bind.exposure_warning(args.allow_control) {
        warn!("{w}");
    }
    let controller_path = args.config.paths().controller;
    let controller_text = std::fs::read_to_string(&controller_path)
        .with_context(|| format!("reading {}", controller_path.display()))?;
    let params = Arc::new(Mutex::new(
        ParamTable::from_controller(&controller_text, tunable::TUNABLE)
            .map_err(|e| anyhow::anyhow!("{}: {e}", controller_path.display()))?,
    ));
    let ctx = foxglove::Context::new();
    let clock = EpochClock::read(monotonic_ns());
    let tap = Tap::new(clock, &config, args.tf_period_ms * 1_000_000);
    let mut sink = LiveSink::new(
        &ctx,
        tap,
        ImageSettings {
            max_hz: args.image_hz,
            downscale: args.image_scale,
            jpeg_quality: args.jpeg_quality,
        },
    )?;
    let (outbox, inbox) = wake_queue::queue::<Request>().context("creating the request queue")?;
    let settings = ServerSettings {
        bind: args.bind.clone(),
        backlog: args.backlog as usize,
        name: format!("momac live ({})", opts.name.as_deref().unwrap_or("live")),
    };
    let handlers = args.allow_control.then(|| ControlHandlers {
        outbox,
        params: Arc::clone(&params),
    });
    let server = server::start(&settings, &ctx, handlers)?;
    info!(
        "live: serving Foxglove at ws://{}:{} ({}; images ≤ {} Hz, 1/{} size, raw and JPEG q{})",
        args.bind.host,
        server.port(),
        if args.allow_control {
            "viewers may tune parameters and stop the robot"
        } else {
            "watch only"
        },
        args.image_hz,
        args.image_scale,
        args.jpeg_quality
    );

    let process = Process::start(opts.clone())?;
    let channels = Channels::open(&process)?;
    let mut control = if args.allow_control {
        Some(Control {
            updates: process.publisher()?,
            operator: process.publisher()?,
            snapshots: process.publisher()?,
            desk: Desk::new(args.confirm_timeout_ms * 1_000_000),
            params,
            effective: opts
                .session
                .as_deref()
                .map(|dir| EffectiveConfig::new(&config, &controller_text, dir)),
            timeout: Duration::from_millis(args.confirm_timeout_ms),
        })
    } else {
        None
    };
    let stats = process.stats();
    let mut lp = process.event_loop();
    let watched = channels.watch(&mut lp);
    let wake = lp.watch_fd(inbox.fd(), Interest::Readable);
    process.ready()?;
    let exit = lp.run(|lp, w| {
        let before = monotonic_ns();
        match w {
            Wake::Message(t) if channels.deliver_woken(&watched, t, &mut sink)? => {
                let observed = sink.take_observed();
                if let Some(c) = control.as_mut() {
                    c.observe(&server, observed, lp.now_ns());
                }
            }
            Wake::Readable(t) if t == wake => {
                handle_requests(&inbox, control.as_mut(), &server, lp)?;
            }
            Wake::Timer(_) => {
                if let Some(c) = control.as_mut() {
                    let (sets, holds) = c.desk.expire(lp.now_ns());
                    c.finish(&server, sets, holds);
                    if c.resend_holds()? {
                        lp.after(RESEND);
                    }
                }
                return Ok(());
            }
            _ => return Ok(()),
        }
        stats.wake_handled(before);
        Ok(())
    })?;
    let counts = sink.image_counts();
    info!(
        "live: stopping ({exit:?}); images of {} frames sent, {} skipped; {} JPEGs, {:.0} kB and {:.2} ms each on average",
        counts.frames_sent,
        counts.frames_skipped,
        counts.jpegs,
        counts.jpeg_bytes as f64 / counts.jpegs.max(1) as f64 / 1e3,
        counts.jpeg_ns as f64 / counts.jpegs.max(1) as f64 / 1e6
    );
    drop(lp);
    drop(channels);
    drop(control);
    server.stop().wait_blocking();
    process.shutdown();
    Ok(())
}

fn handle_requests(
    inbox: &Inbox<Request>,
    mut control: Option<&mut Control>,
    server: &WebSocketServerHandle,
    lp: &mut momac_harness::EventLoop<'_>,
) -> Result<()> {
    for request in inbox.drain() {
        let Some(c) = control.as_deref_mut() else {
            // Handlers exist only with --allow-control; nothing to do without.
            continue;
        };
        let now = lp.now_ns();
        match request {
            Request::Set {
                parameters,
                responder,
            } => {
                let mut waiting = Vec::new();
                let mut problems = Vec::new();
                for p in &parameters {
                    let literal = c
                        .params
                        .lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .literal_for(p);
                    match literal {
                        Err(reason) => problems.push(reason),
                        Ok((_, literal)) => {
                            let id = c.desk.request_id();
                            match ConfigUpdate::new(id, &p.name, &literal, now) {
                                Some(mut u) => {
                                    c.updates.publish_stamped(&mut u)?;
                                    info!("live: a viewer asks {} = {literal}", p.name);
                                    waiting.push((id, p.name.clone()));
                                }
                                None => {
                                    problems.push(format!("{} = {literal} is too long", p.name))
                                }
                            }
                        }
                    }
                }
                if let Some(done) = c.desk.expect_set(waiting, problems, responder, now) {
                    c.finish(server, vec![done], vec![]);
                } else {
                    lp.after(c.timeout);
                }
            }
            Request::Operator { action, responder } => {
                let id = c.desk.request_id();
                let mut r = OperatorRequest::new(action, RequestSource::Live, id, now);
                c.operator.publish_stamped(&mut r)?;
                warn!("live: a viewer asks bridge to {action:?} the robot (request {id})");
                c.desk
                    .expect_hold(action == OperatorAction::Stop, id, responder, now);
                lp.after(c.timeout);
                lp.after(RESEND);
            }
            Request::Snapshot { responder } => {
                let id = c.desk.request_id();
                let r = SnapshotRequest::new(
                    SnapshotTrigger::Live,
                    id,
                    now,
                    "asked from the live view",
                );
                match c.snapshots.publish(&r)? {
                    0 => {
                        let e = "no recorder listens for snapshots (none runs with --snapshot-s)";
                        warn!("live: a viewer asks for a snapshot: {e}");
                        server.publish_status(Status::error(e.to_owned()));
                        responder.respond_err(e.to_owned());
                    }
                    n => {
                        let msg = format!(
                            "asked {n} recorder(s) for a snapshot (request {id}); the recorder's log names the file"
                        );
                        info!("live: a viewer asks for a snapshot: {msg}");
                        responder.respond_ok(
                            serde_json::json!({ "ok": true, "message": msg }).to_string(),
                        );
                    }
                }
            }
        }
    }
    Ok(())
}

/// How often an unconfirmed stop or resume is sent again.
const RESEND: Duration = Duration::from_millis(100);

impl Control {
    /// Sends the unconfirmed stops and resumes again; whether any remain.
    fn resend_holds(&mut self) -> Result<bool> {
        let pending: Vec<_> = self.desk.unconfirmed_holds().collect();
        for &(stop, id, asked_ns) in &pending {
            let action = if stop {
                OperatorAction::Stop
            } else {
                OperatorAction::Resume
            };
            let mut r = OperatorRequest::new(action, RequestSource::Live, id, asked_ns);
            self.operator.publish_stamped(&mut r)?;
        }
        Ok(!pending.is_empty())
    }

    fn observe(&mut self, server: &WebSocketServerHandle, observed: Vec<Observed>, now_ns: u64) {
        let mut sets = Vec::new();
        let mut holds = Vec::new();
        for o in observed {
            match o {
                Observed::Status(s) => {
                    let s = *s;
                    self.accepted(server, &s);
                    sets.extend(self.desk.on_status(&s));
                }
                Observed::Hold(h) => holds.extend(self.desk.on_hold(h, now_ns)),
            }
        }
        self.finish(server, sets, holds);
    }

    /// Any accepted change (a viewer's, or `momac set`'s): the parameters and the effective
    /// file follow it.
    fn accepted(&mut self, server: &WebSocketServerHandle, s: &ConfigStatus) {
        if !s.is_accepted() {
            return;
        }
        let mut params = self.params.lock().unwrap_or_else(|e| e.into_inner());
        params.set(s.key(), s.value());
        server.publish_parameter_values(params.parameters(&[s.key().to_owned()]));
        if let Some(e) = self.effective.as_mut()
            && let Err(err) = e.apply(s.key(), s.value())
        {
            warn!("live: {err:#}");
        }
    }

    fn finish(
        &mut self,
        server: &WebSocketServerHandle,
        sets: Vec<SetDone<foxglove::websocket::SetParametersResponder>>,
        holds: Vec<HoldDone<foxglove::websocket::service::Responder>>,
    ) {
        for done in sets {
            for p in &done.problems {
                warn!("live: {p}");
                server.publish_status(Status::error(p.clone()));
            }
            let names: Vec<String> = done.accepted.iter().map(|(k, _)| k.clone()).collect();
            let values = if names.is_empty() {
                Vec::new()
            } else {
                self.params
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .parameters(&names)
            };
            done.responder.respond(values);
        }
        for done in holds {
            let what = if done.want_hold { "stop" } else { "resume" };
            match done.result {
                Ok(ns) => {
                    let msg = format!(
                        "bridge confirmed the {what} {:.0} ms after the request",
                        ns as f64 / 1e6
                    );
                    info!("live: {msg}");
                    done.responder
                        .respond_ok(serde_json::json!({ "ok": true, "message": msg }).to_string());
                }
                Err(e) => {
                    warn!("live: {e}");
                    server.publish_status(Status::error(e.clone()));
                    done.responder.respond_err(e);
                }
            }
        }
    }
}
