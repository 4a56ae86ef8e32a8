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
use std::time::{Duration, Instant};

use mavlink::dialects::common::MavMessage;
use tokio::net::UdpSocket;
use tokio::time::MissedTickBehavior;

use crate::BridgeError;
use crate::autopilot::Autopilot;
use crate::link::codec::{self, Incoming, ParseStats};
use crate::link::faults::{Direction, FaultState, LinkFaults};
use crate::link::ports::{InstancePorts, PortError};
use crate::link::signing::{Signing, Verdict};
use crate::link::{Dest, LinkId, Out};

mod shell;

pub use shell::MAX_DATAGRAM;
use shell::{Delayed, Recipients, Shell, TlogWriter};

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
    /// Lockstep driven by the vehicle (PX4's lockstep, where the simulator drives time): when no
    /// offboard setpoint came for this long (wall time) after the last step, the vehicle steps one
    /// agent period by itself (telemetry and the ODOMETRY marker to the offboard link, no proof of
    /// life), and again each time this passes, so a client that stops sending meets the
    /// offboard-loss failsafe after COM_OF_LOSS_T of sim time. `None` (the default): time stops
    /// with the setpoint stream.
    pub lockstep_setpoint_timeout_s: Option<f64>,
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
            lockstep_setpoint_timeout_s: None,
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
    /// Lockstep steps the vehicle took by itself after the setpoint timeout.
    pub lockstep_timeouts: u64,
}

/// Runs the vehicle until `shutdown` completes or the configured sim duration has passed.
///
/// One `select!` over the event sources, each handled by one `VehicleLoop` method: a datagram on
/// either link, a datagram the simulated faults held back (in or out), the 1 Hz heartbeat, and the
/// real-time pacer.
pub async fn run(
    links: Links,
    ap: Autopilot,
    config: VehicleConfig,
    shutdown: impl Future,
) -> Result<RunSummary, BridgeError> {
    let mut v = VehicleLoop::new(links, ap, &config)?;
    let mut heartbeat = tokio::time::interval(Duration::from_secs(1));
    heartbeat.set_missed_tick_behavior(MissedTickBehavior::Delay);
    let mut pacer = tokio::time::interval(Duration::from_millis(1));
    pacer.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let far = Instant::now() + Duration::from_secs(86_400 * 365);
    let step_timeout = config
        .lockstep_setpoint_timeout_s
        .filter(|t| t.is_finite() && *t > 0.0 && !v.realtime)
        .map(Duration::from_secs_f64);
    let mut buf_gcs = vec![0u8; 65_536];
    let mut buf_off = vec![0u8; 65_536];
    tokio::pin!(shutdown);
    v.say_hello().await;
    while !v.duration_over(config.duration_s) {
        let next_in = v.inbox.peek().map(|d| d.due);
        let next_out = v.shell.outbox.peek().map(|d| d.due);
        let next_step = step_timeout.map(|t| v.last_step + t);
        tokio::select! {
            _ = &mut shutdown => break,
            r = v.shell.links.sockets[0].recv_from(&mut buf_gcs) => v.on_recv(0, r, &buf_gcs).await,
            r = v.shell.links.sockets[1].recv_from(&mut buf_off) => v.on_recv(1, r, &buf_off).await,
            _ = tokio::time::sleep_until(next_in.unwrap_or(far).into()), if next_in.is_some() => {
                v.on_held_in().await
            }
            _ = tokio::time::sleep_until(next_out.unwrap_or(far).into()), if next_out.is_some() => {
                v.on_held_out().await
            }
            _ = heartbeat.tick() => v.on_heartbeat().await,
            _ = pacer.tick(), if v.realtime => v.on_pacer().await,
            _ = tokio::time::sleep_until(next_step.unwrap_or(far).into()), if next_step.is_some() => {
                v.on_setpoint_timeout().await
            }
        }
    }
    v.finish()
}

