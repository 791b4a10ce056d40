//! The serial line's speed. A pty moves bytes instantly; a 38400-baud line takes 260 µs per
//! byte (10 bits, 8N1, SPEC §9). So the simulated main controller takes bytes from `bridge`
//! only as fast as the line would have delivered them, and releases its own bytes only as fast
//! as the line would carry them: the latency figures in simulation include the time on the
//! wire, as on the robot.
//!
//! Each direction is a queue of bytes with the instant each one finishes arriving:
//! byte `k` finishes at `max(when it was offered, when byte k−1 finished) + byte_time`.

use std::collections::VecDeque;
use std::time::Duration;

/// One direction of the line: bytes offered at some instant come out at line rate.
#[derive(Debug, Clone)]
pub struct Direction {
    byte_ns: u64,
    queue: VecDeque<(u8, u64)>,
    /// When each offered chunk (a frame, as senders offer whole frames) finishes arriving.
    chunk_ends: VecDeque<u64>,
    last_done_ns: u64,
    capacity: usize,
    overflowed: u64,
}

impl Direction {
    /// A direction at `byte_time` per byte, holding at most `capacity` bytes in flight (a
    /// UART's buffer; more is dropped and counted, as an overrun would).
    pub fn new(byte_time: Duration, capacity: usize) -> Self {
        Self {
            byte_ns: byte_time.as_nanos() as u64,
            queue: VecDeque::with_capacity(capacity),
            chunk_ends: VecDeque::with_capacity(64),
            last_done_ns: 0,
            capacity,
            overflowed: 0,
        }
    }

    /// Bytes offered to the line at `now_ns`.
    pub fn offer(&mut self, bytes: &[u8], now_ns: u64) {
        for &b in bytes {
            if self.queue.len() == self.capacity {
                self.overflowed += 1;
                continue;
            }
            let done = self.last_done_ns.max(now_ns) + self.byte_ns;
            self.last_done_ns = done;
            self.queue.push_back((b, done));
        }
        if !bytes.is_empty() && self.chunk_ends.back() != Some(&self.last_done_ns) {
            self.chunk_ends.push_back(self.last_done_ns);
        }
    }

    /// Moves every byte that has finished arriving by `now_ns` into `out`; returns how many.
    pub fn deliver(&mut self, now_ns: u64, out: &mut Vec<u8>) -> usize {
        let mut n = 0;
        while let Some(&(b, done)) = self.queue.front() {
            if done > now_ns {
                break;
            }
            out.push(b);
            self.queue.pop_front();
            n += 1;
        }
        while self.chunk_ends.front().is_some_and(|&t| t <= now_ns) {
            self.chunk_ends.pop_front();
        }
        n
    }

    /// When the next offered chunk (the next frame) has finished arriving: the instant to
    /// wake its receiver.
    pub fn next_chunk_end_ns(&self) -> Option<u64> {
        self.chunk_ends.front().copied()
    }

    /// Puts bytes back at the front (the receiver could not take them); they keep their times.
    pub fn unread(&mut self, bytes: &[u8], now_ns: u64) {
        for &b in bytes.iter().rev() {
            self.queue.push_front((b, now_ns));
        }
    }

    /// When the next byte finishes arriving, if any is in flight.
    pub fn next_due_ns(&self) -> Option<u64> {
        self.queue.front().map(|&(_, t)| t)
    }

    /// When the last byte in flight finishes (the end of the current frame), if any.
    pub fn last_due_ns(&self) -> Option<u64> {
        self.queue.back().map(|&(_, t)| t)
    }

    /// Bytes in flight.
    pub fn in_flight(&self) -> usize {
        self.queue.len()
    }

    /// Bytes dropped because the buffer was full.
    pub fn overflowed(&self) -> u64 {
        self.overflowed
    }
}

/// Both directions of the line.
#[derive(Debug, Clone)]
pub struct Line {
    /// PC → robot.
    pub to_robot: Direction,
    /// Robot → PC.
    pub to_pc: Direction,
}

impl Line {
    /// A line at `baud`, 8N1 (10 bits a byte).
    pub fn new(baud: u32) -> Self {
        let byte_time = Duration::from_secs_f64(10.0 / f64::from(baud.max(1)));
        Self {
            to_robot: Direction::new(byte_time, 4096),
            to_pc: Direction::new(byte_time, 4096),
        }
    }

    /// The earliest instant either direction finishes a chunk (a frame).
    pub fn next_chunk_end_ns(&self) -> Option<u64> {
        match (
            self.to_robot.next_chunk_end_ns(),
            self.to_pc.next_chunk_end_ns(),
        ) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// The earliest instant either direction has a byte due.
    pub fn next_due_ns(&self) -> Option<u64> {
        match (self.to_robot.next_due_ns(), self.to_pc.next_due_ns()) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_takes_its_length_times_the_byte_time() {
        let mut line = Line::new(38_400);
        let frame = [7u8; 24];
        line.to_robot.offer(&frame, 1_000_000);
        // SPEC §9: a 24-byte frame takes 6.25 ms at 38400 baud.
        let end = line.to_robot.last_due_ns().unwrap();
        assert!(
            (end - 1_000_000).abs_diff(6_250_000) < 24,
            "{}",
            end - 1_000_000
        );
        let mut out = Vec::new();
        assert_eq!(line.to_robot.deliver(1_000_000 + 3_125_010, &mut out), 12);
        assert_eq!(line.to_robot.deliver(end - 1, &mut out), 11);
        assert_eq!(line.to_robot.deliver(end, &mut out), 1);
        assert_eq!(out, frame);
        assert_eq!(line.to_robot.next_due_ns(), None);
    }

    #[test]
    fn back_to_back_offers_queue_behind_each_other() {
        let mut d = Direction::new(Duration::from_micros(100), 16);
        d.offer(&[1, 2], 0);
        d.offer(&[3], 50_000); // offered while byte 1 is still on the wire
        assert_eq!(d.last_due_ns(), Some(300_000));
        d.offer(&[4], 1_000_000); // the line was idle: starts now
        assert_eq!(d.last_due_ns(), Some(1_100_000));
    }

    #[test]
    fn each_offered_chunk_has_its_end() {
        let mut d = Direction::new(Duration::from_micros(100), 64);
        d.offer(&[1, 2, 3], 0); // ends at 300 µs
        d.offer(&[4, 5], 0); // queued behind it: ends at 500 µs
        assert_eq!(d.next_chunk_end_ns(), Some(300_000));
        let mut out = Vec::new();
        d.deliver(300_000, &mut out);
        assert_eq!((out.len(), d.next_chunk_end_ns()), (3, Some(500_000)));
        d.deliver(500_000, &mut out);
        assert_eq!(d.next_chunk_end_ns(), None);
    }

    #[test]
    fn overrun_drops_and_counts() {
        let mut d = Direction::new(Duration::from_micros(100), 4);
        d.offer(&[0; 6], 0);
        assert_eq!((d.in_flight(), d.overflowed()), (4, 2));
    }
}
