//! What the recording keeps, by choice: `--topics` / `--exclude` (globs over the topic names)
//! and per-topic maximum rates (`--max-hz '/camera/*=5'`). What it leaves out this way is
//! counted apart from what it missed, and said in the recording's metadata.
//!
//! `/recorder/missed` is always kept: it is the recording's account of itself.

use std::collections::{BTreeMap, HashMap};

use glob::Pattern;
use momac_recording_schema::topics::{self, Topic};

/// A bad `--topics`, `--exclude` or `--max-hz` value: the flag, the value and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{flag} `{value}`: {why}")]
pub struct SelectionError {
    /// The flag.
    pub flag: &'static str,
    /// The value given.
    pub value: String,
    /// Why it is refused.
    pub why: String,
}

/// Whether a message is kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Written.
    Keep,
    /// Left out by choice: its topic is not selected, or it came sooner than its topic's
    /// maximum rate allows.
    Filtered,
}

/// One `--max-hz GLOB=HZ`.
#[derive(Debug, Clone)]
struct RateRule {
    pattern: Pattern,
    text: String,
    period_ns: u64,
}

/// What one topic gets, decided once from the rules.
#[derive(Debug, Clone, Copy)]
struct TopicRule {
    selected: bool,
    /// Shortest time between two kept messages, ns (0: every message).
    period_ns: u64,
    /// Log time from which the next message is kept.
    next_due_ns: Option<u64>,
}

/// The recording's selection.
#[derive(Debug, Clone)]
pub struct Selection {
    include: Vec<(Pattern, String)>,
    exclude: Vec<(Pattern, String)>,
    rates: Vec<RateRule>,
    rules: HashMap<&'static str, TopicRule>,
}

fn pattern(flag: &'static str, glob: &str) -> Result<Pattern, SelectionError> {
    let err = |why: String| SelectionError {
        flag,
        value: glob.to_owned(),
        why,
    };
    let p = Pattern::new(glob).map_err(|e| err(format!("not a glob: {e}")))?;
    if !topics::ALL.iter().any(|t| p.matches(t.name)) {
        let names: Vec<&str> = topics::ALL.iter().map(|t| t.name).collect();
        return Err(err(format!(
            "matches no topic (the topics: {})",
            names.join(", ")
        )));
    }
    Ok(p)
}

impl Selection {
    /// Every topic at every rate.
    #[cfg(test)]
    pub fn all() -> Self {
        Self {
            include: Vec::new(),
            exclude: Vec::new(),
            rates: Vec::new(),
            rules: HashMap::new(),
        }
    }

    /// The selection of the command line: `include` (empty: every topic), `exclude`, and
    /// `max_hz` as `GLOB=HZ` (the first rule that matches a topic is its rate).
    ///
    /// # Errors
    ///
    /// A glob that is not one or matches no topic, a rate that is not a positive number.
    pub fn parse(
        include: &[String],
        exclude: &[String],
        max_hz: &[String],
    ) -> Result<Self, SelectionError> {
        let include = include
            .iter()
            .map(|g| Ok((pattern("--topics", g)?, g.clone())))
            .collect::<Result<_, SelectionError>>()?;
        let exclude = exclude
            .iter()
            .map(|g| Ok((pattern("--exclude", g)?, g.clone())))
            .collect::<Result<_, SelectionError>>()?;
        let rates = max_hz
            .iter()
            .map(|text| {
                let err = |why: &str| SelectionError {
                    flag: "--max-hz",
                    value: text.clone(),
                    why: why.to_owned(),
                };
                let (glob, hz) = text
                    .rsplit_once('=')
                    .ok_or_else(|| err("expected GLOB=HZ, e.g. '/camera/*=5'"))?;
                let hz: f64 = hz
                    .trim()
                    .parse()
                    .map_err(|_| err("the rate after `=` is not a number (Hz)"))?;
                if !(hz.is_finite() && hz > 0.0) {
                    return Err(err("the rate must be a positive number of Hz"));
                }
                Ok(RateRule {
                    pattern: pattern("--max-hz", glob.trim())?,
                    text: text.clone(),
                    period_ns: (1e9 / hz).round() as u64,
                })
            })
            .collect::<Result<_, SelectionError>>()?;
        Ok(Self {
            include,
            exclude,
            rates,
            rules: HashMap::new(),
        })
    }