/// The state of a running vehicle: the autopilot, the sockets' side ([`Shell`]), the clock, the
/// datagrams and setpoints the simulated faults hold back, and the summary.
struct VehicleLoop {
    ap: Autopilot,
    shell: Shell,
    summary: RunSummary,
    out: Vec<Out>,
    incoming: Vec<Incoming>,
    spans: Vec<std::ops::Range<usize>>,
    /// Real time (with `speedup`), or lockstep (`lockstep_ticks` per setpoint).
    realtime: bool,
    speedup: f64,
    lockstep_ticks: u32,
    faults_on: bool,
    agent_period_s: f64,
    /// Real time: datagrams in, held back by the faults.
    inbox: BinaryHeap<Delayed<SocketAddr>>,
    /// Lockstep: setpoints held back by the faults, released at a step: (step, seq, link, frame).
    held: Vec<(u64, u64, LinkId, Incoming)>,
    start: Instant,
    t0: f64,
    /// Arrival times of real-time setpoints not yet applied by a tick.
    pending_setpoints: Vec<Instant>,
    /// Lockstep: when the last step ended (wall time), for the setpoint timeout.
    last_step: Instant,
}

impl VehicleLoop {
    fn new(links: Links, ap: Autopilot, config: &VehicleConfig) -> Result<Self, BridgeError> {
        let tlog = config.tlog.as_ref().map(TlogWriter::open).transpose()?;
        let (realtime, speedup, lockstep_ticks) = match config.clock {
            Clock::RealTime { speedup } => (true, speedup.max(1e-3), 0),
            Clock::Lockstep { agent_period_s } => (
                false,
                1.0,
                (agent_period_s / ap.tick_s()).round().max(1.0) as u32,
            ),
        };
        let faults_on = !config.faults.is_off();
        let shell = Shell {
            links,
            peers: [HashMap::new(), HashMap::new()],
            tlog,
            peer_timeout: Duration::from_secs_f64(config.peer_timeout_s),
            buf: Vec::with_capacity(300),
            queued: [
                (Recipients::Link, Vec::new()),
                (Recipients::Link, Vec::new()),
            ],
            queued_since: [None, None],
            hold: [
                None,
                (realtime && !faults_on).then_some(shell::TELEMETRY_HOLD),
            ],
            signing: Signing::new(config.signing_key, config.require_signing),
            faults: FaultState::new(config.faults),
            fault_out: faults_on && realtime,
            outbox: BinaryHeap::new(),
            fault_seq: 0,
        };
        let agent_period_s = f64::from(lockstep_ticks) * ap.tick_s();
        let t0 = ap.time_s();
        Ok(Self {
            ap,
            shell,
            summary: RunSummary::default(),
            out: Vec::new(),
            incoming: Vec::new(),
            spans: Vec::new(),
            realtime,
            speedup,
            lockstep_ticks,
            faults_on,
            agent_period_s,
            inbox: BinaryHeap::new(),
            held: Vec::new(),
            start: Instant::now(),
            t0,
            pending_setpoints: Vec::new(),
            last_step: Instant::now(),
        })
    }

    /// The vehicle speaks first: a heartbeat on every link.
    async fn say_hello(&mut self) {
        self.out.push(Out {
            to: Dest::All,
            msg: self.ap.heartbeat(),
        });
        self.shell.flush(&mut self.ap, &mut self.out, None).await;
    }

    /// Whether the configured sim duration has passed.
    fn duration_over(&self, duration_s: Option<f64>) -> bool {
        duration_s.is_some_and(|d| self.ap.time_s() - self.t0 >= d)
    }

    /// A datagram arrived on `link` (an error, e.g. ICMP port unreachable reported on Linux, is
    /// skipped): through the simulated faults (real time), or handled at once.
    async fn on_recv(&mut self, link: usize, r: std::io::Result<(usize, SocketAddr)>, buf: &[u8]) {
        let Ok((n, from)) = r else { return };
        let data = &buf[..n];
        if self.faults_on && self.realtime {
            // The simulated link: lost, or held back (and maybe duplicated) for a while.
            let now = Instant::now();
            for d in self.shell.faults.fate(link, Direction::In) {
                self.shell.fault_seq += 1;
                self.inbox.push(Delayed {
                    due: now + Duration::from_secs_f64(d),
                    seq: self.shell.fault_seq,
                    link,
                    meta: from,
                    data: data.to_vec(),
                });
            }
            return;
        }
        self.on_datagram(link, from, data).await;
    }

