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
