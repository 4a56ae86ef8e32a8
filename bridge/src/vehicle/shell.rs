//! The vehicle's side of the sockets: peers per link, frames packed into datagrams per link and
//! recipients, signing of what goes out, the simulated faults on the way out, the telemetry log.

use std::collections::{BinaryHeap, HashMap};
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, Message};

use super::Links;
use crate::BridgeError;
use crate::autopilot::Autopilot;
use crate::link::codec;
use crate::link::faults::{Direction, FaultState};
use crate::link::signing::Signing;
use crate::link::{Dest, Out};

/// A datagram held back by the simulated link faults.
pub(super) struct Delayed<T> {
    pub(super) due: Instant,
    pub(super) seq: u64,
    pub(super) link: usize,
    pub(super) meta: T,
    pub(super) data: Vec<u8>,
}

impl<T> PartialEq for Delayed<T> {
    fn eq(&self, other: &Self) -> bool {
        (self.due, self.seq) == (other.due, other.seq)
    }
}
impl<T> Eq for Delayed<T> {}
impl<T> PartialOrd for Delayed<T> {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl<T> Ord for Delayed<T> {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        // Earliest first in a max-heap.
        (other.due, other.seq).cmp(&(self.due, self.seq))
    }
}

pub(super) struct TlogWriter {
    pub(super) out: std::io::BufWriter<std::fs::File>,
    last_flush: Instant,
}

impl TlogWriter {
    pub(super) fn open(path: &PathBuf) -> Result<Self, BridgeError> {
        let f = std::fs::File::create(path).map_err(|e| BridgeError::Io {
            context: format!("creating the telemetry log {}", path.display()),
            source: e,
        })?;
        Ok(Self {
            out: std::io::BufWriter::new(f),
            last_flush: Instant::now(),
        })
    }

    /// One record: 8-byte big-endian microseconds since the UNIX epoch, then the frame.
    pub(super) fn write(&mut self, frame: &[u8]) {
        let us = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() as u64);
        let ok = self
            .out
            .write_all(&us.to_be_bytes())
            .and_then(|_| self.out.write_all(frame));
        if ok.is_err() {
            tracing::warn!("telemetry log write failed");
        }
        if self.last_flush.elapsed() > Duration::from_secs(1) {
            let _ = self.out.flush();
            self.last_flush = Instant::now();
        }
    }
}

/// The largest datagram the vehicle sends: frames bound for the same peers are packed into datagrams
/// of at most this many bytes (a loopback or Ethernet MTU holds it), as MAVLink over UDP allows.
pub const MAX_DATAGRAM: usize = 1400;

/// How long (wall time) the telemetry bound for the whole offboard link may wait in its datagram for
/// more frames, in real time: its streams (PX4's onboard rates, about 26 kB/s) then go out in full
/// datagrams, about 20 a second instead of one per controller tick, so that a client's
/// socket buffer (208 KiB on Linux by default, which counts about 2.3 kB per datagram) holds about
/// 4.5 s of them: a client that stops reading for a while still finds its COMMAND_ACK. Answers to
/// one peer go out at once (with what was held before them), and lockstep sends every step's
/// telemetry at once (the client waits for it). The GCS link's streams (a tenth of it, in about 20
/// datagrams a second) are not held.
pub const TELEMETRY_HOLD: Duration = Duration::from_millis(50);

/// Who a queued datagram goes to on its link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Recipients {
    /// The link's remote address and every live peer.
    Link,
    /// One peer (the sender of the message being answered).
    One(SocketAddr),
}

pub(super) struct Shell {
    pub(super) links: Links,
    pub(super) peers: [HashMap<SocketAddr, Instant>; 2],
    pub(super) tlog: Option<TlogWriter>,
    pub(super) peer_timeout: Duration,
    pub(super) buf: Vec<u8>,
    /// Frames queued per link, all for the same recipients, sent as one datagram by [`Shell::send_due`].
    pub(super) queued: [(Recipients, Vec<u8>); 2],
    /// When the first frame of each link's queued datagram was queued.
    pub(super) queued_since: [Option<Instant>; 2],
    /// How long telemetry for a whole link may wait for more frames, per link ([`TELEMETRY_HOLD`]
    /// on the offboard link in real time; `None`: sent at the end of each flush, as lockstep needs).
    pub(super) hold: [Option<Duration>; 2],
    pub(super) signing: Signing,
    pub(super) faults: FaultState,
    /// Whether outgoing datagrams meet the faults (real time only).
    pub(super) fault_out: bool,
    pub(super) outbox: BinaryHeap<Delayed<Recipients>>,
    pub(super) fault_seq: u64,
}