    /// A datagram the faults held back is due: handled now.
    async fn on_held_in(&mut self) {
        if let Some(d) = self.inbox.pop() {
            self.on_datagram(d.link, d.meta, &d.data).await;
        }
    }

    /// Datagrams the faults held back on the way out are due: sent now.
    async fn on_held_out(&mut self) {
        let now = Instant::now();
        while self.shell.outbox.peek().is_some_and(|d| d.due <= now) {
            if let Some(d) = self.shell.outbox.pop() {
                self.shell.send_bytes(d.link, d.meta, &d.data).await;
            }
        }
    }

    /// 1 Hz wall time: HEARTBEAT on every link, and the time-driven microservices.
    async fn on_heartbeat(&mut self) {
        self.out.push(Out {
            to: Dest::All,
            msg: self.ap.heartbeat(),
        });
        self.ap.poll(&mut self.out);
        self.shell.flush(&mut self.ap, &mut self.out, None).await;
    }

    /// Real time: the autopilot ticks (and its telemetry) until sim time catches up with wall time
    /// x speed-up; one flush per wake-up, so a tick's streams leave packed in one datagram per link.
    async fn on_pacer(&mut self) {
        let target = self.t0 + self.start.elapsed().as_secs_f64() * self.speedup;
        let mut ticks = 0;
        while self.ap.time_s() + 0.5 * self.ap.tick_s() < target && ticks < 2000 {
            self.ap.tick(&mut self.out);
            self.ap.telemetry(&mut self.out);
            ticks += 1;
            let now = Instant::now();
            for t in self.pending_setpoints.drain(..) {
                if self.summary.setpoint_delays_s.len() < 100_000 {
                    self.summary.setpoint_delays_s.push((now - t).as_secs_f64());
                }
            }
        }
        self.shell.flush(&mut self.ap, &mut self.out, None).await;
    }

    /// A datagram from `from` on `link`: its frames parsed, checked (signing), logged and handled;
    /// the answers sent.
    async fn on_datagram(&mut self, link: usize, from: SocketAddr, data: &[u8]) {
        self.summary.datagrams += 1;
        let link_id = if link == 0 {
            LinkId::Gcs
        } else {
            LinkId::Offboard
        };
        let accepted = self.accepted_frames(link, data);
        // Only a sender of valid (and, if required, signed) MAVLink becomes a peer: junk must not
        // buy telemetry.
        if !accepted.is_empty() {
            self.shell.peers[link].insert(from, Instant::now());
        }
        if let Some(t) = &mut self.shell.tlog {
            // Complete frames with good checksums only, each a record of its own.
            for (_, r) in &accepted {
                t.write(&data[r.clone()]);
            }
        }
        for (inc, _) in accepted {
            if self.faults_on && !self.realtime && self.ap.accepts_setpoint(&inc) {
                self.lockstep_faulty_setpoint(link, link_id, inc);
                continue;
            }
            self.on_frame(link, link_id, from, inc).await;
        }
        self.shell
            .flush(&mut self.ap, &mut self.out, Some(from))
            .await;
    }

