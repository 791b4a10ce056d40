//! The Foxglove WebSocket server (`foxglove.sdk.v1`): what it advertises, and — with
//! `--allow-control` only — the parameters and the [`SERVICES`] (stop, resume, snapshot),
//! whose requests go to the process's loop through `momac_harness::wake_queue`.
//!
//! The snapshot service moves nothing, yet it is offered with the others only: it makes the
//! robot PC write seconds of images to its disk, and a watch-only server stays one that no
//! viewer can make do anything.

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
use momac_harness::wake_queue::Outbox;

/// The stop service.
pub const STOP_SERVICE: &str = "/momac/stop";
/// The resume service.
pub const RESUME_SERVICE: &str = "/momac/resume";
/// The black-box snapshot service: the recorder writes the seconds it holds.
pub const SNAPSHOT_SERVICE: &str = "/momac/snapshot";

/// What a service asks of the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServiceAction {
    /// The operator's stop or resume, through bridge.
    Operator(OperatorAction),
    /// A snapshot of the recorder's black box.
    Snapshot,
}

/// The services offered with `--allow-control`: name, what it asks, its request schema's
/// name.
pub const SERVICES: [(&str, ServiceAction, &str); 3] = [
    (
        STOP_SERVICE,
        ServiceAction::Operator(OperatorAction::Stop),
        "momac.OperatorRequest",
    ),
    (
        RESUME_SERVICE,
        ServiceAction::Operator(OperatorAction::Resume),
        "momac.OperatorRequest",
    ),
    (
        SNAPSHOT_SERVICE,
        ServiceAction::Snapshot,
        "momac.SnapshotRequest",
    ),
];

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
    /// Ask the recorder for a snapshot; answer through the responder.
    Snapshot {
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

struct ServiceHandler {
    action: ServiceAction,
    outbox: Outbox<Request>,
}

impl Handler for ServiceHandler {
    fn call(&self, _request: ServiceRequest, responder: Responder) {
        let _ = self.outbox.send(match self.action {
            ServiceAction::Operator(action) => Request::Operator { action, responder },
            ServiceAction::Snapshot => Request::Snapshot { responder },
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
        let services = SERVICES.map(|(name, action, schema)| {
            Service::builder(name, ServiceSchema::new(schema)).handler(ServiceHandler {
                action,
                outbox: control.outbox.clone(),
            })
        });
        server = server
            .capabilities([Capability::Parameters, Capability::Services])
            .supported_encodings(["json"])
            .services(services)
            .parameter_handler(Arc::new(Params(control)));
    }
    server.start_blocking().with_context(|| {
        format!(
            "cannot listen on {} (another server on that port? --bind HOST:PORT picks another)",
            settings.bind
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_service_table_offers_stop_resume_and_snapshot() {
        let names: Vec<&str> = SERVICES.iter().map(|s| s.0).collect();
        assert_eq!(names, [STOP_SERVICE, RESUME_SERVICE, SNAPSHOT_SERVICE]);
        assert_eq!(SNAPSHOT_SERVICE, "/momac/snapshot");
        assert!(SERVICES.contains(&(
            SNAPSHOT_SERVICE,
            ServiceAction::Snapshot,
            "momac.SnapshotRequest"
        )));
        assert_eq!(SERVICES[0].1, ServiceAction::Operator(OperatorAction::Stop));
    }
}
