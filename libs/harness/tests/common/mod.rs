//! Test helpers shared by the harness's integration tests.
#![allow(dead_code)]

use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, Ordering};

use momac_harness::{ProcessOptions, remove_prefix_files};

static NEXT: AtomicU32 = AtomicU32::new(0);

/// An iceoryx2 domain of its own (after `tests/tests/shm_messages.rs`): a prefix and root path
/// no other test, test binary or running pipeline uses; removed on drop, including the
/// persistent per-prefix `<prefix>node.<version>.global_mgmt` segment.
pub struct Domain {
    pub prefix: String,
    pub root: PathBuf,
}

impl Domain {
    pub fn new(tag: &str) -> Self {
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let pid = std::process::id();
        let prefix = format!("mh_{tag}_{pid}_{n}_");
        let root = std::env::temp_dir().join(format!("momac-harness-{tag}-{pid}-{n}"));
        std::fs::create_dir_all(&root).unwrap();
        Self { prefix, root }
    }

    pub fn opts(&self, name: &str) -> ProcessOptions {
        ProcessOptions::new(name)
            .prefix(&self.prefix)
            .root(&self.root)
    }

    pub fn config(&self) -> iceoryx2::config::Config {
        momac_harness::iox_config(&self.prefix, Some(&self.root)).unwrap()
    }
}

impl Drop for Domain {
    fn drop(&mut self) {
        std::fs::remove_dir_all(&self.root).ok();
        remove_prefix_files(&self.prefix);
    }
}
