//! MAVLink FTP (FILE_TRANSFER_PROTOCOL) as PX4's `src/modules/mavlink/mavlink_ftp.cpp` serves it,
//! over one directory ([`Sandbox`]).
//!
//! - Each request is answered by editing it in place: sequence number + 1, `req_opcode` = the
//!   request's opcode, opcode ACK or NAK; a NAK carries PX4's error code in `data[0]` (and the
//!   errno in `data[1]` for FailErrno). An errno of ENOENT becomes FileNotFound, EEXIST FileExists.
//! - A size field over [`MAX_DATA`] (239) is InvalidDataSize before anything else is looked at.
//! - Retransmissions: a request whose sequence number is one less than the last small reply's (at
//!   most 4 data bytes: every ACK without file data, every NAK but NoSessionsAvailable), from the
//!   same client, gets that reply again and is not executed twice. Beyond PX4, the request must
//!   also be the same (header and data): MAVSDK starts every operation at sequence number 0, so two
//!   CalcFileCRC32 of different files in a row would otherwise get the first file's CRC twice.
//! - Sessions: [`MAX_SESSIONS`], each owned by the (system, component) that opened it; another
//!   client's session id is InvalidSession. A new session gets the id its open request carries
//!   when no open session has it, else the lowest free id. MAVSDK 4.1 opens with session 0 and
//!   sends session 0 whatever the open ACK said, so its transfers are session 0, as PX4's
//!   one-session server always answers. pymavlink's MAVFTP (MAVProxy) counts its own id up after
//!   each TerminateSession, opens with that id and may send an upload's first WriteFile requests
//!   under it before the CreateFile ACK arrives: its session gets that id, not the one the
//!   terminate just freed. ResetSessions closes every session; a session idle for [`IDLE_CLOSE_S`] is
//!   closed.
//! - ReadFile reads `size` bytes (0: [`MAX_DATA`]) at `offset`; at or past the end: EOF.
//!   BurstReadFile answers with data packets from `offset` (each the burst size, 0: [`MAX_DATA`])
//!   until the end of the file (a NAK EOF, `burst_complete` set) or [`BURST_CHUNK_BYTES`] (the
//!   last packet has `burst_complete` set and the client asks for the next burst), as PX4 does on a
//!   link that takes a whole chunk.
//! - ListDirectory: `F<name>\t<size>`, `D<name>`, `S` (anything else) entries, NUL-terminated,
//!   as many as fit; `offset` counts entries, in name order. Past the last entry (or an empty
//!   directory): EOF.
//! - CalcFileCRC32: PX4's `crc32part` over the file (the reflected 0xEDB88320 polynomial, start 0,
//!   no final inversion).
//! - `@PARAM/param.pck` (a query may follow) is not a file of the root but the parameter table,
//!   packed when it is opened ([`param_pck`]: PX4's `mavlink_ftp_param.cpp`): read-only opens
//!   read that snapshot; CreateFile or OpenFileWO take an upload, applied to the table when the
//!   session is terminated (a malformed upload: NAK Fail, nothing set). A query PX4 refuses is
//!   FailErrno EINVAL at open.
//! - Paths: see [`Sandbox`]; a refused path is FileProtected, and nothing on disk changes. The root
//!   itself cannot be removed or renamed (FileProtected).

pub mod param_pck;
mod protocol;
mod sandbox;

use std::collections::VecDeque;
use std::fs::{File, OpenOptions};
use std::io;
use std::os::unix::fs::FileExt;
use std::path::PathBuf;

pub use protocol::{FtpError, HEADER_LEN, MAX_DATA, PAYLOAD_LEN, Payload, op};
pub use sandbox::{Refused, Sandbox, SandboxError};

use crate::params::Params;

/// Sessions open at once (PX4's `kMaxSessions`).
pub const MAX_SESSIONS: usize = 3;
/// Seconds without a request after which every session is closed (PX4: 30 s).
pub const IDLE_CLOSE_S: f64 = 30.0;
/// Data bytes one burst sends before it marks `burst_complete` (PX4's 35 K chunks).
pub const BURST_CHUNK_BYTES: usize = 35_000;

