//! Which running pipeline a command that talks to it (`momac stop`, `resume`, `set`,
//! `snapshot`) joins: the run's iceoryx2 prefix and root, as its launch file gave them.

use std::path::PathBuf;

use momac_harness::{DEFAULT_PREFIX, ProcessOptions};

/// The run's iceoryx2 domain, flattened into each command's arguments.
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct Domain {
    /// iceoryx2 prefix of the run (its launch file's `iox_prefix`).
    #[arg(long = "iox-prefix", env = "MOMAC_IOX_PREFIX", default_value = DEFAULT_PREFIX, value_name = "PREFIX")]
    pub(crate) iox_prefix: String,
    /// iceoryx2 root directory of the run, as given to launch (iceoryx2's default when absent).
    #[arg(long = "iox-root", env = "MOMAC_IOX_ROOT", value_name = "DIR")]
    pub(crate) iox_root: Option<PathBuf>,
}

impl Domain {
    /// The options of a short-lived process `name` in this domain.
    pub(crate) fn process_options(&self, name: &str) -> ProcessOptions {
        let mut opts = ProcessOptions::new(name).prefix(&self.iox_prefix);
        opts.iox_root = self.iox_root.clone();
        opts
    }
}
