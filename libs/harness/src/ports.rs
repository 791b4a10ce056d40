//! Typed publish-subscribe ports with their wake-up events.
//!
//! Every channel is two iceoryx2 services: the publish-subscribe service `CHANNEL.service` that
//! carries the samples, and the event service `CHANNEL.event` whose notification wakes the
//! subscribers' event loops (a publisher sends, then notifies). Both ends open-or-create both
//! services with the *same* settings, all taken from `CHANNEL.qos`, so whichever process starts
//! first creates them and the order of start does not matter.
//!
//! Ports of `ipc::Service` are `!Send`: create them on the thread that uses them.

use std::cell::Cell;
use std::fmt::Debug;
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow, bail};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::builder::publish_subscribe::Builder as PubSubBuilder;
use momac_types::msg::{self, Channel, ChannelQos, Message, StereoFrameHeader};

use crate::stats::Stats;

/// Bytes of the largest stereo frame payload a frame publisher accepts by default: two mono8
/// 640×480 images.
pub const FRAME_MAX_PAYLOAD_BYTES: usize = 2 * 640 * 480;

/// How long a publisher that has just sent stays open when dropped. iceoryx2 removes a dropped
/// publisher's data segment, and with it the samples its subscribers have not read yet: the
/// last command before a stop, the final stats of a process that shuts down. 50 ms is many
/// wake-ups of any reader (the recorder reads within a millisecond), and only a publisher that
/// sent in the last 50 ms waits at all.
pub const PUBLISHER_LINGER: Duration = Duration::from_millis(50);

/// The publisher's side of [`momac_types::msg::Trace::publish_seq`]: its own count of samples
/// sent, and when it last sent (for [`PUBLISHER_LINGER`]).
#[derive(Debug)]
struct PublishCount {
    sent: Cell<u32>,
    pid: u32,
    last_send: Cell<Option<Instant>>,
}

impl PublishCount {
    fn new() -> Self {
        Self {
            sent: Cell::new(0),
            pid: std::process::id(),
            last_send: Cell::new(None),
        }
    }

    /// Stamps the next publish sequence and this process's pid into `trace`.
    fn stamp(&self, trace: &mut msg::Trace) {
        let seq = self.sent.get().wrapping_add(1);
        self.sent.set(seq);
        trace.publish_seq = seq;
        trace.publisher_pid = self.pid;
    }

    /// A sample went out (after [`PublishCount::stamp`]).
    fn sent(&self) {
        self.last_send.set(Some(Instant::now()));
    }

    /// Blocks for what is left of [`PUBLISHER_LINGER`] since the last send.
    fn linger(&self) {
        if let Some(t) = self.last_send.get() {
            let since = t.elapsed();
            if since < PUBLISHER_LINGER {
                std::thread::sleep(PUBLISHER_LINGER - since);
            }
        }
    }
}

pub(crate) fn service_name(name: &str) -> Result<ServiceName> {
    name.try_into()
        .map_err(|e| anyhow!("{name:?} is not a valid iceoryx2 service name ({e:?})"))
}

fn apply_qos<P: Debug + IceoryxSend + ?Sized, H: Debug + ZeroCopySend>(
    b: PubSubBuilder<P, H, ipc::Service>,
    q: &ChannelQos,
) -> PubSubBuilder<P, H, ipc::Service> {
    b.history_size(q.history_size)
        .subscriber_max_buffer_size(q.subscriber_max_buffer_size)
        .subscriber_max_borrowed_samples(q.subscriber_max_borrowed_samples)
        .max_subscribers(q.max_subscribers)
        .max_publishers(q.max_publishers)
        .enable_safe_overflow(q.enable_safe_overflow)
}