const EINVAL: i32 = 22;
const EBADF: u8 = 9;

/// Who a request came from (MAVLink system and component id).
pub type Client = (u8, u8);

/// What a session reads or writes.
#[derive(Debug)]
enum Backing {
    Disk(File),
    /// `@PARAM/param.pck` opened for reading: the table packed at open.
    ParamRead(Vec<u8>),
    /// `@PARAM/param.pck` opened for writing: the bytes received so far.
    ParamWrite(Vec<u8>),
}

#[derive(Debug)]
struct Session {
    id: u8,
    owner: Client,
    file: Backing,
    /// Size at open: reads stop here (PX4 tests the end itself).
    size: u32,
}

/// The FTP server of one vehicle.
#[derive(Debug)]
pub struct FtpServer {
    sandbox: Sandbox,
    sessions: [Option<Session>; MAX_SESSIONS],
    /// The last small reply, for a retransmitted request: who it went to, the request, the reply.
    last_reply: Option<(Client, Payload, Payload)>,
    last_request_s: f64,
}

/// A failed command: PX4's error code and, for FailErrno, the errno.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Nak(FtpError, u8);

impl From<FtpError> for Nak {
    fn from(e: FtpError) -> Self {
        Nak(e, 0)
    }
}

impl From<Refused> for Nak {
    fn from(_: Refused) -> Self {
        Nak(FtpError::FileProtected, 0)
    }
}

impl From<io::Error> for Nak {
    fn from(e: io::Error) -> Self {
        match e.raw_os_error() {
            Some(2) => Nak(FtpError::FileNotFound, 0),
            Some(17) => Nak(FtpError::FileExists, 0),
            Some(n) => Nak(FtpError::FailErrno, u8::try_from(n).unwrap_or(u8::MAX)),
            None => Nak(FtpError::Fail, 0),
        }
    }
}

type Work = Result<(), Nak>;

impl FtpServer {
    /// A server over `sandbox`, no sessions open.
    pub fn new(sandbox: Sandbox) -> Self {
        Self {
            sandbox,
            sessions: Default::default(),
            last_reply: None,
            last_request_s: 0.0,
        }
    }

    /// The served directory.
    pub fn root(&self) -> &std::path::Path {
        self.sandbox.root()
    }

    /// Sessions open now.
    pub fn open_sessions(&self) -> usize {
        self.sessions.iter().flatten().count()
    }

    /// Closes every session idle for [`IDLE_CLOSE_S`] (wall time `now_s`).
    pub fn poll(&mut self, now_s: f64) {
        if now_s - self.last_request_s > IDLE_CLOSE_S && self.open_sessions() > 0 {
            tracing::warn!("FTP: sessions closed without activity");
            self.close_all();
        }
    }

    /// Handles one request from `from` at wall time `now_s`: the replies to send it, in order (one,
    /// or a burst's packets).
    pub fn handle(
        &mut self,
        from: Client,
        request: &[u8; PAYLOAD_LEN],
        now_s: f64,
        params: &mut Params,
    ) -> Vec<Payload> {
        self.last_request_s = now_s;
        let mut p = Payload(*request);
        let opcode = p.opcode();
        let result = if usize::from(p.size()) > MAX_DATA {
            tracing::debug!(size = p.size(), "FTP: invalid data size");
            Err(Nak::from(FtpError::InvalidDataSize))
        } else {
            if let Some((to, asked, last)) = &self.last_reply
                && *to == from
                && p.seq().wrapping_add(1) == last.seq()
                && same_request(asked, &p)
            {
                return vec![last.clone()];
            }
            tracing::debug!(opcode, size = p.size(), offset = p.offset(), "FTP request");
            self.last_reply = None;
            if opcode == op::BURST_READ_FILE {
                match self.burst(&p, from) {
                    Ok(packets) => return self.sent(from, Payload(*request), packets),
                    Err(e) => Err(e),
                }
            } else {
                self.work(&mut p, from, params)
            }
        };
        p.set_seq(p.seq().wrapping_add(1));
        p.set_req_opcode(opcode);
        match result {
            Ok(()) => p.set_opcode(op::ACK),
            Err(Nak(code, errno)) => {
                tracing::debug!(?code, errno, opcode, "FTP NAK");
                p.set_opcode(op::NAK);
                if code == FtpError::FailErrno {
                    p.set_data(&[code as u8, errno]);
                } else {
                    p.set_data(&[code as u8]);
                }
            }
        }
        self.sent(from, Payload(*request), vec![p])
    }

