//! # recorder (library)
//!
//! The subscriptions every tap of the pipeline shares ([`channels`]): the recorder writes
//! them to MCAP, the live view serves them to Foxglove, both through
//! `momac_recording_schema::tap`, so a live view and a recording show the same topics.
#![warn(missing_docs)]

pub mod channels;
