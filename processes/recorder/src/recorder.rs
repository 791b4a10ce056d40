//! The reading side of the recorder without shared memory: samples in, records handed to the
//! writer thread, what could not be written counted as missed, and the period's account.

use anyhow::{Result, bail};
use momac_recording_file::sink::{Sink, SinkRefused, SinkSummary};
use momac_recording_file::writer::ChannelId;
use momac_recording_schema::json::MissedJson;
use momac_recording_schema::tap::{self, Encoded, Recordable, Tap};
use momac_recording_schema::topics;
use momac_types::msg::{RecorderProgress, StereoFrameHeader};
use tracing::warn;

use crate::selection::{Selection, Verdict};

/// The tap, the selection, the writer thread's queue, and the miss account reported so far.
#[derive(Debug)]
pub struct Recorder {
    tap: Tap,
    sink: Sink,
    selection: Selection,
    batch: Vec<Encoded>,
    warned_full: bool,
    advised_flatten: bool,
    reported_missed: u64,
}

/// What [`Recorder::finish`] leaves.
#[derive(Debug)]
pub struct Finished {
    /// Misses since the last period's report (for the process's `dropped` count).
    pub unreported_missed: u64,
    /// Per channel: recorded and missed.
    pub missed: MissedJson,
    /// What the writer thread wrote.
    pub summary: SinkSummary,
}

impl Recorder {
    /// Records what `selection` keeps through `tap` into `sink`.
    pub fn new(tap: Tap, sink: Sink, selection: Selection) -> Self {
        Self {
            tap,
            sink,
            selection,
            batch: Vec::new(),
            warned_full: false,
            advised_flatten: false,
            reported_missed: 0,
        }
    }

    /// Hands one record to the writer thread, if the selection keeps it (what it leaves out
    /// is counted as filtered, not missed). A full queue (the disk is behind) counts it as
    /// missed, logged once; so does a stopped writer (no disk space: logged when it stops);
    /// the pipeline never waits for the disk. `frame_seq`: the stereo frame the record belongs
    /// to, 0 for a state message.
    ///
    /// # Errors
    ///
    /// The writer thread stopped on an error.
    pub fn write(&mut self, e: Encoded, frame_seq: u64) -> Result<()> {
        if self.selection.admit(e.topic.name, e.log_time_ns) == Verdict::Filtered {
            self.tap.filtered(e.topic.name, 1);
            return Ok(());
        }
        let ch = ChannelId(tap::channel_index(&e.topic));
        match self.sink.try_write(
            ch,
            e.sequence,
            e.log_time_ns,
            e.publish_time_ns,
            frame_seq,
            e.data,
        ) {
            Ok(()) => Ok(()),
            Err(SinkRefused::Stopped) => {
                self.tap.not_written(e.topic.name, 1);
                Ok(())
            }
            Err(SinkRefused::Full) => {
                self.tap.not_written(e.topic.name, 1);
                if !self.warned_full {
                    self.warned_full = true;
                    warn!(
                        "recorder: the disk is behind ({} MB queued): messages are counted as missed until it catches up (logged once)",
                        self.sink.queued_bytes() >> 20
                    );
                }
                Ok(())
            }
            Err(SinkRefused::Failed) => bail!("recorder: the writer thread stopped on an error"),
        }
    }