    /// Remembers the last reply if it is small (as PX4's `_reply`), and passes the replies on.
    fn sent(&mut self, to: Client, request: Payload, replies: Vec<Payload>) -> Vec<Payload> {
        if let Some(last) = replies.last() {
            let no_sessions = last.opcode() == op::NAK
                && last.data().first() == Some(&(FtpError::NoSessionsAvailable as u8));
            if usize::from(last.size()) <= 4 && !no_sessions {
                self.last_reply = Some((to, request, last.clone()));
            }
        }
        replies
    }

    fn work(&mut self, p: &mut Payload, from: Client, params: &mut Params) -> Work {
        match p.opcode() {
            op::NONE => Ok(()),
            op::TERMINATE_SESSION => {
                let i = self.session_index(p.session(), from)?;
                let upload = match self.sessions[i].as_mut().map(|s| &mut s.file) {
                    Some(Backing::ParamWrite(data)) => Some(std::mem::take(data)),
                    _ => None,
                };
                self.close(i);
                p.set_data(&[]);
                if let Some(data) = upload {
                    match param_pck::apply_upload(&data, params) {
                        Ok(set) => tracing::info!(count = set.len(), "FTP: param.pck applied"),
                        Err(e) => {
                            tracing::warn!(%e, "FTP: param.pck upload refused");
                            return Err(FtpError::Fail.into());
                        }
                    }
                }
                Ok(())
            }
            op::RESET_SESSIONS => {
                self.close_all();
                p.set_data(&[]);
                Ok(())
            }
            op::LIST_DIRECTORY => self.list(p),
            op::OPEN_FILE_RO => self.open(p, from, Open::Read, params),
            op::CREATE_FILE => self.open(p, from, Open::Create, params),
            op::OPEN_FILE_WO => self.open(p, from, Open::Write, params),
            op::READ_FILE => self.read(p, from),
            op::WRITE_FILE => self.write(p, from),
            op::REMOVE_FILE => {
                let path = self.changeable(p)?;
                std::fs::remove_file(path)?;
                p.set_data(&[]);
                Ok(())
            }
            op::CREATE_DIRECTORY => {
                let path = self.sandbox.resolve(p.c_string())?;
                if self.sandbox.is_root(&path) {
                    return Err(Nak(FtpError::FileExists, 0));
                }
                std::fs::create_dir(path)?;
                p.set_data(&[]);
                Ok(())
            }
            op::REMOVE_DIRECTORY => {
                let path = self.changeable(p)?;
                std::fs::remove_dir(path)?;
                p.set_data(&[]);
                Ok(())
            }
            op::TRUNCATE_FILE => {
                let path = self.sandbox.resolve(p.c_string())?;
                let f = OpenOptions::new().write(true).open(path)?;
                f.set_len(u64::from(p.offset()))?;
                p.set_data(&[]);
                Ok(())
            }
            op::RENAME => self.rename(p),
            op::CALC_FILE_CRC32 => {
                let path = self.sandbox.resolve(p.c_string())?;
                let crc = crc32_file(&path)?;
                p.set_data(&crc.to_le_bytes());
                Ok(())
            }
            _ => Err(FtpError::UnknownCommand.into()),
        }
    }

