//! The vehicle process: two UDP links (PX4 SITL's GCS and offboard links), the clock (real time, a
//! speed-up factor, or lockstep), the telemetry log, and the [`Autopilot`] behind them.
//!
//! Shaped like mini-redis's `server::run(listener, shutdown)`: [`bind`] takes the addresses (tests bind
//! port 0), [`run`] takes the bound links, the autopilot and a shutdown future.

use std::collections::{BinaryHeap, HashMap};
use std::future::Future;
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use mavlink::MavHeader;
use tokio::net::UdpSocket;
use tokio::time::MissedTickBehavior;

use crate::BridgeError;
use crate::autopilot::Autopilot;
use crate::link::codec::{self, Incoming, ParseStats};
use crate::link::faults::{Direction, FaultState, LinkFaults};
use crate::link::ports::{InstancePorts, PortError};
use crate::link::signing::{Signing, Verdict};
use crate::link::{Dest, LinkId, Out};
use mavlink::Message;
use mavlink::dialects::common::MavMessage;

/// One link: where it listens and where it sends first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkConfig {
    /// Local address the vehicle binds.
    pub local: SocketAddr,
    /// Remote address the vehicle sends to before anyone wrote to it (and keeps sending to).
    pub remote: SocketAddr,
}

impl LinkConfig {
    /// PX4 SITL's GCS link for `instance` ([`crate::link::ports`]): local 18570+N, remote 14550+N on `ip`.
    pub fn px4_gcs(ip: std::net::IpAddr, instance: u16) -> Result<Self, PortError> {
        let (local, remote) = InstancePorts::for_instance(instance)?.gcs(ip, ip);
        Ok(Self { local, remote })
    }

    /// PX4 SITL's offboard/API link for `instance` ([`crate::link::ports`]): local 14580+N, remote
    /// 14540+N on `ip`.
    pub fn px4_offboard(ip: std::net::IpAddr, instance: u16) -> Result<Self, PortError> {
        let (local, remote) = InstancePorts::for_instance(instance)?.offboard(ip, ip);
        Ok(Self { local, remote })
    }
}

/// How sim time relates to wall time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Clock {
    /// Sim time = wall time x `speedup`.
    RealTime {
        /// Speed-up factor (1 = real time).
        speedup: f64,
    },
    /// One agent period of sim time per SET_ATTITUDE_TARGET received.
    Lockstep {
        /// The step, s (a whole number of controller ticks).
        agent_period_s: f64,
    },
}

/// Settings of the vehicle process.
#[derive(Debug, Clone)]
pub struct VehicleConfig {
    /// The clock.
    pub clock: Clock,
    /// Telemetry log (.tlog) path.
    pub tlog: Option<PathBuf>,
    /// Stop after this much sim time, s.
    pub duration_s: Option<f64>,
    /// A peer that has not written for this long stops receiving the link's traffic, s.
    pub peer_timeout_s: f64,
    /// MAVLink 2 signing key (None: no signing until a SETUP_SIGNING on the GCS link).
    pub signing_key: Option<[u8; 32]>,
    /// Refuse frames not signed with the key (except RADIO_STATUS, ADSB_VEHICLE, COLLISION, and
    /// SETUP_SIGNING on the GCS link).
    pub require_signing: bool,
    /// Simulated link faults (off by default): see [`crate::link::faults`].
    pub faults: LinkFaults,
}

impl Default for VehicleConfig {
    fn default() -> Self {
        Self {
            clock: Clock::RealTime { speedup: 1.0 },
            tlog: None,
            duration_s: None,
            peer_timeout_s: 10.0,
            signing_key: None,
            require_signing: false,
            faults: LinkFaults::default(),
        }
    }
}

/// The two bound links.
pub struct Links {
    sockets: [UdpSocket; 2],
    remotes: [SocketAddr; 2],
}

impl Links {
    /// The local addresses actually bound (GCS, offboard).
    pub fn local_addrs(&self) -> Result<[SocketAddr; 2], BridgeError> {
        let a = |i: usize| {
            self.sockets[i].local_addr().map_err(|e| BridgeError::Io {
                context: "reading a local address".into(),
                source: e,
            })
        };
        Ok([a(0)?, a(1)?])
    }
}