    fn rule(&mut self, topic: &'static str) -> &mut TopicRule {
        let (include, exclude, rates) = (&self.include, &self.exclude, &self.rates);
        self.rules.entry(topic).or_insert_with(|| {
            let always = topic == topics::MISSED.name;
            let included = include.is_empty() || include.iter().any(|(p, _)| p.matches(topic));
            let excluded = exclude.iter().any(|(p, _)| p.matches(topic));
            TopicRule {
                selected: always || (included && !excluded),
                period_ns: if always {
                    0
                } else {
                    rates
                        .iter()
                        .find(|r| r.pattern.matches(topic))
                        .map_or(0, |r| r.period_ns)
                },
                next_due_ns: None,
            }
        })
    }

    /// Whether a message of `topic` logged at `log_time_ns` is kept; a kept one starts its
    /// topic's next period.
    pub fn admit(&mut self, topic: &'static str, log_time_ns: u64) -> Verdict {
        let verdict = self.peek(topic, log_time_ns);
        if verdict == Verdict::Keep {
            let rule = self.rule(topic);
            if rule.period_ns > 0 {
                // The schedule moves by whole periods, so jitter does not lower the rate;
                // after a pause of a period or more it starts again from this message (no
                // burst to catch up).
                let due = match rule.next_due_ns {
                    Some(d) if log_time_ns < d + rule.period_ns => d,
                    _ => log_time_ns,
                };
                rule.next_due_ns = Some(due + rule.period_ns);
            }
        }
        verdict
    }

    /// [`Selection::admit`] without counting the message as kept.
    pub fn peek(&mut self, topic: &'static str, log_time_ns: u64) -> Verdict {
        let rule = *self.rule(topic);
        if !rule.selected {
            return Verdict::Filtered;
        }
        // A twentieth of a period early still counts as due: messages of a 30 fps stream
        // kept at 10 Hz arrive a few µs either side of the period.
        let early_ns = rule.period_ns / 20;
        match rule.next_due_ns {
            Some(due) if log_time_ns + early_ns < due => Verdict::Filtered,
            _ => Verdict::Keep,
        }
    }