    /// The path of a request that removes something: inside, and not the root.
    fn changeable(&self, p: &Payload) -> Result<PathBuf, Nak> {
        let path = self.sandbox.resolve(p.c_string())?;
        if self.sandbox.is_root(&path) {
            return Err(FtpError::FileProtected.into());
        }
        Ok(path)
    }

    fn session_index(&self, id: u8, from: Client) -> Result<usize, Nak> {
        self.sessions
            .iter()
            .position(|s| s.as_ref().is_some_and(|s| s.id == id && s.owner == from))
            .ok_or(Nak::from(FtpError::InvalidSession))
    }

    fn close(&mut self, i: usize) {
        self.sessions[i] = None;
        self.last_reply = None;
    }

    fn close_all(&mut self) {
        for i in 0..MAX_SESSIONS {
            if self.sessions[i].is_some() {
                self.close(i);
            }
        }
    }

    fn list(&mut self, p: &mut Payload) -> Work {
        let path = self.sandbox.resolve(p.c_string())?;
        let dir = std::fs::read_dir(&path).map_err(|_| Nak::from(FtpError::FileNotFound))?;
        let mut entries: Vec<(Vec<u8>, u8, Option<u64>)> = Vec::new();
        for e in dir {
            let e = e?;
            let name = std::os::unix::ffi::OsStrExt::as_bytes(e.file_name().as_os_str()).to_vec();
            let (kind, size) = match e.file_type() {
                Ok(t) if t.is_file() => (b'F', Some(e.metadata().map(|m| m.len()).unwrap_or(0))),
                Ok(t) if t.is_dir() => (b'D', None),
                _ => (b'S', None),
            };
            entries.push((name, kind, size));
        }
        entries.sort();
        let mut out: Vec<u8> = Vec::with_capacity(MAX_DATA);
        let mut listed = 0;
        for (name, kind, size) in entries.iter().skip(p.offset() as usize) {
            let text: Vec<u8> = match (kind, size) {
                (b'S', _) => Vec::new(),
                (_, Some(size)) => {
                    let mut t = name.clone();
                    t.extend_from_slice(
                        format!("\t{}", (*size).min(u64::from(u32::MAX))).as_bytes(),
                    );
                    t
                }
                _ => name.clone(),
            };
            if out.len() + text.len() + 2 > MAX_DATA {
                break;
            }
            out.push(*kind);
            out.extend_from_slice(&text);
            out.push(0);
            listed += 1;
        }
        if listed == 0 {
            return Err(FtpError::Eof.into());
        }
        p.set_data(&out);
        Ok(())
    }

    fn open(&mut self, p: &mut Payload, from: Client, how: Open, params: &Params) -> Work {
        let slot = self
            .sessions
            .iter()
            .position(Option::is_none)
            .ok_or(Nak::from(FtpError::NoSessionsAvailable))?;
        if param_pck::is_param_path(p.c_string()) {
            let einval = |e: param_pck::PckError| {
                tracing::debug!(%e, "FTP: param.pck refused");
                Nak(FtpError::FailErrno, EINVAL as u8)
            };
            let (file, size) = match how {
                Open::Read => {
                    let q = param_pck::Query::parse(p.c_string()).map_err(einval)?;
                    let data = param_pck::encode(params, q, MAX_DATA).map_err(einval)?;
                    let size = u32::try_from(data.len()).map_err(|_| Nak::from(FtpError::Fail))?;
                    (Backing::ParamRead(data), size)
                }
                Open::Create | Open::Write => (Backing::ParamWrite(Vec::new()), 0),
            };
            let id = self.allocate_session_id(p.session());
            self.sessions[slot] = Some(Session {
                id,
                owner: from,
                file,
                size,
            });
            tracing::debug!(id, size, "FTP: param.pck session open");
            p.set_session(id);
            p.set_data(&size.to_le_bytes());
            return Ok(());
        }
        let path = self.sandbox.resolve(p.c_string())?;
        let mut o = OpenOptions::new();
        match how {
            Open::Read => o.read(true),
            Open::Create => o.write(true).create(true).truncate(true),
            Open::Write => o.write(true).create(true),
        };
        let file = o.open(&path)?;
        let meta = file.metadata()?;
        if meta.is_dir() && how == Open::Read {
            return Err(Nak(FtpError::FailErrno, 21)); // EISDIR, as read() would give
        }
        let size = u32::try_from(meta.len()).map_err(|_| Nak::from(FtpError::Fail))?;
        let id = self.allocate_session_id(p.session());
        self.sessions[slot] = Some(Session {
            id,
            owner: from,
            file: Backing::Disk(file),
            size,
        });
        tracing::debug!(path = %path.display(), id, size, "FTP: session open");
        p.set_session(id);
        p.set_data(&size.to_le_bytes());
        Ok(())
    }