impl Shell {
    pub(super) fn targets(&self, link: usize) -> Vec<SocketAddr> {
        let mut t = vec![self.links.remotes[link]];
        for (addr, seen) in &self.peers[link] {
            if seen.elapsed() <= self.peer_timeout && !t.contains(addr) {
                t.push(*addr);
            }
        }
        t
    }

    pub(super) async fn send_bytes(&mut self, link: usize, to: Recipients, bytes: &[u8]) {
        let targets = match to {
            Recipients::Link => self.targets(link),
            Recipients::One(addr) => vec![addr],
        };
        for addr in targets {
            // Nobody listening (ICMP port unreachable) is normal before a client starts.
            let _ = self.links.sockets[link].send_to(bytes, addr).await;
        }
    }

    /// Sends what is queued on `link` (through the simulated faults, if any).
    pub(super) async fn send_link(&mut self, link: usize) {
        if self.queued[link].1.is_empty() {
            return;
        }
        self.queued_since[link] = None;
        let (to, bytes) = std::mem::replace(&mut self.queued[link], (Recipients::Link, Vec::new()));
        if self.fault_out {
            let now = Instant::now();
            for d in self.faults.fate(link, Direction::Out) {
                self.fault_seq += 1;
                self.outbox.push(Delayed {
                    due: now + Duration::from_secs_f64(d),
                    seq: self.fault_seq,
                    link,
                    meta: to,
                    data: bytes.clone(),
                });
            }
        } else {
            self.send_bytes(link, to, &bytes).await;
        }
        let mut bytes = bytes;
        bytes.clear();
        self.queued[link].1 = bytes;
    }

    /// Sends what is due: an answer to one peer, telemetry that waited [`Shell::hold`], everything
    /// without a hold.
    pub(super) async fn send_due(&mut self) {
        for link in 0..2 {
            let due = match self.hold[link] {
                None => true,
                Some(hold) => {
                    self.queued[link].0 != Recipients::Link
                        || self.queued_since[link].is_some_and(|t| t.elapsed() >= hold)
                }
            };
            if due {
                self.send_link(link).await;
            }
        }
    }

    /// Queues one encoded frame for `to` on `link`; a datagram goes out when the recipients change or
    /// the frame would not fit.
    pub(super) async fn queue(&mut self, link: usize, to: Recipients, frame: &[u8]) {
        let (q_to, q) = &self.queued[link];
        if !q.is_empty() && (*q_to != to || q.len() + frame.len() > MAX_DATAGRAM) {
            self.send_link(link).await;
        }
        self.queued[link].0 = to;
        if self.queued[link].1.is_empty() {
            self.queued_since[link] = Some(Instant::now());
        }
        self.queued[link].1.extend_from_slice(frame);
    }

    /// Encodes and sends `out` (packed into as few datagrams as possible); `reply_to` is the sender
    /// of the datagram being answered, if any, for [`Dest::Reply`].
    pub(super) async fn flush(
        &mut self,
        ap: &mut Autopilot,
        out: &mut Vec<Out>,
        reply_to: Option<SocketAddr>,
    ) {
        for o in out.drain(..) {
            self.buf.clear();
            codec::encode(ap.next_header(), &o.msg, &mut self.buf);
            if self.signing.active() {
                let extra = MavMessage::extra_crc(o.msg.message_id());
                self.signing.sign(&mut self.buf, extra);
            }
            let bytes = std::mem::take(&mut self.buf);
            if let Some(t) = &mut self.tlog {
                t.write(&bytes);
            }
            match o.to {
                Dest::All => {
                    self.queue(0, Recipients::Link, &bytes).await;
                    self.queue(1, Recipients::Link, &bytes).await;
                }
                Dest::Link(l) => self.queue(l as usize, Recipients::Link, &bytes).await,
                Dest::Reply(l) => {
                    let to = reply_to.map_or(Recipients::Link, Recipients::One);
                    self.queue(l as usize, to, &bytes).await;
                }
            }
            self.buf = bytes;
        }
        self.send_due().await;
    }

    pub(super) async fn send_unsupported_ack(
        &mut self,
        ap: &mut Autopilot,
        link: usize,
        cmd: u16,
        to: MavHeader,
        reply_to: SocketAddr,
    ) {
        let mut bytes = Vec::new();
        codec::encode_unsupported_ack(ap.next_header(), cmd, &to, &mut bytes);
        if self.signing.active() {
            self.signing.sign(&mut bytes, MavMessage::extra_crc(77));
        }
        if let Some(t) = &mut self.tlog {
            t.write(&bytes);
        }
        self.send_bytes(link, Recipients::One(reply_to), &bytes)
            .await;
    }
}
