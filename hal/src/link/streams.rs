//! SET_MESSAGE_INTERVAL bookkeeping: ask the autopilot for the streams the
//! link needs, one at a time (COMMAND_ACK does not say which message it
//! answers), retrying until an ACK arrives. Pure: the link task does the I/O.

/// MAV_CMD_SET_MESSAGE_INTERVAL.
pub const CMD_SET_MESSAGE_INTERVAL: u16 = 511;

/// Message id and the interval we ask for.
pub const WANTED: [(u32, u32); 5] = [
    (30, 50_000),   // ATTITUDE, 20 Hz
    (32, 100_000),  // LOCAL_POSITION_NED, 10 Hz
    (132, 100_000), // DISTANCE_SENSOR, 10 Hz
    (141, 100_000), // ALTITUDE, 10 Hz
    (33, 200_000),  // GLOBAL_POSITION_INT, 5 Hz
];

const RETRY_NS: u64 = 1_000_000_000;
const MAX_TRIES: u8 = 5;

/// Outcome per wanted stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    Pending,
    Accepted,
    /// The autopilot answered with this MAV_RESULT.
    Refused(u8),
    /// No ACK after every retry.
    NoAnswer,
}

/// A request to put on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Request {
    pub message_id: u32,
    pub interval_us: u32,
    /// 0 on the first send; COMMAND_LONG `confirmation` counts retries.
    pub confirmation: u8,
}

#[derive(Debug)]
pub struct Streams {
    outcome: [Outcome; WANTED.len()],
    current: usize,
    tries: u8,
    last_sent_ns: u64,
}

impl Default for Streams {
    fn default() -> Self {
        Self::new()
    }
}

impl Streams {
    pub fn new() -> Self {
        Self {
            outcome: [Outcome::Pending; WANTED.len()],
            current: 0,
            tries: 0,
            last_sent_ns: 0,
        }
    }

    /// Start over (a new or returning autopilot forgets our requests).
    pub fn reset(&mut self) {
        *self = Self::new();
    }

    /// The request to send now, if any.
    pub fn poll(&mut self, now_ns: u64) -> Option<Request> {
        while self.current < WANTED.len() {
            if self.tries == 0 || now_ns.saturating_sub(self.last_sent_ns) >= RETRY_NS {
                if self.tries >= MAX_TRIES {
                    self.outcome[self.current] = Outcome::NoAnswer;
                    self.advance();
                    continue;
                }
                let (message_id, interval_us) = WANTED[self.current];
                let confirmation = self.tries;
                self.tries += 1;
                self.last_sent_ns = now_ns;
                return Some(Request {
                    message_id,
                    interval_us,
                    confirmation,
                });
            }
            return None;
        }
        None
    }

    /// A COMMAND_ACK arrived. Returns true when it answered our request.
    pub fn on_ack(&mut self, command: u16, result: u8) -> bool {
        if command != CMD_SET_MESSAGE_INTERVAL || self.current >= WANTED.len() || self.tries == 0 {
            return false;
        }
        self.outcome[self.current] = match result {
            0 => Outcome::Accepted,
            // IN_PROGRESS: keep waiting for the final answer.
            5 => return true,
            r => Outcome::Refused(r),
        };
        self.advance();
        true
    }

    /// Resends so far beyond the first try of each request (for metrics).
    pub fn is_retry(req: &Request) -> bool {
        req.confirmation > 0
    }

    pub fn outcomes(&self) -> &[Outcome; WANTED.len()] {
        &self.outcome
    }

    pub fn done(&self) -> bool {
        self.current >= WANTED.len()
    }

    fn advance(&mut self) {
        self.current += 1;
        self.tries = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    #[test]
    fn asks_one_at_a_time_and_moves_on_ack() {
        let mut s = Streams::new();
        let r = s.poll(0).unwrap();
        assert_eq!((r.message_id, r.confirmation), (30, 0));
        assert_eq!(s.poll(S / 2), None, "waits for the ACK");
        assert!(s.on_ack(CMD_SET_MESSAGE_INTERVAL, 0));
        let r = s.poll(S / 2).unwrap();
        assert_eq!(r.message_id, 32);
        assert_eq!(s.outcomes()[0], Outcome::Accepted);
    }

    #[test]
    fn retries_then_gives_up() {
        let mut s = Streams::new();
        for i in 0..MAX_TRIES {
            let r = s.poll(u64::from(i) * S).unwrap();
            assert_eq!((r.message_id, r.confirmation), (30, i));
        }
        let r = s.poll(u64::from(MAX_TRIES) * S).unwrap();
        assert_eq!(r.message_id, 32, "moved on after {MAX_TRIES} tries");
        assert_eq!(s.outcomes()[0], Outcome::NoAnswer);
    }

    #[test]
    fn other_acks_are_ignored_and_refusals_recorded() {
        let mut s = Streams::new();
        assert!(!s.on_ack(CMD_SET_MESSAGE_INTERVAL, 0), "nothing asked yet");
        s.poll(0);
        assert!(!s.on_ack(400, 0));
        assert!(s.on_ack(CMD_SET_MESSAGE_INTERVAL, 5), "in progress");
        assert_eq!(s.outcomes()[0], Outcome::Pending);
        assert!(s.on_ack(CMD_SET_MESSAGE_INTERVAL, 3));
        assert_eq!(s.outcomes()[0], Outcome::Refused(3));
        for _ in 1..WANTED.len() {
            s.poll(0);
            s.on_ack(CMD_SET_MESSAGE_INTERVAL, 0);
        }
        assert!(s.done());
        assert_eq!(s.poll(10 * S), None);
        s.reset();
        assert!(!s.done());
    }
}
