//! iceoryx2 domain helpers: an isolated `Config` per run, and cleanup of what dead processes
//! and finished runs leave behind.

use std::path::{Path as StdPath, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result, anyhow};
use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

/// The iceoryx2 configuration of one momac domain: `prefix` names every shared-memory object and
/// file (so two runs, or two tests, with different prefixes never see each other), `root`
/// overrides iceoryx2's root directory (`/tmp/iceoryx2/` by default) for node and service files.
///
/// The root directory is created if missing. Errors name the offending value.
pub fn iox_config(prefix: &str, root: Option<&StdPath>) -> Result<Config> {
    let mut config = Config::default();
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| {
        anyhow!("iceoryx2 prefix {prefix:?} is not a valid file name prefix ({e:?})")
    })?;
    if let Some(root) = root {
        std::fs::create_dir_all(root)
            .with_context(|| format!("creating iceoryx2 root path {}", root.display()))?;
        let mut s = root
            .to_str()
            .ok_or_else(|| anyhow!("iceoryx2 root path {} is not UTF-8", root.display()))?
            .to_string();
        if !s.ends_with('/') {
            s.push('/');
        }
        let path = Path::new(s.as_bytes())
            .map_err(|e| anyhow!("iceoryx2 root path {s:?} is not a valid path ({e:?})"))?;
        config.global.set_root_path(&path);
    }
    Ok(config)
}

/// Removes the stale resources of every node in `config`'s domain whose process died (crash,
/// SIGKILL); returns how many are gone (removed here, or by another process meanwhile). Nodes of live processes are left alone.
///
/// iceoryx2 also does this on every node creation (`cleanup_dead_nodes_on_creation`); calling it
/// explicitly lets launch clean a domain before starting anything and report the count.
pub fn remove_dead_nodes(config: &Config) -> Result<usize> {
    let mut removed = 0;
    let mut failures = Vec::new();
    Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            let id = format!("{:?}", view.id());
            // Blocking with a short timeout: iceoryx2 lets one thread per process clean at a
            // time (a process-wide flag, across domains), so a concurrent cleanup elsewhere in
            // this process (parallel tests) must be waited for, not taken as failure.
            match view.blocking_remove_stale_resources(Duration::from_millis(500)) {
                Ok(()) => removed += 1,
                Err(e) => failures.push(format!("{id}: {e:?}")),
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow!("listing iceoryx2 nodes: {e:?}"))?;
    if !failures.is_empty() {
        tracing::warn!(
            "could not remove the stale resources of {} dead node(s): {}",
            failures.len(),
            failures.join("; ")
        );
    }
    Ok(removed)
}

/// Counts the nodes of `config`'s domain: `(alive, dead)`.
pub fn count_nodes(config: &Config) -> Result<(usize, usize)> {
    let (mut alive, mut dead) = (0, 0);
    Node::<ipc::Service>::list(config, |state| {
        match state {
            NodeState::Alive(_) => alive += 1,
            NodeState::Dead(_) => dead += 1,
            _ => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow!("listing iceoryx2 nodes: {e:?}"))?;
    Ok((alive, dead))
}

/// How a service carries its data (iceoryx2's messaging patterns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServicePattern {
    /// Publish-subscribe: a channel's samples.
    PublishSubscribe,
    /// Event: a channel's wake-ups.
    Event,
    /// Request-response.
    RequestResponse,
    /// Blackboard.
    Blackboard,
}

impl ServicePattern {
    /// Its name, as a person reads it in a listing.
    pub const fn as_str(self) -> &'static str {
        match self {
            ServicePattern::PublishSubscribe => "publish-subscribe",
            ServicePattern::Event => "event",
            ServicePattern::RequestResponse => "request-response",
            ServicePattern::Blackboard => "blackboard",
        }
    }
}

/// One service of a domain, as its static configuration describes it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceInfo {
    /// The service's name (`momac/control/command`).
    pub name: String,
    /// Its messaging pattern.
    pub pattern: ServicePattern,
    /// Publish-subscribe: the payload's type name (`momac::ActuatorCommand`, `[u8]` for a
    /// slice); empty
    /// for other patterns.
    pub payload_type: String,
    /// Publish-subscribe: the user header's type name (`()` when it has none).
    pub user_header_type: String,
    /// Nodes attached to it now (`None` when this process may not look).
    pub nodes: Option<usize>,
}

/// Every service of `config`'s domain, sorted by name. Reads the services' files only: it
/// opens no service and attaches no port, so it cannot disturb a run.
///
/// # Errors
///
/// The domain's files cannot be read (permissions).
pub fn list_services(config: &Config) -> Result<Vec<ServiceInfo>> {
    use iceoryx2::service::static_config::messaging_pattern::MessagingPattern;
    let mut out = Vec::new();
    ipc::Service::list(config, |details| {
        let s = &details.static_details;
        let (pattern, payload_type, user_header_type) = match s.messaging_pattern() {
            MessagingPattern::PublishSubscribe(p) => {
                use iceoryx2::service::static_config::message_type_details::TypeVariant;
                let t = p.message_type_details();
                let payload = t.payload.type_name().to_string();
                (
                    ServicePattern::PublishSubscribe,
                    match t.payload.variant() {
                        TypeVariant::Dynamic => format!("[{payload}]"),
                        TypeVariant::FixedSize => payload,
                    },
                    t.user_header.type_name().to_string(),
                )
            }
            MessagingPattern::Event(_) => (ServicePattern::Event, String::new(), String::new()),
            MessagingPattern::RequestResponse(_) => (
                ServicePattern::RequestResponse,
                String::new(),
                String::new(),
            ),
            _ => (ServicePattern::Blackboard, String::new(), String::new()),
        };
        out.push(ServiceInfo {
            name: s.name().as_str().to_string(),
            pattern,
            payload_type,
            user_header_type,
            nodes: details.dynamic_details.as_ref().map(|d| d.nodes.len()),
        });
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow!("listing iceoryx2 services: {e:?}"))?;
    out.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(out)
}

/// The files in `/dev/shm` whose name starts with `prefix`.
pub fn prefix_files(prefix: &str) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir("/dev/shm") else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .map(|e| e.path())
        .collect()
}

/// Bytes of `/dev/shm` held by objects of `prefix`: `(apparent size, allocated)`. Allocated
/// (`st_blocks × 512`) is what the tmpfs really uses; pages never touched are not allocated.
pub fn shm_bytes(prefix: &str) -> (u64, u64) {
    use std::os::unix::fs::MetadataExt;
    prefix_files(prefix)
        .iter()
        .filter_map(|p| std::fs::metadata(p).ok())
        .fold((0, 0), |(size, alloc), m| {
            (size + m.len(), alloc + m.blocks() * 512)
        })
}

/// Removes every `/dev/shm/<prefix>*` object; returns how many.
///
/// For the owner of a domain once the run is over (launch, tests): iceoryx2 keeps one
/// persistent segment per prefix, `<prefix>node.<version>.global_mgmt` (a node counter), that
/// outlives every node by design. Never call this while a process of the domain is running.
pub fn remove_prefix_files(prefix: &str) -> usize {
    if prefix.is_empty() {
        // An empty prefix would match every object in /dev/shm.
        return 0;
    }
    prefix_files(prefix)
        .iter()
        .filter(|p| std::fs::remove_file(p).is_ok())
        .count()
}