    /// The id for a new session: the one the open request carries if no open session has it, else
    /// the lowest free one (at most [`MAX_SESSIONS`] are open).
    fn allocate_session_id(&self, asked: u8) -> u8 {
        let free = |id: &u8| !self.sessions.iter().flatten().any(|s| s.id == *id);
        if free(&asked) {
            return asked;
        }
        (0..=u8::MAX).find(free).unwrap_or(0)
    }

    fn read(&mut self, p: &mut Payload, from: Client) -> Work {
        let i = self.session_index(p.session(), from)?;
        let want = match usize::from(p.size()) {
            0 => MAX_DATA,
            n => n,
        };
        let s = self.sessions[i]
            .as_ref()
            .ok_or(Nak::from(FtpError::InvalidSession))?;
        let mut buf = [0u8; MAX_DATA];
        let n = read_at(s, p.offset(), &mut buf[..want])?;
        if n == 0 {
            return Err(FtpError::Eof.into());
        }
        p.set_data(&buf[..n]);
        Ok(())
    }

    fn write(&mut self, p: &mut Payload, from: Client) -> Work {
        let i = self.session_index(p.session(), from)?;
        let s = self.sessions[i]
            .as_mut()
            .ok_or(Nak::from(FtpError::InvalidSession))?;
        let data = p.data().to_vec();
        match &mut s.file {
            Backing::Disk(f) => f.write_all_at(&data, u64::from(p.offset()))?,
            Backing::ParamRead(_) => return Err(Nak(FtpError::FailErrno, EBADF)),
            Backing::ParamWrite(buf) => {
                // in order, as PX4 takes it: a repeated packet rewrites, a gap fails
                let at = p.offset() as usize;
                let end = at + data.len();
                if at > buf.len() || end > usize::from(u16::MAX) {
                    return Err(FtpError::Fail.into());
                }
                if end > buf.len() {
                    buf.resize(end, 0);
                }
                buf[at..end].copy_from_slice(&data);
            }
        }
        p.set_data(&(data.len() as u32).to_le_bytes());
        Ok(())
    }

    fn rename(&mut self, p: &mut Payload) -> Work {
        let data = p.data();
        let old_end = data.iter().position(|&b| b == 0).unwrap_or(data.len());
        let rest = data.get(old_end + 1..).unwrap_or(&[]);
        let new_end = rest.iter().position(|&b| b == 0).unwrap_or(rest.len());
        if old_end == 0 || new_end == 0 {
            return Err(Nak(FtpError::FailErrno, EINVAL as u8));
        }
        let from = self.sandbox.resolve(&data[..old_end])?;
        let to = self.sandbox.resolve(&rest[..new_end])?;
        if self.sandbox.is_root(&from) || self.sandbox.is_root(&to) {
            return Err(FtpError::FileProtected.into());
        }
        std::fs::rename(from, to)?;
        p.set_data(&[]);
        Ok(())
    }

