//! Keys: what each does ([`BINDINGS`], also the key help and the key file's names), what a
//! terminal sends for them ([`KeyDecoder`]) and the scripted key file ([`parse_key_file`]).

use std::path::Path;
use std::time::Duration;

/// A key as jog reads it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Key {
    Up,
    Down,
    Left,
    Right,
    Space,
    /// Ctrl-C (raw mode turns the signal off: it arrives as a byte).
    CtrlC,
    /// A printable character.
    Char(u8),
}

/// What a key does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Action {
    /// One speed step forward (or one less backward).
    Faster,
    /// One speed step backward (or one less forward).
    Slower,
    /// One turn step to the left (counter-clockwise).
    TurnLeft,
    /// One turn step to the right.
    TurnRight,
    /// Wheels to zero and the arm held where it is, until the next key.
    StopAll,
    /// One joint step of link `link` (0: link 1, 1: link 2), up or down in pot counts.
    Link { link: usize, up: bool },
    /// Fingers open or closed (robot.toml's finger pulses).
    Fingers { closed: bool },
    /// Stop the robot and end jog.
    Quit,
}

/// One binding: the key, its name in a key file, what it does, its help.
pub(crate) struct Binding {
    pub(crate) key: Key,
    pub(crate) name: &'static str,
    pub(crate) action: Action,
    pub(crate) help: &'static str,
}

/// Every key jog knows, in the order the help lists them.
pub(crate) const BINDINGS: &[Binding] = &[
    Binding {
        key: Key::Up,
        name: "up",
        action: Action::Faster,
        help: "faster forward",
    },
    Binding {
        key: Key::Down,
        name: "down",
        action: Action::Slower,
        help: "faster backward",
    },
    Binding {
        key: Key::Left,
        name: "left",
        action: Action::TurnLeft,
        help: "turn left",
    },
    Binding {
        key: Key::Right,
        name: "right",
        action: Action::TurnRight,
        help: "turn right",
    },
    Binding {
        key: Key::Char(b'q'),
        name: "q",
        action: Action::Link { link: 0, up: true },
        help: "link 1 +counts",
    },
    Binding {
        key: Key::Char(b'a'),
        name: "a",
        action: Action::Link { link: 0, up: false },
        help: "link 1 -counts",
    },
    Binding {
        key: Key::Char(b'w'),
        name: "w",
        action: Action::Link { link: 1, up: true },
        help: "link 2 +counts",
    },
    Binding {
        key: Key::Char(b's'),
        name: "s",
        action: Action::Link { link: 1, up: false },
        help: "link 2 -counts",
    },
    Binding {
        key: Key::Char(b'o'),
        name: "o",
        action: Action::Fingers { closed: false },
        help: "open the fingers",
    },
    Binding {
        key: Key::Char(b'c'),
        name: "c",
        action: Action::Fingers { closed: true },
        help: "close the fingers",
    },
    Binding {
        key: Key::Space,
        name: "space",
        action: Action::StopAll,
        help: "stop everything",
    },
    Binding {
        key: Key::Char(b'x'),
        name: "x",
        action: Action::Quit,
        help: "quit",
    },
    Binding {
        key: Key::CtrlC,
        name: "ctrl-c",
        action: Action::Quit,
        help: "quit",
    },
];

/// What `key` does, if anything.
pub(crate) fn action(key: Key) -> Option<Action> {
    BINDINGS.iter().find(|b| b.key == key).map(|b| b.action)
}

/// The name of `key` (a key file's and the help's), `?` for one without a binding.
pub(crate) fn name(key: Key) -> &'static str {
    BINDINGS
        .iter()
        .find(|b| b.key == key)
        .map_or("?", |b| b.name)
}

/// The key help shown on start: one `name: what` per binding.
pub(crate) fn help() -> String {
    let keys: Vec<String> = BINDINGS
        .iter()
        .map(|b| format!("{}: {}", b.name, b.help))
        .collect();
    format!("keys — {}", keys.join(", "))
}

/// Turns the bytes a terminal sends into keys: arrows as `ESC [ A..D` (or `ESC O A..D` in the
/// application cursor mode), Ctrl-C as 0x03, printable characters as themselves. A sequence
/// cut between two reads waits for the rest; anything else (other escape sequences, control
/// bytes) is dropped.
#[derive(Debug, Default)]
pub(crate) struct KeyDecoder {
    pending: Vec<u8>,
}

impl KeyDecoder {
    /// Appends the keys in `bytes` to `out`.
    pub(crate) fn feed(&mut self, bytes: &[u8], out: &mut Vec<Key>) {
        self.pending.extend_from_slice(bytes);
        let p = &self.pending;
        let mut i = 0;
        while i < p.len() {
            match p[i] {
                0x1b => {
                    let Some(&intro) = p.get(i + 1) else { break };
                    if intro != b'[' && intro != b'O' {
                        i += 1; // a lone Escape: dropped
                        continue;
                    }
                    let Some(&last) = p.get(i + 2) else { break };
                    match last {
                        b'A' => out.push(Key::Up),
                        b'B' => out.push(Key::Down),
                        b'C' => out.push(Key::Right),
                        b'D' => out.push(Key::Left),
                        _ => {}
                    }
                    i += 3;
                }
                0x03 => {
                    out.push(Key::CtrlC);
                    i += 1;
                }
                b' ' => {
                    out.push(Key::Space);
                    i += 1;
                }
                b if b.is_ascii_graphic() => {
                    out.push(Key::Char(b));
                    i += 1;
                }
                _ => i += 1,
            }
        }
        self.pending.drain(..i);
    }
}

