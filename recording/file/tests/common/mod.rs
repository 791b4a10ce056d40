//! Helpers shared by the writer and recovery tests.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::Path;

use momac_recording_file::{ChannelId, ChannelSpec, MetadataRecords, Recording, Session};

/// A message as written, to compare with what is read back.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Msg {
    pub topic: String,
    pub sequence: u32,
    pub log_time_ns: u64,
    pub publish_time_ns: u64,
    pub data: Vec<u8>,
}

pub fn channels() -> Vec<ChannelSpec> {
    vec![
        ChannelSpec {
            topic: "/camera/image".into(),
            schema_name: "Image".into(),
            schema_encoding: "jsonschema".into(),
            schema_data: br#"{"type":"object"}"#.to_vec(),
            message_encoding: "json".into(),
        },
        ChannelSpec {
            topic: "/robot/state".into(),
            schema_name: "State".into(),
            schema_encoding: "jsonschema".into(),
            schema_data: br#"{"type":"object","title":"State"}"#.to_vec(),
            message_encoding: "json".into(),
        },
        ChannelSpec {
            topic: "/raw".into(),
            schema_name: String::new(),
            schema_encoding: String::new(),
            schema_data: Vec::new(),
            message_encoding: "cbor".into(),
        },
    ]
}

pub fn metadata() -> MetadataRecords {
    vec![
        (
            "session".to_owned(),
            BTreeMap::from([
                ("id".to_owned(), "2024-05-01T10-00-00".to_owned()),
                ("robot".to_owned(), "arm-1".to_owned()),
            ]),
        ),
        (
            "config".to_owned(),
            BTreeMap::from([("hash".to_owned(), "abc123".to_owned())]),
        ),
    ]
}

/// Message `i`: a varied, partly incompressible payload so chunks differ in size.
pub fn message(i: u32) -> (ChannelId, Msg) {
    let ch = (i % 3) as usize;
    let len = 20 + (i as usize * 37) % 700;
    let mut x = i.wrapping_mul(2_654_435_761) | 1;
    let data = (0..len)
        .map(|k| {
            if k % 4 == 0 {
                x ^= x << 13;
                x ^= x >> 17;
                x ^= x << 5;
                x as u8
            } else {
                (k % 251) as u8
            }
        })
        .collect();
    (
        ChannelId(ch),
        Msg {
            topic: channels()[ch].topic.clone(),
            sequence: i * 2 + 1,
            log_time_ns: 1_700_000_000_000_000_000 + u64::from(i) * 1_000_000,
            publish_time_ns: 1_700_000_000_000_000_000 + u64::from(i) * 1_000_000 - 500,
            data,
        },
    )
}

/// Writes message `i` into `rec` and returns it.
pub fn write(rec: &mut Recording, i: u32) -> Msg {
    let (ch, m) = message(i);
    rec.write(ch, m.sequence, m.log_time_ns, m.publish_time_ns, &m.data)
        .unwrap();
    m
}

/// Every message of the recording at `path`, in order.
pub fn read_all(path: &Path) -> Vec<Msg> {
    let session = Session::open(path).unwrap();
    let mut out = Vec::new();
    session
        .for_each_message(|m| {
            out.push(Msg {
                topic: m.topic.to_owned(),
                sequence: m.sequence,
                log_time_ns: m.log_time_ns,
                publish_time_ns: m.publish_time_ns,
                data: m.data.to_vec(),
            });
            Ok(())
        })
        .unwrap();
    out
}

/// The schemas (topic → schema name, encoding, data) and message encodings of a file, from
/// its summary.
pub fn channel_table(path: &Path) -> BTreeMap<String, (String, String, Vec<u8>, String)> {
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    summary
        .channels
        .values()
        .map(|c| {
            let (name, enc, data) = match &c.schema {
                Some(s) => (s.name.clone(), s.encoding.clone(), s.data.to_vec()),
                None => (String::new(), String::new(), Vec::new()),
            };
            (
                c.topic.clone(),
                (name, enc, data, c.message_encoding.clone()),
            )
        })
        .collect()
}

/// The compression names of a file's chunks.
pub fn chunk_compressions(path: &Path) -> Vec<String> {
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    summary
        .chunk_indexes
        .iter()
        .map(|c| c.compression.clone())
        .collect()
}