/// The wake-up event service of a channel: one notifier per publisher, one listener per
/// subscriber.
fn event_service(
    node: &Node<ipc::Service>,
    ch: &Channel,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>> {
    node.service_builder(&service_name(ch.event)?)
        .event()
        .max_notifiers(ch.qos.max_publishers)
        .max_listeners(ch.qos.max_subscribers)
        .open_or_create()
        .map_err(|e| anyhow!("{}: opening event service: {e:?}", ch.event))
}

type EventFactory = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// The channel's event service and a notifier on it: how a publisher wakes its subscribers.
fn wake_notifier(
    node: &Node<ipc::Service>,
    ch: &Channel,
) -> Result<(EventFactory, Notifier<ipc::Service>)> {
    let event = event_service(node, ch)?;
    let notifier = event
        .notifier_builder()
        .create()
        .map_err(|e| anyhow!("{}: creating notifier: {e:?}", ch.event))?;
    Ok((event, notifier))
}

/// The subscriber side of a channel's wake-up: the listener its event loop waits on, and the
/// subscription's counters. Shared by [`Sub`] and [`FrameSub`], which implement [`Watchable`]
/// through it.
pub(crate) struct SubWake {
    listener: Listener<ipc::Service>,
    service: &'static str,
    stats: Stats,
    dropped: Cell<u64>,
    deadline_misses: Cell<u64>,
    _event: EventFactory,
}

impl SubWake {
    fn open(node: &Node<ipc::Service>, ch: &Channel, stats: Stats) -> Result<Self> {
        let event = event_service(node, ch)?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(|e| anyhow!("{}: creating listener: {e:?}", ch.event))?;
        Ok(Self {
            listener,
            service: ch.service,
            stats,
            dropped: Cell::new(0),
            deadline_misses: Cell::new(0),
            _event: event,
        })
    }

    /// Counts messages skipped as stale.
    fn skipped(&self, n: u64) {
        if n > 0 {
            self.dropped.set(self.dropped.get() + n);
            self.stats.count_dropped(n);
        }
    }
}

/// Implemented by the two subscription types, which hold a [`SubWake`], and by what wraps one
/// (the [`Tuner`](crate::Tuner)).
pub(crate) trait HasWake {
    fn wake(&self) -> &SubWake;
}

impl<T: HasWake> Watchable for T {
    fn listener(&self) -> &Listener<ipc::Service> {
        &self.wake().listener
    }
    fn note_deadline_miss(&self) {
        let d = &self.wake().deadline_misses;
        d.set(d.get() + 1);
    }
    fn service(&self) -> &'static str {
        self.wake().service
    }
}

/// Something an event loop can wait on: a subscription's wake-up listener. Implemented by
/// [`Sub`] and [`FrameSub`]; not meant to be implemented elsewhere.
pub trait Watchable {
    /// The listener whose fd becomes readable when a publisher notifies.
    #[doc(hidden)]
    fn listener(&self) -> &Listener<ipc::Service>;
    /// Called by the event loop when the subscription's deadline passed without a message.
    #[doc(hidden)]
    fn note_deadline_miss(&self);
    /// The channel's service name (for logs).
    fn service(&self) -> &'static str;
}

type MessageService<M> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, M, ()>;

/// Opens (or creates) `M`'s publish-subscribe service with its channel's QoS: both ends use
/// this, so the settings always match and start order does not matter.
fn open_message_service<M: Message + 'static>(
    node: &Node<ipc::Service>,
) -> Result<MessageService<M>> {
    let ch = M::CHANNEL;
    reject_frame_channel(&ch)?;
    apply_qos(
        node.service_builder(&service_name(ch.service)?)
            .publish_subscribe::<M>(),
        &ch.qos,
    )
    .open_or_create()
    .map_err(|e| anyhow!("{}: opening publish-subscribe service: {e:?}", ch.service))
}

/// A publisher of one message type on its channel.
pub struct Pub<M: Message + 'static> {
    publisher: Publisher<ipc::Service, M, ()>,
    notifier: Notifier<ipc::Service>,
    stats: Stats,
    counted: bool,
    count: PublishCount,
    service: iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, M, ()>,
    _event: iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
}

impl<M: Message + 'static> Drop for Pub<M> {
    fn drop(&mut self) {
        self.count.linger();
    }
}

impl<M: Message + 'static> Debug for Pub<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Pub({})", M::CHANNEL.service)
    }
}

fn reject_frame_channel(ch: &Channel) -> Result<()> {
    if ch.service == msg::frame::CHANNEL.service {
        bail!(
            "{}: stereo frames are a [u8] payload with a user header: use frame_publisher/frame_subscriber",
            ch.service
        );
    }
    Ok(())
}

