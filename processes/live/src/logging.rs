//! The server's complaints about a client, logged once per client: a broken or hostile viewer
//! sending garbage at full speed must not flood the process's log (and launch's terminal).

use std::collections::HashSet;
use std::fmt::Write as _;
use std::net::SocketAddr;
use std::sync::Mutex;

use tracing::field::{Field, Visit};
use tracing::{Event, Subscriber};
use tracing_subscriber::layer::{Context, Layer};

/// Distinct complaints remembered; beyond it the memory starts afresh (a complaint may then be
/// logged a second time, which is harmless).
const MAX_KEYS: usize = 4096;

/// Lets the first event of each kind about each client through, from the targets given.
#[derive(Debug)]
pub struct OncePerClient {
    targets: &'static [&'static str],
    seen: Mutex<HashSet<String>>,
}

impl OncePerClient {
    /// For events whose target starts with one of `targets`.
    pub fn new(targets: &'static [&'static str]) -> Self {
        Self {
            targets,
            seen: Mutex::new(HashSet::new()),
        }
    }

    /// Whether an event saying `message` is the first of its kind.
    pub fn first(&self, message: &str) -> bool {
        let key = complaint_key(message);
        let mut seen = self.seen.lock().unwrap_or_else(|p| p.into_inner());
        if seen.len() >= MAX_KEYS {
            seen.clear();
        }
        seen.insert(key.to_owned())
    }
}

/// What identifies a complaint: its text up to and including the client's address
/// (`Invalid message from 127.0.0.1:40512`), or without one its text up to the first colon
/// (`Received message for unknown channel`).
pub fn complaint_key(message: &str) -> &str {
    let mut end = 0;
    for word in message.split_inclusive(' ') {
        end += word.len();
        let token = word.trim().trim_end_matches([':', ',']);
        if token.parse::<SocketAddr>().is_ok() {
            let cut = end - (word.len() - word.trim_end().len());
            return message[..cut].trim_end_matches([':', ',']);
        }
    }
    message.split(':').next().unwrap_or(message)
}

struct MessageText(String);

impl Visit for MessageText {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.0, "{value:?}");
        }
    }

    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.0.push_str(value);
        }
    }
}

impl<S: Subscriber> Layer<S> for OncePerClient {
    fn event_enabled(&self, event: &Event<'_>, _ctx: Context<'_, S>) -> bool {
        let target = event.metadata().target();
        if !self.targets.iter().any(|t| target.starts_with(t)) {
            return true;
        }
        let mut text = MessageText(String::new());
        event.record(&mut text);
        self.first(&text.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn complaints_are_keyed_by_client_and_kind() {
        assert_eq!(
            complaint_key("Invalid message from 127.0.0.1:40512: expected value at line 1"),
            "Invalid message from 127.0.0.1:40512"
        );
        assert_eq!(
            complaint_key("Received message for unknown channel: 7"),
            "Received message for unknown channel"
        );
        let once = OncePerClient::new(&["foxglove"]);
        assert!(once.first("Invalid message from 127.0.0.1:1: a"));
        assert!(!once.first("Invalid message from 127.0.0.1:1: b"));
        assert!(once.first("Invalid message from 127.0.0.1:2: a"));
        assert!(once.first("Invalid message from [::1]:2: a"));
    }
}