    /// The frames of `data` that pass the signing check (with their byte ranges); SETUP_SIGNING is
    /// taken here. What is refused is counted and never acted on, logged or answered.
    fn accepted_frames(
        &mut self,
        link: usize,
        data: &[u8],
    ) -> Vec<(Incoming, std::ops::Range<usize>)> {
        self.spans.clear();
        let stats = codec::parse_datagram_spans(data, &mut self.incoming, Some(&mut self.spans));
        let mut accepted = Vec::with_capacity(self.incoming.len());
        for (inc, span) in self.incoming.drain(..).zip(self.spans.iter()) {
            let frame = &data[span.clone()];
            let msgid = codec::frame_message_id(frame);
            let setup = matches!(&inc, Incoming::Message(_, MavMessage::SETUP_SIGNING(_)));
            let verdict = if setup && link == 0 && !self.shell.signing.active() {
                Verdict::Unsigned // the GCS link is the trusted one for a first key
            } else {
                self.shell.signing.verify(frame, msgid)
            };
            if verdict == Verdict::Rejected {
                continue;
            }
            if let Incoming::Message(_, MavMessage::SETUP_SIGNING(d)) = &inc {
                if link == 0 && d.target_system == self.ap.system_id() {
                    self.shell
                        .signing
                        .set_key(d.secret_key, d.initial_timestamp);
                    tracing::info!(active = self.shell.signing.active(), "SETUP_SIGNING");
                }
                continue;
            }
            accepted.push((inc, span.clone()));
        }
        let f = &mut self.summary.frames;
        f.ok += stats.ok;
        f.bad_crc += stats.bad_crc;
        f.undecodable += stats.undecodable;
        f.junk_bytes += stats.junk_bytes;
        accepted
    }

    /// Lockstep with faults: the setpoint meets the faults in agent steps (lost, or held for a few
    /// steps); the step happens anyway, with the setpoints due at it.
    fn lockstep_faulty_setpoint(&mut self, link: usize, link_id: LinkId, inc: Incoming) {
        let step = self.summary.lockstep_steps;
        for d in self.shell.faults.fate(link, Direction::In) {
            self.shell.fault_seq += 1;
            let later = (d / self.agent_period_s).round() as u64;
            self.held
                .push((step + later, self.shell.fault_seq, link_id, inc.clone()));
        }
        self.held.sort_by_key(|h| (h.0, h.1));
        let due = self.held.iter().take_while(|h| h.0 <= step).count();
        for (_, _, l, sp) in self.held.drain(..due) {
            self.ap.handle(l, sp, &mut self.out);
        }
        self.lockstep_step(link_id);
    }

    /// One frame for the autopilot: an unknown command is NAKed at once; a setpoint is timed (real
    /// time) or steps the clock (lockstep).
    async fn on_frame(&mut self, link: usize, link_id: LinkId, from: SocketAddr, inc: Incoming) {
        let handled = self.ap.handle(link_id, inc, &mut self.out);
        if let Some((cmd, to)) = handled.unsupported_command {
            self.shell
                .flush(&mut self.ap, &mut self.out, Some(from))
                .await;
            self.shell
                .send_unsupported_ack(&mut self.ap, link, cmd, to, from)
                .await;
        }
        if handled.setpoint {
            if self.realtime {
                self.pending_setpoints.push(Instant::now());
            } else {
                self.lockstep_step(link_id);
            }
        }
    }

    /// Lockstep: one agent period of ticks, then the telemetry ending in ODOMETRY on `link_id`.
    fn lockstep_step(&mut self, link_id: LinkId) {
        for _ in 0..self.lockstep_ticks {
            self.ap.tick(&mut self.out);
        }
        self.summary.lockstep_steps += 1;
        self.ap.lockstep_telemetry(link_id, &mut self.out);
        self.last_step = Instant::now();
    }

    /// Lockstep with a setpoint timeout: no setpoint came in time, so the vehicle steps by itself
    /// (the commander sees no proof of life: the offboard-loss failsafe runs on sim time).
    async fn on_setpoint_timeout(&mut self) {
        self.summary.lockstep_timeouts += 1;
        self.lockstep_step(LinkId::Offboard);
        self.shell.flush(&mut self.ap, &mut self.out, None).await;
    }

    /// The end of the run: the log flushed, the summary.
    fn finish(mut self) -> Result<RunSummary, BridgeError> {
        if let Some(t) = &mut self.shell.tlog {
            t.out.flush().map_err(|e| BridgeError::Io {
                context: "flushing the telemetry log".into(),
                source: e,
            })?;
        }
        self.summary.sim_time_s = self.ap.time_s();
        self.summary.signing_rejected = self.shell.signing.rejected;
        self.summary.fault_lost = self.shell.faults.lost;
        Ok(self.summary)
    }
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