/// Binds both links.
pub async fn bind(gcs: LinkConfig, offboard: LinkConfig) -> Result<Links, BridgeError> {
    let bind_one = |c: LinkConfig, name: &'static str| async move {
        UdpSocket::bind(c.local).await.map_err(|e| BridgeError::Io {
            context: format!("binding the {name} link on {}", c.local),
            source: e,
        })
    };
    Ok(Links {
        sockets: [
            bind_one(gcs, "GCS").await?,
            bind_one(offboard, "offboard").await?,
        ],
        remotes: [gcs.remote, offboard.remote],
    })
}

/// What a run saw.
#[derive(Debug, Clone, Default)]
pub struct RunSummary {
    /// Datagrams received.
    pub datagrams: u64,
    /// Frame statistics over all datagrams.
    pub frames: ParseStats,
    /// Setpoints applied in lockstep steps.
    pub lockstep_steps: u64,
    /// Real-time delay from a setpoint's arrival to the controller tick that applied it, s (at most
    /// the last 100,000).
    pub setpoint_delays_s: Vec<f64>,
    /// Sim time at the end, s.
    pub sim_time_s: f64,
    /// Frames refused by the signing check (unsigned while required, bad signature, replay).
    pub signing_rejected: u64,
    /// Datagrams (in lockstep: setpoints) the simulated link faults dropped.
    pub fault_lost: u64,
}