    /// A state message read at monotonic `now_ns`: its records wait for [`Recorder::write_batch`].
    pub fn message<M: Recordable + 'static>(&mut self, m: &M, now_ns: u64) {
        self.tap.message(m, now_ns, &mut self.batch);
    }

    /// Writes the records of the messages read since the last call.
    ///
    /// # Errors
    ///
    /// As [`Recorder::write`].
    pub fn write_batch(&mut self) -> Result<()> {
        let mut batch = std::mem::take(&mut self.batch);
        let result = batch.drain(..).try_for_each(|e| self.write(e, 0));
        self.batch = batch;
        self.sink.send();
        result
    }

    /// A stereo frame read at monotonic `now_ns`: its two images and header.
    ///
    /// # Errors
    ///
    /// As [`Recorder::write`].
    pub fn frame(
        &mut self,
        header: &StereoFrameHeader,
        left: &[u8],
        right: &[u8],
        now_ns: u64,
    ) -> Result<()> {
        // An image the selection leaves out is not even encoded.
        let log_ns = self.tap.clock().epoch_ns(now_ns);
        let mut buffers = [None, None];
        for (buf, topic) in buffers
            .iter_mut()
            .zip([topics::LEFT_IMAGE, topics::RIGHT_IMAGE])
        {
            if self.selection.peek(topic.name, log_ns) == Verdict::Keep {
                *buf = Some(self.sink.buffer());
            } else {
                self.selection.admit(topic.name, log_ns);
                self.tap.filtered(topic.name, 1);
            }
        }
        let frame_seq = header.trace.frame_seq;
        for e in self.tap.frame_into(header, left, right, now_ns, buffers) {
            self.write(e, frame_seq)?;
        }
        if !self.advised_flatten
            && let Some(advice) = self.tap.flatten_advice()
        {
            self.advised_flatten = true;
            warn!("recorder: {advice} (said once)");
        }
        self.sink.send();
        Ok(())
    }

    /// Asks the writer thread to flush.
    pub fn flush(&mut self) {
        self.sink.flush();
    }

    /// Writes `/recorder/missed` now (at monotonic `now_ns`), e.g. to say why the recorder
    /// stops writing before it does.
    ///
    /// # Errors
    ///
    /// As [`Recorder::write`].
    pub fn write_missed(&mut self, now_ns: u64) -> Result<()> {
        let e = self.tap.missed_report(now_ns);
        self.write(e, 0)?;
        self.sink.send();
        Ok(())
    }

    /// Why no file is written (`None`: writing again), said in every `/recorder/missed`.
    pub fn set_stopped(&mut self, why: Option<String>) {
        self.tap.set_stopped(why);
    }

    /// The recorder's progress at monotonic `now_ns` (`last_frame_seq` is the writer's: the
    /// caller sets it).
    pub fn progress(&self, now_ns: u64) -> RecorderProgress {
        let missed = self.tap.missed();
        RecorderProgress {
            stamp_ns: now_ns,
            frames: missed.recorded(topics::STEREO_FRAME.name),
            frames_missed: missed.missed(topics::STEREO_FRAME.name),
            ..RecorderProgress::default()
        }
    }

    /// The writer thread's queue and black box.
    pub fn sink(&mut self) -> &mut Sink {
        &mut self.sink
    }

    /// Counts what the writer dropped while no file was open as missed.
    fn harvest_lost(&mut self) {
        for (channel, n) in self.sink.take_lost() {
            if let Some(t) = topics::ALL.get(channel) {
                self.tap.not_written(t.name, n);
            }
        }
    }

    /// The period's account at monotonic `now_ns`: when more was missed since the last
    /// report, logs it, writes `/recorder/missed` and returns how many more (the process
    /// counts them as dropped, beside every other process's losses).
    ///
    /// # Errors
    ///
    /// As [`Recorder::write`].
    pub fn report_period(&mut self, now_ns: u64) -> Result<Option<u64>> {
        self.harvest_lost();
        let missed = self.tap.missed().total_missed();
        if missed == self.reported_missed {
            return Ok(None);
        }
        let new = missed - self.reported_missed;
        warn!("recorder: missed {missed} messages so far ({new} this period)");
        self.reported_missed = missed;
        self.write_missed(now_ns)?;
        Ok(Some(new))
    }

    /// Writes the final `/recorder/missed` at monotonic `now_ns`, finishes the file and says
    /// what was recorded and missed.
    ///
    /// # Errors
    ///
    /// As [`Recorder::write`], or the writer's error finishing the file.
    pub fn finish(mut self, now_ns: u64) -> Result<Finished> {
        self.harvest_lost();
        let e = self.tap.missed_report(now_ns);
        self.write(e, 0)?;
        let unreported_missed = self.tap.missed().total_missed() - self.reported_missed;
        let missed = self.tap.missed().report(0);
        let summary = self.sink.finish()?;
        Ok(Finished {
            unreported_missed,
            missed,
            summary,
        })
    }
}

impl momac_recorder::channels::TapSink for Recorder {
    fn frame(&mut self, sample: &momac_harness::FrameSample, now_ns: u64) -> Result<()> {
        Recorder::frame(self, sample.header(), sample.left(), sample.right(), now_ns)
    }