/// One scripted key: pressed `at` after jog started.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ScriptedKey {
    pub(crate) at: Duration,
    pub(crate) key: Key,
}

/// Reads a key file ([`parse_key_file`]).
pub(crate) fn load_key_file(path: &Path) -> Result<Vec<ScriptedKey>, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    parse_key_file(&text, path)
}

/// A key file: one key per line as `<ms> <key>`, `ms` the time since jog started (whole
/// milliseconds, never earlier than the line before), `key` a name of [`BINDINGS`] (`up`,
/// `space`, `q`, …). Blank lines and `#` comments are ignored.
pub(crate) fn parse_key_file(text: &str, path: &Path) -> Result<Vec<ScriptedKey>, String> {
    let mut keys: Vec<ScriptedKey> = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let at_line = || format!("{}:{}", path.display(), n + 1);
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let mut words = line.split_whitespace();
        let (Some(ms), Some(name), None) = (words.next(), words.next(), words.next()) else {
            return Err(format!(
                "{}: expected `<ms> <key>`, got {line:?}",
                at_line()
            ));
        };
        let ms: u64 = ms.parse().map_err(|_| {
            format!(
                "{}: {ms:?} is not a whole number of milliseconds",
                at_line()
            )
        })?;
        let at = Duration::from_millis(ms);
        let Some(b) = BINDINGS.iter().find(|b| b.name == name) else {
            let names: Vec<&str> = BINDINGS.iter().map(|b| b.name).collect();
            return Err(format!(
                "{}: unknown key {name:?} (one of: {})",
                at_line(),
                names.join(", ")
            ));
        };
        if let Some(prev) = keys.last()
            && at < prev.at
        {
            return Err(format!(
                "{}: {ms} ms is before the line above ({} ms): keys go in time order",
                at_line(),
                prev.at.as_millis()
            ));
        }
        keys.push(ScriptedKey { at, key: b.key });
    }
    Ok(keys)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(chunks: &[&[u8]]) -> Vec<Key> {
        let mut d = KeyDecoder::default();
        let mut out = Vec::new();
        for c in chunks {
            d.feed(c, &mut out);
        }
        out
    }

    #[test]
    fn arrows_in_both_cursor_modes_and_characters_decode() {
        assert_eq!(
            decode(&[b"\x1b[A\x1b[B\x1bOC\x1b[D q\x03"]),
            [
                Key::Up,
                Key::Down,
                Key::Right,
                Key::Left,
                Key::Space,
                Key::Char(b'q'),
                Key::CtrlC
            ]
        );
    }

    #[test]
    fn a_sequence_cut_between_reads_waits_for_its_end() {
        assert_eq!(decode(&[b"\x1b", b"[", b"A"]), [Key::Up]);
        assert_eq!(
            decode(&[b"w\x1b[", b"Bs"]),
            [Key::Char(b'w'), Key::Down, Key::Char(b's')]
        );
    }

    #[test]
    fn other_sequences_and_control_bytes_are_dropped() {
        // Escape alone, Return and Shift-Tab (ESC [ Z) do nothing; a longer sequence (F5 is
        // ESC [ 1 5 ~) leaves characters that bind nothing.
        let keys = decode(&[b"\x1bq\r\n\x1b[Z"]);
        assert_eq!(keys, [Key::Char(b'q')]);
        assert!(keys.iter().all(|k| action(*k).is_some()));
        assert_eq!(action(Key::Char(b'1')), None);
    }

    #[test]
    fn every_binding_has_a_distinct_key_and_name_and_is_in_the_help() {
        let help = help();
        for (i, b) in BINDINGS.iter().enumerate() {
            assert!(
                BINDINGS[i + 1..]
                    .iter()
                    .all(|o| o.key != b.key && o.name != b.name),
                "{}",
                b.name
            );
            assert!(help.contains(&format!("{}: {}", b.name, b.help)), "{help}");
            assert_eq!(action(b.key), Some(b.action));
        }
    }

    #[test]
    fn a_key_file_is_read_in_time_order_with_comments() {
        let p = Path::new("keys.txt");
        let keys =
            parse_key_file("# drive\n0 up\n\n  20 up # again\n500 left\n900 x\n", p).unwrap();
        assert_eq!(
            keys,
            [
                ScriptedKey {
                    at: Duration::ZERO,
                    key: Key::Up
                },
                ScriptedKey {
                    at: Duration::from_millis(20),
                    key: Key::Up
                },
                ScriptedKey {
                    at: Duration::from_millis(500),
                    key: Key::Left
                },
                ScriptedKey {
                    at: Duration::from_millis(900),
                    key: Key::Char(b'x')
                },
            ]
        );
    }

    #[test]
    fn a_bad_key_file_names_the_line_and_why() {
        let p = Path::new("k.txt");
        let err = |t: &str| parse_key_file(t, p).unwrap_err();
        assert_eq!(
            err("0 up\n5 jump\n").split(" (").next().unwrap(),
            "k.txt:2: unknown key \"jump\""
        );
        assert!(err("0 up\n5 jump\n").contains("one of: up, down,"));
        assert!(err("1.5 up").starts_with("k.txt:1: \"1.5\" is not a whole number"));
        assert!(err("-1 up").starts_with("k.txt:1:"));
        assert!(err("up").starts_with("k.txt:1: expected `<ms> <key>`"));
        assert!(err("0 up down").starts_with("k.txt:1: expected"));
        assert_eq!(
            err("100 up\n50 down"),
            "k.txt:2: 50 ms is before the line above (100 ms): keys go in time order"
        );
    }
}