impl<M: Message + 'static> Pub<M> {
    pub(crate) fn open(node: &Node<ipc::Service>, stats: Stats, counted: bool) -> Result<Self> {
        let ch = M::CHANNEL;
        let service = open_message_service::<M>(node)?;
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(ch.qos.publisher_max_loaned_samples)
            .create()
            .map_err(|e| anyhow!("{}: creating publisher: {e:?}", ch.service))?;
        let (event, notifier) = wake_notifier(node, &ch)?;
        Ok(Self {
            publisher,
            notifier,
            stats,
            counted,
            count: PublishCount::new(),
            service,
            _event: event,
        })
    }

    /// Subscribers on the channel now: whether anyone reads what is published here (a
    /// killed one's stays until iceoryx2's dead-node cleanup).
    pub fn subscriber_count(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Publishes a copy of `msg` (≤ 384 B, so copying into the loaned sample costs less than a
    /// cache miss) and wakes the subscribers. Returns how many subscribers received it.
    ///
    /// The copy's trace carries this publisher's next `publish_seq` and this process's pid
    /// (whatever `msg` held there, e.g. copied from its input, is replaced).
    pub fn publish(&self, msg: &M) -> Result<usize> {
        let mut m = *msg;
        self.publish_stamped(&mut m)
    }

    /// [`Pub::publish`] that leaves the stamped trace in `msg`: the caller keeps exactly what
    /// went out (the process's `last_stats`).
    pub fn publish_stamped(&self, msg: &mut M) -> Result<usize> {
        self.count.stamp(msg.trace_mut());
        let delivered = self
            .publisher
            .send_copy(*msg)
            .map_err(|e| anyhow!("{}: send: {e:?}", M::CHANNEL.service))?;
        self.count.sent();
        if self.counted {
            self.stats.count_published(1);
        }
        notify(&self.notifier, M::CHANNEL.event, &self.stats);
        Ok(delivered)
    }
}

fn notify(notifier: &Notifier<ipc::Service>, event: &str, stats: &Stats) {
    if let Err(e) = notifier.notify() {
        // The sample is delivered; only the wake-up failed (a listener died). Subscribers with a
        // deadline still notice, and the next notify retries.
        stats.count_error();
        tracing::warn!("{event}: notify failed: {e:?}");
    }
}

/// A subscription to one message type, with the listener its event loop waits on.
pub struct Sub<M: Message + 'static> {
    subscriber: Subscriber<ipc::Service, M, ()>,
    wake: SubWake,
    service: iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, M, ()>,
}

impl<M: Message + 'static> Debug for Sub<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Sub({})", M::CHANNEL.service)
    }
}

impl<M: Message + 'static> HasWake for Sub<M> {
    fn wake(&self) -> &SubWake {
        &self.wake
    }
}

impl<M: Message + 'static> Sub<M> {
    pub(crate) fn open(node: &Node<ipc::Service>, stats: Stats) -> Result<Self> {
        let ch = M::CHANNEL;
        let service = open_message_service::<M>(node)?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("{}: creating subscriber: {e:?}", ch.service))?;
        Ok(Self {
            subscriber,
            wake: SubWake::open(node, &ch, stats)?,
            service,
        })
    }

    fn receive(&self) -> Option<M> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => {
                self.wake.stats.count_in(1);
                Some(*sample.payload())
            }
            Ok(None) => None,
            Err(e) => {
                self.wake.stats.count_error();
                tracing::warn!("{}: receive: {e:?}", M::CHANNEL.service);
                None
            }
        }
    }

    /// Drains the queue and returns the newest message; the older ones are counted as dropped
    /// (stale). `None` when nothing arrived since the last call.
    pub fn latest(&self) -> Option<M> {
        let mut newest = None;
        let mut skipped = 0u64;
        while let Some(m) = self.receive() {
            if newest.replace(m).is_some() {
                skipped += 1;
            }
        }
        self.wake.skipped(skipped);
        newest
    }

    /// Hands every queued message to `f`, oldest first; returns how many.
    pub fn drain(&self, mut f: impl FnMut(&M)) -> usize {
        let mut n = 0;
        while let Some(m) = self.receive() {
            f(&m);
            n += 1;
        }
        n
    }

    /// Messages this subscription skipped as stale in [`Sub::latest`].
    pub fn dropped(&self) -> u64 {
        self.wake.dropped.get()
    }

    /// Deadlines this subscription missed.
    pub fn deadline_misses(&self) -> u64 {
        self.wake.deadline_misses.get()
    }

    /// Publishers on the channel now: whether anyone can send here at all. A process that
    /// exits removes its own; a killed one's stays until iceoryx2's dead-node cleanup (at
    /// the next start of any process).
    pub fn publisher_count(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    /// Subscribers on the channel now, this one included.
    pub fn subscriber_count(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }
}

type FrameService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    ipc::Service,
    [u8],
    StereoFrameHeader,
>;

fn open_frame_service(node: &Node<ipc::Service>) -> Result<FrameService> {
    let ch = msg::frame::CHANNEL;
    apply_qos(
        node.service_builder(&service_name(ch.service)?)
            .publish_subscribe::<[u8]>()
            .user_header::<StereoFrameHeader>(),
        &ch.qos,
    )
    .open_or_create()
    .map_err(|e| anyhow!("{}: opening publish-subscribe service: {e:?}", ch.service))
}

