//! The Foxglove WebSocket server (`foxglove.sdk.v1`): what it advertises, and — with
//! `--allow-control` only — the parameters and the stop and resume services, whose requests
//! go to the process's loop through [`crate::requests`].

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use anyhow::{Context as _, Result};
use foxglove::websocket::service::{
    Handler, Request as ServiceRequest, Responder, Service, ServiceSchema,
};
use foxglove::websocket::{
    AnyClient, Capability, GetParametersResponder, Parameter, ParameterHandler, ServerListener,
    SetParametersResponder,
};
use foxglove::{Context, WebSocketServer, WebSocketServerHandle};
use momac_types::msg::OperatorAction;
use tracing::info;

use crate::bind::BindAddr;
use crate::params::ParamTable;
use crate::requests::Outbox;

/// The stop service.
pub const STOP_SERVICE: &str = "/momac/stop";
/// The resume service.
pub const RESUME_SERVICE: &str = "/momac/resume";

/// What a viewer asks of the loop.
#[derive(Debug)]
pub enum Request {
    /// Set parameters; answer through the responder.
    Set {
        /// As the viewer sent them.
        parameters: Vec<Parameter>,
        /// The reply.
        responder: SetParametersResponder,
    },
    /// Stop or resume the robot; answer through the responder.
    Operator {
        /// Which.
        action: OperatorAction,
        /// The reply.
        responder: Responder,
    },
}

/// The server's settings.
#[derive(Debug, Clone)]
pub struct ServerSettings {
    /// Where to listen.
    pub bind: BindAddr,
    /// Messages queued per viewer before the oldest are dropped (a slow viewer loses
    /// messages; it never slows the process).
    pub backlog: usize,
    /// Name shown in the app.
    pub name: String,
}

/// The control side, with `--allow-control`.
#[derive(Debug, Clone)]
pub struct ControlHandlers {
    /// Where requests go.
    pub outbox: Outbox<Request>,
    /// The parameters' current values.
    pub params: Arc<Mutex<ParamTable>>,
}

struct Params(ControlHandlers);

impl ParameterHandler for Params {
    fn get(
        &self,
        _client: AnyClient,
        names: Vec<String>,
        _request_id: Option<String>,
        responder: GetParametersResponder,
    ) {
        let table = self.0.params.lock().unwrap_or_else(|p| p.into_inner());
        responder.respond(table.parameters(&names));
    }

    fn set(
        &self,
        _client: AnyClient,
        parameters: Vec<Parameter>,
        _request_id: Option<String>,
        responder: SetParametersResponder,
    ) {
        // The loop is gone only while the process stops; the responder then drops, and the
        // client gets the server's generic error.
        let _ = self.0.outbox.send(Request::Set {
            parameters,
            responder,
        });
    }
}

struct OperatorService {
    action: OperatorAction,
    outbox: Outbox<Request>,
}

impl Handler for OperatorService {
    fn call(&self, _request: ServiceRequest, responder: Responder) {
        let _ = self.outbox.send(Request::Operator {
            action: self.action,
            responder,
        });
    }
}

#[derive(Default)]
struct Viewers(AtomicUsize);

impl ServerListener for Viewers {
    fn on_client_connect(&self) {
        let n = self.0.fetch_add(1, Ordering::Relaxed) + 1;
        info!("live: a viewer connected ({n} connected)");
    }

    fn on_client_disconnect(&self) {
        let n = self.0.fetch_sub(1, Ordering::Relaxed).saturating_sub(1);
        info!("live: a viewer disconnected ({n} connected)");
    }
}

/// Starts the server on its own threads, serving the channels of `ctx`.
///
/// # Errors
///
/// The address cannot be bound (in use, not an address of this machine).
pub fn start(
    settings: &ServerSettings,
    ctx: &Arc<Context>,
    control: Option<ControlHandlers>,
) -> Result<WebSocketServerHandle> {
    let mut server = WebSocketServer::new()
        .name(settings.name.as_str())
        .bind(settings.bind.host.as_str(), settings.bind.port)
        .context(ctx)
        .message_backlog_size(settings.backlog)
        .listener(Arc::new(Viewers::default()));
    if let Some(control) = control {
        let service = |name: &str, action| {
            Service::builder(name, ServiceSchema::new("momac.OperatorRequest")).handler(
                OperatorService {
                    action,
                    outbox: control.outbox.clone(),
                },
            )
        };
        server = server
            .capabilities([Capability::Parameters, Capability::Services])
            .supported_encodings(["json"])
            .services([
                service(STOP_SERVICE, OperatorAction::Stop),
                service(RESUME_SERVICE, OperatorAction::Resume),
            ])
            .parameter_handler(Arc::new(Params(control)));
    }
    server.start_blocking().with_context(|| {
        format!(
            "cannot listen on {} (another server on that port? --bind HOST:PORT picks another)",
            settings.bind
        )
    })
}