    /// A burst from the session's `offset`: data packets with consecutive sequence numbers from the
    /// request's + 1, ending at the end of the file (NAK EOF) or after [`BURST_CHUNK_BYTES`].
    fn burst(&mut self, req: &Payload, from: Client) -> Result<Vec<Payload>, Nak> {
        let i = self.session_index(req.session(), from)?;
        let s = self.sessions[i]
            .as_ref()
            .ok_or(Nak::from(FtpError::InvalidSession))?;
        let chunk = match usize::from(req.size()) {
            0 => MAX_DATA,
            n => n,
        };
        let mut packets = VecDeque::new();
        let mut seq = req.seq().wrapping_add(1);
        let mut offset = req.offset();
        let mut sent = 0usize;
        let mut buf = [0u8; MAX_DATA];
        loop {
            let mut pk = Payload::default();
            pk.set_seq(seq);
            pk.set_session(s.id);
            pk.set_req_opcode(op::BURST_READ_FILE);
            pk.set_offset(offset);
            seq = seq.wrapping_add(1);
            match read_at(s, offset, &mut buf[..chunk]) {
                Ok(0) => {
                    pk.set_opcode(op::NAK);
                    pk.set_data(&[FtpError::Eof as u8]);
                    pk.set_burst_complete(true);
                    packets.push_back(pk);
                    break;
                }
                Ok(n) => {
                    pk.set_opcode(op::ACK);
                    pk.set_data(&buf[..n]);
                    offset += n as u32;
                    sent += n;
                    let done = sent > BURST_CHUNK_BYTES;
                    pk.set_burst_complete(done);
                    packets.push_back(pk);
                    if done {
                        break;
                    }
                }
                Err(e) => {
                    let Nak(code, errno) = e;
                    pk.set_opcode(op::NAK);
                    pk.set_data(&[code as u8, errno]);
                    pk.set_burst_complete(true);
                    packets.push_back(pk);
                    break;
                }
            }
        }
        Ok(packets.into())
    }
}

/// Whether two requests are the same: header and the data their size covers.
fn same_request(a: &Payload, b: &Payload) -> bool {
    a.0[..HEADER_LEN] == b.0[..HEADER_LEN] && a.data() == b.data()
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Open {
    Read,
    Create,
    Write,
}

/// Reads up to `buf.len()` bytes at `offset` of the session's file, stopping at its size at open.
fn read_at(s: &Session, offset: u32, buf: &mut [u8]) -> Result<usize, Nak> {
    if offset >= s.size {
        return Ok(0);
    }
    let n = buf.len().min((s.size - offset) as usize);
    let file = match &s.file {
        Backing::Disk(f) => f,
        Backing::ParamRead(data) => {
            let at = offset as usize;
            let m = n.min(data.len().saturating_sub(at));
            buf[..m].copy_from_slice(&data[at..at + m]);
            return Ok(m);
        }
        Backing::ParamWrite(_) => return Err(Nak(FtpError::FailErrno, EBADF)),
    };
    let mut got = 0;
    while got < n {
        match file.read_at(&mut buf[got..n], u64::from(offset) + got as u64) {
            Ok(0) => break,
            Ok(k) => got += k,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e.into()),
        }
    }
    Ok(got)
}

/// PX4's `crc32part` table: the reflected IEEE polynomial.
const fn crc_table() -> [u32; 256] {
    let mut t = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
            k += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
}

static CRC_TABLE: [u32; 256] = crc_table();

/// PX4's `crc32part(src, len, crc)`: no initial or final inversion.
pub fn crc32part(data: &[u8], mut crc: u32) -> u32 {
    for &b in data {
        crc = CRC_TABLE[((crc ^ u32::from(b)) & 0xFF) as usize] ^ (crc >> 8);
    }
    crc
}

fn crc32_file(path: &std::path::Path) -> Result<u32, Nak> {
    use std::io::Read;
    let mut f = File::open(path)?;
    let mut buf = [0u8; 4096];
    let mut crc = 0;
    loop {
        let n = match f.read(&mut buf) {
            Ok(n) => n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e.into()),
        };
        if n == 0 {
            return Ok(crc);
        }
        crc = crc32part(&buf[..n], crc);
    }
}

#[cfg(test)]
mod tests;