/// The stereo frame publisher: header as iceoryx2 user header, both images as the `[u8]`
/// payload, written in place into the loaned shared-memory sample (no frame copy).
pub struct FramePub {
    publisher: Publisher<ipc::Service, [u8], StereoFrameHeader>,
    notifier: Notifier<ipc::Service>,
    max_payload_bytes: usize,
    stats: Stats,
    count: PublishCount,
    _service: FrameService,
    _event: iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
}

impl Drop for FramePub {
    fn drop(&mut self) {
        self.count.linger();
    }
}

impl Debug for FramePub {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "FramePub(max {} B)", self.max_payload_bytes)
    }
}

impl FramePub {
    pub(crate) fn open(
        node: &Node<ipc::Service>,
        stats: Stats,
        max_payload_bytes: usize,
    ) -> Result<Self> {
        let ch = msg::frame::CHANNEL;
        let service = open_frame_service(node)?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(max_payload_bytes)
            .max_loaned_samples(ch.qos.publisher_max_loaned_samples)
            .create()
            .map_err(|e| anyhow!("{}: creating publisher: {e:?}", ch.service))?;
        let (event, notifier) = wake_notifier(node, &ch)?;
        Ok(Self {
            publisher,
            notifier,
            max_payload_bytes,
            stats,
            count: PublishCount::new(),
            _service: service,
            _event: event,
        })
    }

    /// Loans a sample sized for `header` (`header.payload_len()` bytes), lets `fill` write the
    /// left and right images straight into shared memory (and adjust the header, e.g. stamp the
    /// capture time), then sends it and wakes the subscribers. `fill`'s result is returned.
    ///
    /// The images hold whatever the sample last carried (an older frame, or zeros): `fill`
    /// must write every pixel it means to publish. Changing the header's size fields (width,
    /// height, stride) in `fill` is an error (the sample is not sent).
    pub fn publish_with<R>(
        &self,
        header: StereoFrameHeader,
        fill: impl FnOnce(&mut StereoFrameHeader, &mut [u8], &mut [u8]) -> R,
    ) -> Result<R> {
        self.publish_if(header, |h, l, r| Some(fill(h, l, r)))
            .map(|r| r.expect("fill always returns Some"))
    }

    /// [`FramePub::publish_with`] for a `fill` that may have nothing to send (the source ended
    /// or failed): `None` from `fill` returns the loan unsent and gives `Ok(None)`.
    ///
    /// The images hold whatever the sample last carried (an older frame, or zeros): `fill`
    /// must write every pixel it means to publish. Changing the header's size fields (width,
    /// height, stride) in `fill` is an error (the sample is not sent).
    pub fn publish_if<R>(
        &self,
        header: StereoFrameHeader,
        fill: impl FnOnce(&mut StereoFrameHeader, &mut [u8], &mut [u8]) -> Option<R>,
    ) -> Result<Option<R>> {
        let service = msg::frame::CHANNEL.service;
        let len = header.payload_len();
        if len > self.max_payload_bytes {
            bail!(
                "{service}: frame {}x{} (stride {}) needs {len} B, more than this publisher's {} B",
                header.width_px,
                header.height_px,
                header.stride_bytes,
                self.max_payload_bytes
            );
        }
        if header.stride_bytes < header.width_px {
            bail!(
                "{service}: stride {} B is shorter than a row of {} px",
                header.stride_bytes,
                header.width_px
            );
        }
        let mut sample = self
            .publisher
            .loan_slice_uninit(len)
            .map_err(|e| anyhow!("{service}: loan of {len} B: {e:?}"))?;
        let mut h = header;
        let result = {
            let payload = sample.payload_mut();
            // SAFETY: the slice lies in a POSIX shared-memory mapping that the kernel
            // zero-filled when it was created and that since then only ever held bytes (earlier
            // frames); every bit pattern is a valid `u8`, so viewing it as initialized `[u8]` is
            // sound. Pointer and length come from the live `&mut [MaybeUninit<u8>]`.
            let bytes: &mut [u8] = unsafe {
                std::slice::from_raw_parts_mut(payload.as_mut_ptr().cast::<u8>(), payload.len())
            };
            let (left, right) = bytes.split_at_mut(header.image_len());
            fill(&mut h, left, right)
        };
        let Some(result) = result else {
            // Nothing to send: the loan goes back to the pool unsent.
            return Ok(None);
        };
        if (h.width_px, h.height_px, h.stride_bytes)
            != (header.width_px, header.height_px, header.stride_bytes)
        {
            bail!(
                "{service}: fill changed the frame size ({}x{} stride {} → {}x{} stride {}); not sent",
                header.width_px,
                header.height_px,
                header.stride_bytes,
                h.width_px,
                h.height_px,
                h.stride_bytes
            );
        }
        self.count.stamp(&mut h.trace);
        *sample.user_header_mut() = h;
        // SAFETY: every byte of the payload is initialized (see above).
        let sample = unsafe { sample.assume_init() };
        sample
            .send()
            .map_err(|e| anyhow!("{service}: send: {e:?}"))?;
        self.count.sent();
        self.stats.count_published(1);
        notify(&self.notifier, msg::frame::CHANNEL.event, &self.stats);
        Ok(Some(result))
    }
}

