//! The wire format of MAVLink FTP (FILE_TRANSFER_PROTOCOL's 251-byte payload) as PX4's
//! `mavlink_ftp.h` lays it out: a 12-byte header, then up to [`MAX_DATA`] bytes of data.
//!
//! ```text
//!  0..2  seq_number (u16 LE)   4  size        6  burst_complete   8..12  offset (u32 LE)
//!  2     session               5  req_opcode  7  padding          12..   data
//!  3     opcode
//! ```

/// FILE_TRANSFER_PROTOCOL's payload length.
pub const PAYLOAD_LEN: usize = 251;
/// The header in front of the data.
pub const HEADER_LEN: usize = 12;
/// PX4's `kMaxDataLength`: the most data one message carries.
pub const MAX_DATA: usize = PAYLOAD_LEN - HEADER_LEN;

/// PX4's command and response opcodes (`MavlinkFTP::Opcode`).
#[allow(missing_docs)]
pub mod op {
    pub const NONE: u8 = 0;
    pub const TERMINATE_SESSION: u8 = 1;
    pub const RESET_SESSIONS: u8 = 2;
    pub const LIST_DIRECTORY: u8 = 3;
    pub const OPEN_FILE_RO: u8 = 4;
    pub const READ_FILE: u8 = 5;
    pub const CREATE_FILE: u8 = 6;
    pub const WRITE_FILE: u8 = 7;
    pub const REMOVE_FILE: u8 = 8;
    pub const CREATE_DIRECTORY: u8 = 9;
    pub const REMOVE_DIRECTORY: u8 = 10;
    pub const OPEN_FILE_WO: u8 = 11;
    pub const TRUNCATE_FILE: u8 = 12;
    pub const RENAME: u8 = 13;
    pub const CALC_FILE_CRC32: u8 = 14;
    pub const BURST_READ_FILE: u8 = 15;
    pub const ACK: u8 = 128;
    pub const NAK: u8 = 129;
}

/// PX4's NAK error codes (`MavlinkFTP::ErrorCode`), carried in a NAK's `data[0]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum FtpError {
    /// `kErrFail`: unknown failure.
    Fail = 1,
    /// `kErrFailErrno`: the command failed; the errno follows in `data[1]`.
    FailErrno = 2,
    /// `kErrInvalidDataSize`: the header's size is more than [`MAX_DATA`].
    InvalidDataSize = 3,
    /// `kErrInvalidSession`: no such session open for this client.
    InvalidSession = 4,
    /// `kErrNoSessionsAvailable`: every session is in use.
    NoSessionsAvailable = 5,
    /// `kErrEOF`: offset at or past the end of the file or directory listing.
    Eof = 6,
    /// `kErrUnknownCommand`: an opcode PX4 does not know.
    UnknownCommand = 7,
    /// `kErrFailFileExists`: the file or directory exists already.
    FileExists = 8,
    /// `kErrFailFileProtected`: the path is outside what may be touched.
    FileProtected = 9,
    /// `kErrFileNotFound`: no such file or directory.
    FileNotFound = 10,
}

/// One FTP payload, read and written in place (PX4 answers by editing the request).
#[derive(Clone, PartialEq, Eq)]
pub struct Payload(pub [u8; PAYLOAD_LEN]);

impl std::fmt::Debug for Payload {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Payload")
            .field("seq", &self.seq())
            .field("session", &self.session())
            .field("opcode", &self.opcode())
            .field("size", &self.size())
            .field("req_opcode", &self.req_opcode())
            .field("burst_complete", &self.burst_complete())
            .field("offset", &self.offset())
            .field("data", &self.data())
            .finish()
    }
}

impl Default for Payload {
    fn default() -> Self {
        Self([0; PAYLOAD_LEN])
    }
}

#[allow(missing_docs)]
impl Payload {
    pub fn seq(&self) -> u16 {
        u16::from_le_bytes([self.0[0], self.0[1]])
    }
    pub fn set_seq(&mut self, s: u16) {
        self.0[0..2].copy_from_slice(&s.to_le_bytes());
    }
    pub fn session(&self) -> u8 {
        self.0[2]
    }
    pub fn set_session(&mut self, s: u8) {
        self.0[2] = s;
    }
    pub fn opcode(&self) -> u8 {
        self.0[3]
    }
    pub fn set_opcode(&mut self, o: u8) {
        self.0[3] = o;
    }
    /// The header's size field, as sent (may exceed [`MAX_DATA`] in a bad request).
    pub fn size(&self) -> u8 {
        self.0[4]
    }
    pub fn set_size(&mut self, s: u8) {
        self.0[4] = s;
    }
    pub fn req_opcode(&self) -> u8 {
        self.0[5]
    }
    pub fn set_req_opcode(&mut self, o: u8) {
        self.0[5] = o;
    }
    pub fn burst_complete(&self) -> bool {
        self.0[6] != 0
    }
    pub fn set_burst_complete(&mut self, b: bool) {
        self.0[6] = u8::from(b);
    }
    pub fn offset(&self) -> u32 {
        u32::from_le_bytes([self.0[8], self.0[9], self.0[10], self.0[11]])
    }
    pub fn set_offset(&mut self, o: u32) {
        self.0[8..12].copy_from_slice(&o.to_le_bytes());
    }
    /// The data the size field covers (at most [`MAX_DATA`] bytes).
    pub fn data(&self) -> &[u8] {
        let n = usize::from(self.size()).min(MAX_DATA);
        &self.0[HEADER_LEN..HEADER_LEN + n]
    }
    /// The whole data area.
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.0[HEADER_LEN..]
    }
    /// Replaces the data with `bytes` (at most [`MAX_DATA`]) and sets the size; the rest is zeroed.
    pub fn set_data(&mut self, bytes: &[u8]) {
        let n = bytes.len().min(MAX_DATA);
        let d = self.data_mut();
        d[..n].copy_from_slice(&bytes[..n]);
        d[n..].fill(0);
        self.set_size(n as u8);
    }
    /// The data as PX4's `_data_as_cstring` reads it: up to the first NUL within the size.
    pub fn c_string(&self) -> &[u8] {
        let d = self.data();
        let end = d.iter().position(|&b| b == 0).unwrap_or(d.len());
        &d[..end]
    }
}