    /// The topics of `all` left out entirely.
    pub fn left_out(&mut self, all: &[Topic]) -> Vec<&'static str> {
        all.iter()
            .filter(|t| !self.rule(t.name).selected)
            .map(|t| t.name)
            .collect()
    }

    /// The `momac.selection` metadata record: the rules as given, and the topics left out.
    pub fn metadata(&mut self) -> BTreeMap<String, String> {
        let join = |v: &[(Pattern, String)]| {
            v.iter()
                .map(|(_, g)| g.as_str())
                .collect::<Vec<_>>()
                .join(" ")
        };
        let mut m = BTreeMap::new();
        m.insert(
            "topics".into(),
            if self.include.is_empty() {
                "*".into()
            } else {
                join(&self.include)
            },
        );
        m.insert("exclude".into(), join(&self.exclude));
        m.insert(
            "max_hz".into(),
            self.rates
                .iter()
                .map(|r| r.text.as_str())
                .collect::<Vec<_>>()
                .join(" "),
        );
        m.insert("left_out".into(), self.left_out(&topics::ALL).join(" "));
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn strings(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| (*s).to_owned()).collect()
    }

    #[test]
    fn globs_select_and_exclude_topics_and_the_account_is_always_kept() {
        let mut s = Selection::parse(
            &strings(&["/camera/*", "/control/*"]),
            &strings(&["*/right/*"]),
            &[],
        )
        .unwrap();
        assert_eq!(s.admit(topics::LEFT_IMAGE.name, 0), Verdict::Keep);
        assert_eq!(s.admit(topics::RIGHT_IMAGE.name, 0), Verdict::Filtered);
        assert_eq!(s.admit(topics::STEREO_FRAME.name, 0), Verdict::Filtered);
        assert_eq!(s.admit(topics::MISSED.name, 0), Verdict::Keep);
        let left_out = s.left_out(&topics::ALL);
        assert!(left_out.contains(&topics::RIGHT_IMAGE.name));
        assert!(!left_out.contains(&topics::LEFT_IMAGE.name));
        assert!(!left_out.contains(&topics::MISSED.name));
        let meta = s.metadata();
        assert_eq!(meta["topics"], "/camera/* /control/*");
        assert_eq!(meta["exclude"], "*/right/*");
        assert!(meta["left_out"].contains("/camera/right/image"));
        let mut all = Selection::all();
        assert!(all.left_out(&topics::ALL).is_empty());
        assert_eq!(all.metadata()["topics"], "*");
    }

    #[test]
    fn a_maximum_rate_keeps_every_nth_message_of_a_jittery_stream_without_bursts() {
        let mut s = Selection::parse(&[], &[], &strings(&["/camera/*=10"])).unwrap();
        // 30 fps with ±1 ms of jitter: every third frame is kept, 10 a second.
        let mut rng = 7u64;
        let mut kept = 0;
        for n in 0..300u64 {
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let jitter_ns = (rng >> 33) % (2 * MS);
            let t = 1_000 * MS + n * 33_333_333 + jitter_ns;
            let l = s.admit(topics::LEFT_IMAGE.name, t);
            let r = s.admit(topics::RIGHT_IMAGE.name, t);
            assert_eq!(l, r, "both cameras of a frame alike");
            kept += usize::from(l == Verdict::Keep);
            assert_eq!(
                s.admit(topics::STEREO_FRAME.name, t),
                Verdict::Keep,
                "not limited"
            );
        }
        assert!((99..=101).contains(&kept), "{kept} of 300 kept at 10 Hz");
        // After a 2 s pause: one message, not a burst of the 20 periods missed.
        let t = 1_000 * MS + 12_000 * MS;
        assert_eq!(s.admit(topics::LEFT_IMAGE.name, t), Verdict::Keep);
        assert_eq!(s.admit(topics::LEFT_IMAGE.name, t + MS), Verdict::Filtered);
        assert_eq!(s.peek(topics::LEFT_IMAGE.name, t + 100 * MS), Verdict::Keep);
        assert_eq!(
            s.peek(topics::LEFT_IMAGE.name, t + 100 * MS),
            Verdict::Keep,
            "peek keeps no state"
        );
    }

    #[test]
    fn bad_values_name_the_flag_and_why() {
        let err = |i: &[&str], e: &[&str], r: &[&str]| {
            Selection::parse(&strings(i), &strings(e), &strings(r))
                .unwrap_err()
                .to_string()
        };
        let e = err(&["/camra/*"], &[], &[]);
        assert!(
            e.starts_with("--topics `/camra/*`: matches no topic"),
            "{e}"
        );
        assert!(e.contains("/camera/left/image"), "lists the topics: {e}");
        assert!(err(&[], &["[oops"], &[]).contains("--exclude `[oops`: not a glob"));
        assert!(err(&[], &[], &["/camera/*"]).contains("expected GLOB=HZ"));
        assert!(err(&[], &[], &["/camera/*=fast"]).contains("not a number"));
        assert!(err(&[], &[], &["/camera/*=0"]).contains("positive"));
        assert!(err(&[], &[], &["/camera/*=-3"]).contains("positive"));
        assert!(
            err(&[], &[], &["/nothing/*=3"]).contains("--max-hz `/nothing/*`: matches no topic")
        );
    }
}