/// A datagram held back by the simulated link faults.
struct Delayed<T> {
    due: Instant,
    seq: u64,
    link: usize,
    meta: T,
    data: Vec<u8>,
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

struct TlogWriter {
    out: std::io::BufWriter<std::fs::File>,
    last_flush: Instant,
}

impl TlogWriter {
    fn open(path: &PathBuf) -> Result<Self, BridgeError> {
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
    fn write(&mut self, frame: &[u8]) {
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

/// Who a queued datagram goes to on its link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Recipients {
    /// The link's remote address and every live peer.
    Link,
    /// One peer (the sender of the message being answered).
    One(SocketAddr),
}

struct Shell {
    links: Links,
    peers: [HashMap<SocketAddr, Instant>; 2],
    tlog: Option<TlogWriter>,
    peer_timeout: Duration,
    buf: Vec<u8>,
    /// Frames queued per link, all for the same recipients, sent as one datagram by [`Shell::send_queued`].
    queued: [(Recipients, Vec<u8>); 2],
    signing: Signing,
    faults: FaultState,
    /// Whether outgoing datagrams meet the faults (real time only).
    fault_out: bool,
    outbox: BinaryHeap<Delayed<Recipients>>,
    fault_seq: u64,
}

impl Shell {
    fn targets(&self, link: usize) -> Vec<SocketAddr> {
        let mut t = vec![self.links.remotes[link]];
        for (addr, seen) in &self.peers[link] {
            if seen.elapsed() <= self.peer_timeout && !t.contains(addr) {
                t.push(*addr);
            }
        }
        t
    }

    async fn send_bytes(&mut self, link: usize, to: Recipients, bytes: &[u8]) {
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
    async fn send_link(&mut self, link: usize) {
        if self.queued[link].1.is_empty() {
            return;
        }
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

    /// Sends everything queued.
    async fn send_queued(&mut self) {
        self.send_link(0).await;
        self.send_link(1).await;
    }

    /// Queues one encoded frame for `to` on `link`; a datagram goes out when the recipients change or
    /// the frame would not fit.
    async fn queue(&mut self, link: usize, to: Recipients, frame: &[u8]) {
        let (q_to, q) = &self.queued[link];
        if !q.is_empty() && (*q_to != to || q.len() + frame.len() > MAX_DATAGRAM) {
            self.send_link(link).await;
        }
        self.queued[link].0 = to;
        self.queued[link].1.extend_from_slice(frame);
    }

    /// Encodes and sends `out` (packed into as few datagrams as possible); `reply_to` is the sender
    /// of the datagram being answered, if any, for [`Dest::Reply`].
    async fn flush(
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
        self.send_queued().await;
    }

    async fn send_unsupported_ack(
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

/// Runs the vehicle until `shutdown` completes or the configured sim duration has passed.
pub async fn run(
    links: Links,
    mut ap: Autopilot,
    config: VehicleConfig,
    shutdown: impl Future,
) -> Result<RunSummary, BridgeError> {
    let tlog = config.tlog.as_ref().map(TlogWriter::open).transpose()?;
    let mut shell = Shell {
        links,
        peers: [HashMap::new(), HashMap::new()],
        tlog,
        peer_timeout: Duration::from_secs_f64(config.peer_timeout_s),
        buf: Vec::with_capacity(300),
        queued: [
            (Recipients::Link, Vec::new()),
            (Recipients::Link, Vec::new()),
        ],
        signing: Signing::new(config.signing_key, config.require_signing),
        faults: FaultState::new(config.faults),
        fault_out: false,
        outbox: BinaryHeap::new(),
        fault_seq: 0,
    };
    let mut summary = RunSummary::default();
    let mut out: Vec<Out> = Vec::new();
    let mut incoming: Vec<Incoming> = Vec::new();
    let mut spans: Vec<std::ops::Range<usize>> = Vec::new();
    let mut heartbeat = tokio::time::interval(Duration::from_secs(1));
    heartbeat.set_missed_tick_behavior(MissedTickBehavior::Delay);
    let mut pacer = tokio::time::interval(Duration::from_millis(1));
    pacer.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let (realtime, speedup, lockstep_ticks) = match config.clock {
        Clock::RealTime { speedup } => (true, speedup.max(1e-3), 0),
        Clock::Lockstep { agent_period_s } => (
            false,
            1.0,
            (agent_period_s / ap.tick_s()).round().max(1.0) as u32,
        ),
    };
    let faults_on = !config.faults.is_off();
    shell.fault_out = faults_on && realtime;
    let agent_period_s = f64::from(lockstep_ticks) * ap.tick_s();
    // Real time: datagrams in, held back by the faults.
    let mut inbox: BinaryHeap<Delayed<SocketAddr>> = BinaryHeap::new();
    // Lockstep: setpoints held back by the faults, released at a step: (step, seq, link, frame).
    let mut held: Vec<(u64, u64, LinkId, Incoming)> = Vec::new();
    let far = Instant::now() + Duration::from_secs(86_400 * 365);
    let start = Instant::now();
    let t0 = ap.time_s();
    let mut pending_setpoints: Vec<Instant> = Vec::new();
    let mut buf_gcs = vec![0u8; 65_536];
    let mut buf_off = vec![0u8; 65_536];
    tokio::pin!(shutdown);
    // The vehicle speaks first.
    out.push(Out {
        to: Dest::All,
        msg: ap.heartbeat(),
    });
    shell.flush(&mut ap, &mut out, None).await;
    loop {
        if config.duration_s.is_some_and(|d| ap.time_s() - t0 >= d) {
            break;
        }
        let next_in = inbox.peek().map(|d| d.due);
        let next_out = shell.outbox.peek().map(|d| d.due);
        let (link, n, from, fresh) = tokio::select! {
            _ = &mut shutdown => break,
            r = shell.links.sockets[0].recv_from(&mut buf_gcs) => match r {
                Ok((n, from)) => (0usize, n, from, true),
                Err(_) => continue, // e.g. ICMP port unreachable reported on Linux
            },
            r = shell.links.sockets[1].recv_from(&mut buf_off) => match r {
                Ok((n, from)) => (1usize, n, from, true),
                Err(_) => continue,
            },
            _ = tokio::time::sleep_until(next_in.unwrap_or(far).into()), if next_in.is_some() => {
                let Some(d) = inbox.pop() else { continue };
                let buf = if d.link == 0 { &mut buf_gcs } else { &mut buf_off };
                buf[..d.data.len()].copy_from_slice(&d.data);
                (d.link, d.data.len(), d.meta, false)
            }
            _ = tokio::time::sleep_until(next_out.unwrap_or(far).into()), if next_out.is_some() => {
                let now = Instant::now();
                while shell.outbox.peek().is_some_and(|d| d.due <= now) {
                    if let Some(d) = shell.outbox.pop() {
                        shell.send_bytes(d.link, d.meta, &d.data).await;
                    }
                }
                continue;
            }
            _ = heartbeat.tick() => {
                out.push(Out { to: Dest::All, msg: ap.heartbeat() });
                ap.poll(&mut out);
                shell.flush(&mut ap, &mut out, None).await;
                continue;
            }
            _ = pacer.tick(), if realtime => {
                let target = t0 + start.elapsed().as_secs_f64() * speedup;
                let mut ticks = 0;
                while ap.time_s() + 0.5 * ap.tick_s() < target && ticks < 2000 {
                    ap.tick(&mut out);
                    ap.telemetry(&mut out);
                    ticks += 1;
                    let now = Instant::now();
                    for t in pending_setpoints.drain(..) {
                        if summary.setpoint_delays_s.len() < 100_000 {
                            summary.setpoint_delays_s.push((now - t).as_secs_f64());
                        }
                    }
                }
                // One flush per wake-up: a tick's streams leave packed in one datagram per link.
                shell.flush(&mut ap, &mut out, None).await;
                continue;
            }
        };
        if fresh && faults_on && realtime {
            // The simulated link: lost, or held back (and maybe duplicated) for a while.
            let now = Instant::now();
            let data = if link == 0 {
                &buf_gcs[..n]
            } else {
                &buf_off[..n]
            };
            for d in shell.faults.fate(link, Direction::In) {
                shell.fault_seq += 1;
                inbox.push(Delayed {
                    due: now + Duration::from_secs_f64(d),
                    seq: shell.fault_seq,
                    link,
                    meta: from,
                    data: data.to_vec(),
                });
            }
            continue;
        }
        summary.datagrams += 1;
        let link_id = if link == 0 {
            LinkId::Gcs
        } else {
            LinkId::Offboard
        };
        let data = if link == 0 {
            &buf_gcs[..n]
        } else {
            &buf_off[..n]
        };
        spans.clear();
        let stats = codec::parse_datagram_spans(data, &mut incoming, Some(&mut spans));
        // Signing: what is refused is counted and never acted on, logged or answered.
        let mut accepted = Vec::with_capacity(incoming.len());
        for (inc, span) in incoming.drain(..).zip(spans.iter()) {
            let frame = &data[span.clone()];
            let msgid = codec::frame_message_id(frame);
            let setup = matches!(&inc, Incoming::Message(_, MavMessage::SETUP_SIGNING(_)));
            let verdict = if setup && link == 0 && !shell.signing.active() {
                Verdict::Unsigned // the GCS link is the trusted one for a first key
            } else {
                shell.signing.verify(frame, msgid)
            };
            if verdict == Verdict::Rejected {
                continue;
            }
            if let Incoming::Message(_, MavMessage::SETUP_SIGNING(d)) = &inc {
                if link == 0 && d.target_system == ap.system_id() {
                    shell.signing.set_key(d.secret_key, d.initial_timestamp);
                    tracing::info!(active = shell.signing.active(), "SETUP_SIGNING");
                }
                continue;
            }
            accepted.push((inc, span.clone()));
        }
        // Only a sender of valid (and, if required, signed) MAVLink becomes a peer: junk must not
        // buy telemetry.
        if !accepted.is_empty() {
            shell.peers[link].insert(from, Instant::now());
        }
        summary.frames.ok += stats.ok;
        summary.frames.bad_crc += stats.bad_crc;
        summary.frames.undecodable += stats.undecodable;
        summary.frames.junk_bytes += stats.junk_bytes;
        if let Some(t) = &mut shell.tlog {
            // Complete frames with good checksums only, each a record of its own.
            for (_, r) in &accepted {
                t.write(&data[r.clone()]);
            }
        }
        for (inc, _) in accepted {
            if faults_on && !realtime && ap.accepts_setpoint(&inc) {
                // Lockstep: the setpoint meets the faults in agent steps; the step happens anyway.
                let step = summary.lockstep_steps;
                for d in shell.faults.fate(link, Direction::In) {
                    shell.fault_seq += 1;
                    let later = (d / agent_period_s).round() as u64;
                    held.push((step + later, shell.fault_seq, link_id, inc.clone()));
                }
                held.sort_by_key(|h| (h.0, h.1));
                let due = held.iter().take_while(|h| h.0 <= step).count();
                for (_, _, l, sp) in held.drain(..due) {
                    ap.handle(l, sp, &mut out);
                }
                for _ in 0..lockstep_ticks {
                    ap.tick(&mut out);
                }
                summary.lockstep_steps += 1;
                ap.lockstep_telemetry(link_id, &mut out);
                continue;
            }
            let handled = ap.handle(link_id, inc, &mut out);
            if let Some((cmd, to)) = handled.unsupported_command {
                shell.flush(&mut ap, &mut out, Some(from)).await;
                shell
                    .send_unsupported_ack(&mut ap, link, cmd, to, from)
                    .await;
            }
            if handled.setpoint {
                if realtime {
                    pending_setpoints.push(Instant::now());
                } else {
                    for _ in 0..lockstep_ticks {
                        ap.tick(&mut out);
                    }
                    summary.lockstep_steps += 1;
                    ap.lockstep_telemetry(link_id, &mut out);
                }
            }
        }
        shell.flush(&mut ap, &mut out, Some(from)).await;
    }
    if let Some(t) = &mut shell.tlog {
        t.out.flush().map_err(|e| BridgeError::Io {
            context: "flushing the telemetry log".into(),
            source: e,
        })?;
    }
    summary.sim_time_s = ap.time_s();
    summary.signing_rejected = shell.signing.rejected;
    summary.fault_lost = shell.faults.lost;
    Ok(summary)
}

/// A vehicle running on a thread of its own (a current-thread runtime), for tests, benchmarks and
/// tools that want a vehicle without a second process.
pub struct VehicleThread {
    /// The local addresses bound (GCS, offboard).
    pub local_addrs: [SocketAddr; 2],
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<Result<RunSummary, BridgeError>>>,
}

impl VehicleThread {
    /// Binds both links and runs `autopilot` until [`VehicleThread::stop`].
    pub fn spawn(
        gcs: LinkConfig,
        offboard: LinkConfig,
        autopilot: Autopilot,
        config: VehicleConfig,
    ) -> Result<Self, BridgeError> {
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let (addr_tx, addr_rx) = std::sync::mpsc::channel();
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .map_err(|e| BridgeError::Io {
                    context: "starting the vehicle's runtime".into(),
                    source: e,
                })?;
            rt.block_on(async move {
                let links = match bind(gcs, offboard).await {
                    Ok(l) => l,
                    Err(e) => {
                        let _ = addr_tx.send(None);
                        return Err(e);
                    }
                };
                let _ = addr_tx.send(links.local_addrs().ok());
                run(links, autopilot, config, async {
                    let _ = stop_rx.await;
                })
                .await
            })
        });
        match addr_rx.recv() {
            Ok(Some(local_addrs)) => Ok(Self {
                local_addrs,
                stop: Some(stop_tx),
                thread: Some(thread),
            }),
            _ => Err(thread
                .join()
                .ok()
                .and_then(Result::err)
                .unwrap_or_else(|| BridgeError::Param("the vehicle thread died".into()))),
        }
    }

    /// Stops the vehicle and returns what it saw.
    pub fn stop(mut self) -> Result<RunSummary, BridgeError> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Result<RunSummary, BridgeError> {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        match self.thread.take() {
            Some(t) => t
                .join()
                .unwrap_or_else(|_| Err(BridgeError::Param("the vehicle thread panicked".into()))),
            None => Ok(RunSummary::default()),
        }
    }
}

impl Drop for VehicleThread {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}