/// A received stereo frame, read in place in shared memory (held until dropped: a frame
/// subscriber may hold only `FRAME_QOS.subscriber_max_borrowed_samples` = 1 at a time).
pub struct FrameSample {
    sample: Sample<ipc::Service, [u8], StereoFrameHeader>,
    image_len: usize,
}

impl Debug for FrameSample {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameSample")
            .field("header", self.header())
            .finish_non_exhaustive()
    }
}

impl FrameSample {
    /// The frame header.
    pub fn header(&self) -> &StereoFrameHeader {
        self.sample.user_header()
    }

    /// The left image, `stride × height` bytes.
    pub fn left(&self) -> &[u8] {
        &self.sample.payload()[..self.image_len]
    }

    /// The right image, `stride × height` bytes.
    pub fn right(&self) -> &[u8] {
        &self.sample.payload()[self.image_len..]
    }

    /// Both images, left then right, as the header's `split` expects them.
    pub fn payload(&self) -> &[u8] {
        self.sample.payload()
    }
}

/// The stereo frame subscription.
pub struct FrameSub {
    subscriber: Subscriber<ipc::Service, [u8], StereoFrameHeader>,
    wake: SubWake,
    service: FrameService,
}

impl Debug for FrameSub {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "FrameSub")
    }
}

impl HasWake for FrameSub {
    fn wake(&self) -> &SubWake {
        &self.wake
    }
}

impl FrameSub {
    pub(crate) fn open(node: &Node<ipc::Service>, stats: Stats) -> Result<Self> {
        let ch = msg::frame::CHANNEL;
        let service = open_frame_service(node)?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("{}: creating subscriber: {e:?}", ch.service))?;
        Ok(Self {
            subscriber,
            wake: SubWake::open(node, &ch, stats)?,
            service,
        })
    }

    /// The next frame in arrival order, checked against its header (a payload whose length the
    /// header does not announce is counted as an error and skipped).
    pub fn next(&self) -> Option<FrameSample> {
        loop {
            let sample = match self.subscriber.receive() {
                Ok(Some(s)) => s,
                Ok(None) => return None,
                Err(e) => {
                    self.wake.stats.count_error();
                    tracing::warn!(
                        "{}: receive: {e:?} (is an earlier FrameSample still held?)",
                        msg::frame::CHANNEL.service
                    );
                    return None;
                }
            };
            self.wake.stats.count_in(1);
            let h = *sample.user_header();
            if h.split(sample.payload()).is_none() {
                self.wake.stats.count_error();
                tracing::warn!(
                    "{}: frame {} announces {}x{} stride {} ({} B) but carries {} B; skipped",
                    msg::frame::CHANNEL.service,
                    h.sequence(),
                    h.width_px,
                    h.height_px,
                    h.stride_bytes,
                    h.payload_len(),
                    sample.payload().len()
                );
                continue;
            }
            return Some(FrameSample {
                image_len: h.image_len(),
                sample,
            });
        }
    }

    /// The newest frame; older queued frames are released unread and counted as dropped.
    /// Frames are borrowed one at a time, so an older one is released before the next is taken.
    pub fn latest(&self) -> Option<FrameSample> {
        let mut skipped = 0u64;
        let newest = loop {
            let Some(frame) = self.next() else {
                break None;
            };
            match self.subscriber.has_samples() {
                Ok(true) => skipped += 1,
                _ => break Some(frame),
            }
        };
        self.wake.skipped(skipped);
        newest
    }

    /// Frames skipped as stale in [`FrameSub::latest`].
    pub fn dropped(&self) -> u64 {
        self.wake.dropped.get()
    }

    /// Publishers on the frame channel now (see [`Sub::publisher_count`]).
    pub fn publisher_count(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    /// Subscribers on the frame channel now, this one included.
    pub fn subscriber_count(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Deadlines this subscription missed.
    pub fn deadline_misses(&self) -> u64 {
        self.wake.deadline_misses.get()
    }
}
