//! `momac experiment bias`.
use anyhow::Result;

use super::Common;

/// `momac experiment bias`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    #[command(flatten)]
    pub(crate) common: Common,
}

impl Args {
    pub(crate) fn check(&self, _files: &super::Files) -> Result<()> {
        Ok(())
    }
}

pub(crate) fn run(_args: &Args, _files: &super::Files) -> Result<()> {
    anyhow::bail!("not yet")
}