    fn message<M: Recordable + momac_types::msg::Message + 'static>(&mut self, m: &M, now_ns: u64) {
        Recorder::message(self, m, now_ns);
    }

    fn batch_done(&mut self) -> Result<()> {
        self.write_batch()
    }
}

#[cfg(test)]
mod tests {
    use momac_recording_file::Session;
    use momac_recording_file::store::{Continuous, Store};
    use momac_recording_file::writer::{Recording, WriterOptions};
    use momac_recording_schema::clock::EpochClock;
    use momac_recording_schema::topics;
    use momac_types::config::{Config, ConfigPaths};
    use momac_types::msg::{Heartbeat, Trace};

    use super::*;

    fn recorder(dir: &std::path::Path, queue_bytes: u64) -> Recorder {
        let config_dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config");
        let config = Config::load(&ConfigPaths::in_dir(config_dir)).expect("config/ loads");
        let recording =
            Recording::create(WriterOptions::new(dir), tap::channel_specs(), Vec::new()).unwrap();
        Recorder::new(
            Tap::new(EpochClock::from_pair(0, 0), &config, 50_000_000),
            Sink::start(
                Store::Continuous(Box::new(Continuous::new(recording, 0))),
                queue_bytes,
                ChannelId(tap::channel_index(&topics::STEREO_FRAME)),
                Box::new(|_| {}),
            ),
            Selection::all(),
        )
    }

    fn heartbeat(seq: u32) -> Heartbeat {
        Heartbeat {
            trace: Trace {
                publish_seq: seq,
                publisher_pid: 9,
                ..Trace::default()
            },
            ..Heartbeat::default()
        }
    }

    #[test]
    fn gaps_are_reported_once_per_change_and_everything_read_is_written() {
        let dir = tempfile::tempdir().unwrap();
        let mut rec = recorder(dir.path(), 64 << 20);
        let header = StereoFrameHeader::mono8(1, 10, 4, 2);
        rec.frame(&header, &[1; 8], &[2; 8], 20).unwrap();
        for seq in [1, 2, 5] {
            rec.message(&heartbeat(seq), 30);
        }
        rec.write_batch().unwrap();
        assert_eq!(rec.report_period(40).unwrap(), Some(2), "3 and 4 missed");
        assert_eq!(rec.report_period(50).unwrap(), None, "nothing new");
        rec.message(&heartbeat(7), 60);
        rec.write_batch().unwrap();
        let done = rec.finish(70).unwrap();
        assert_eq!(done.unreported_missed, 1, "6, after the last period");
        let hb = done
            .missed
            .missed
            .iter()
            .find(|m| m.topic == topics::HEARTBEAT.name)
            .unwrap();
        assert_eq!((hb.recorded, hb.missed), (4, 3));
        let counts = Session::open(dir.path()).unwrap().counts().unwrap();
        assert_eq!(counts[topics::HEARTBEAT.name], 4);
        assert_eq!(counts[topics::LEFT_IMAGE.name], 1);
        assert_eq!(counts[topics::STEREO_FRAME.name], 1);
        assert_eq!(
            counts[topics::MISSED.name],
            2,
            "one per change, one at the end"
        );
    }

    #[test]
    fn a_full_queue_counts_the_records_as_missed() {
        let dir = tempfile::tempdir().unwrap();
        // A queue smaller than one image: every image is refused, the header fits.
        let mut rec = recorder(dir.path(), 2048);
        let header = StereoFrameHeader::mono8(1, 10, 64, 64);
        rec.frame(&header, &[1; 4096], &[2; 4096], 20).unwrap();
        assert_eq!(rec.report_period(30).unwrap(), Some(2));
        let done = rec.finish(40).unwrap();
        let missed = |topic: &str| {
            done.missed
                .missed
                .iter()
                .find(|m| m.topic == topic)
                .map(|m| (m.recorded, m.missed))
        };
        assert_eq!(missed(topics::LEFT_IMAGE.name), Some((0, 1)));
        assert_eq!(missed(topics::RIGHT_IMAGE.name), Some((0, 1)));
        assert_eq!(
            missed(topics::STEREO_FRAME.name),
            Some((1, 0)),
            "the header fits"
        );
        assert_eq!(done.unreported_missed, 0);
    }
}
