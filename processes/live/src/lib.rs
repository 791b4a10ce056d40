//! # momac-live
//!
//! The `live` process: the running pipeline in Foxglove, over the Foxglove WebSocket protocol
//! (`foxglove.sdk.v1`, the `foxglove` crate's server). It taps the same channels as the
//! recorder, through the recorder's own conversion (`momac_recording_schema::tap`), and
//! publishes them under the recording's topic names, schemas and encodings — one Foxglove
//! layout (`docs/foxglove/momac.json`) works on a live robot and on a recording:
//!
//! - [`sink`]: samples to Foxglove channels; the images at the viewer's rate and size
//!   ([`images`]), raw and as JPEG;
//! - [`server`]: the server, bound to loopback unless told otherwise ([`bind`]); with
//!   `--allow-control` it offers the tunable keys of `controller.toml` as parameters
//!   ([`params`]) and the services `/momac/stop` and `/momac/resume`, whose requests reach
//!   the process's loop through `momac_harness::wake_queue` and wait in [`desk`] for the owner's answer;
//! - [`effective`]: the controller file with the accepted changes, in the session folder;
//! - [`logging`]: a client's errors logged once per client.
//!
//! A slow viewer never slows the pipeline: the subscriptions allow overflow, and the server
//! drops a viewer's oldest queued messages when it falls behind.
#![warn(missing_docs)]

pub mod bind;
pub mod desk;
pub mod effective;
pub mod images;
pub mod logging;
pub mod params;
pub mod server;
pub mod sink;
