//! The FTP state machine on plain values: a temporary root, payloads in and out.

use super::*;

const GCS: Client = (255, 190);
const OTHER: Client = (245, 1);

struct Fixture {
    dir: PathBuf,
    ftp: FtpServer,
    params: Params,
    seq: u16,
}

impl Drop for Fixture {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn fixture(tag: &str) -> Fixture {
    let dir = std::env::temp_dir().join(format!("gustpilot-ftp-unit-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("etc")).unwrap();
    std::fs::write(dir.join("etc/hello.txt"), b"hello, vehicle\n").unwrap();
    let ftp = FtpServer::new(Sandbox::new(&dir).unwrap());
    Fixture {
        dir,
        ftp,
        params: Params::new(crate::params::vehicle_params(
            0.5,
            &gustpilot_sim::wind::WindConfig::default(),
        )),
        seq: 0,
    }
}

fn req(seq: u16, opcode: u8, session: u8, offset: u32, data: &[u8]) -> [u8; PAYLOAD_LEN] {
    let mut p = Payload::default();
    p.set_seq(seq);
    p.set_opcode(opcode);
    p.set_session(session);
    p.set_offset(offset);
    p.set_data(data);
    p.0
}

impl Fixture {
    /// Sends one request from `from` with the next sequence number; its replies.
    fn send_from(
        &mut self,
        from: Client,
        opcode: u8,
        session: u8,
        offset: u32,
        data: &[u8],
    ) -> Vec<Payload> {
        self.seq = self.seq.wrapping_add(2);
        let r = req(self.seq, opcode, session, offset, data);
        self.ftp.handle(from, &r, 0.0, &mut self.params)
    }
    fn send(&mut self, opcode: u8, session: u8, offset: u32, data: &[u8]) -> Payload {
        let mut r = self.send_from(GCS, opcode, session, offset, data);
        assert_eq!(r.len(), 1, "one reply to opcode {opcode}");
        r.remove(0)
    }
    fn open(&mut self, opcode: u8, path: &str) -> u8 {
        let r = self.send(opcode, 0, 0, path.as_bytes());
        assert_eq!(r.opcode(), op::ACK, "open {path}: {r:?}");
        r.session()
    }
    /// Everything on disk under the root, with contents.
    fn tree(&self) -> Vec<(PathBuf, Option<Vec<u8>>)> {
        fn walk(p: &std::path::Path, out: &mut Vec<(PathBuf, Option<Vec<u8>>)>) {
            let mut es: Vec<_> = std::fs::read_dir(p)
                .unwrap()
                .map(|e| e.unwrap().path())
                .collect();
            es.sort();
            for e in es {
                if e.is_dir() && !e.is_symlink() {
                    out.push((e.clone(), None));
                    walk(&e, out);
                } else {
                    out.push((e.clone(), std::fs::read(&e).ok()));
                }
            }
        }
        let mut out = Vec::new();
        walk(&self.dir, &mut out);
        out
    }
}

fn nak(r: &Payload) -> Option<FtpError> {
    if r.opcode() != op::NAK {
        return None;
    }
    use FtpError::*;
    [
        Fail,
        FailErrno,
        InvalidDataSize,
        InvalidSession,
        NoSessionsAvailable,
        Eof,
        UnknownCommand,
        FileExists,
        FileProtected,
        FileNotFound,
    ]
    .into_iter()
    .find(|e| r.data().first() == Some(&(*e as u8)))
}

#[test]
fn a_reply_edits_the_request_as_px4_does() {
    let mut f = fixture("reply");
    let r = f
        .ftp
        .handle(GCS, &req(41, op::NONE, 7, 5, b""), 0.0, &mut f.params);
    assert_eq!(r.len(), 1);
    assert_eq!(
        (r[0].seq(), r[0].opcode(), r[0].req_opcode()),
        (42, op::ACK, op::NONE)
    );
    assert_eq!((r[0].session(), r[0].offset()), (7, 5));
    let r = f.send(99, 0, 0, b"");
    assert_eq!(nak(&r), Some(FtpError::UnknownCommand));
    assert_eq!((r.req_opcode(), r.size()), (99, 1));
}

#[test]
fn open_read_terminate() {
    let mut f = fixture("read");
    let s = f.open(op::OPEN_FILE_RO, "/etc/hello.txt");
    let r = f.send(op::READ_FILE, s, 0, &[0; 5]);
    assert_eq!((r.opcode(), r.data()), (op::ACK, &b"hello"[..]));
    let r = f.send(op::READ_FILE, s, 7, b"");
    assert_eq!(r.data(), b"vehicle\n", "size 0 reads as much as fits");
    assert_eq!(nak(&f.send(op::READ_FILE, s, 15, b"")), Some(FtpError::Eof));
    assert_eq!(
        nak(&f.send(op::READ_FILE, s, 1000, b"")),
        Some(FtpError::Eof)
    );
    assert_eq!(f.send(op::TERMINATE_SESSION, s, 0, b"").opcode(), op::ACK);
    assert_eq!(
        nak(&f.send(op::READ_FILE, s, 0, b"")),
        Some(FtpError::InvalidSession)
    );
    assert_eq!(
        nak(&f.send(op::TERMINATE_SESSION, s, 0, b"")),
        Some(FtpError::InvalidSession)
    );
}

#[test]
fn the_open_ack_carries_the_session_and_the_file_size() {
    let mut f = fixture("size");
    let r = f.send(op::OPEN_FILE_RO, 0, 0, b"etc/hello.txt");
    assert_eq!(r.opcode(), op::ACK);
    assert_eq!(r.data(), &15u32.to_le_bytes());
    assert_eq!(
        nak(&f.send(op::OPEN_FILE_RO, 0, 0, b"etc/missing")),
        Some(FtpError::FileNotFound)
    );
}

#[test]
fn oversized_requests_are_invalid_data_size_and_change_nothing() {
    let mut f = fixture("oversize");
    let s = f.open(op::OPEN_FILE_WO, "/etc/hello.txt");
    let before = f.tree();
    for opcode in [
        op::READ_FILE,
        op::WRITE_FILE,
        op::OPEN_FILE_RO,
        op::REMOVE_FILE,
        op::BURST_READ_FILE,
    ] {
        let mut raw = req(f.seq + 10, opcode, s, 0, b"etc/hello.txt");
        raw[4] = (MAX_DATA + 1) as u8;
        let r = f.ftp.handle(GCS, &raw, 0.0, &mut f.params);
        assert_eq!(r.len(), 1);
        assert_eq!(
            nak(&r[0]),
            Some(FtpError::InvalidDataSize),
            "opcode {opcode}"
        );
        f.seq += 10;
    }
    assert_eq!(f.tree(), before);
    assert_eq!(f.ftp.open_sessions(), 1);
}

#[test]
fn sessions_are_limited_and_owned() {
    let mut f = fixture("sessions");
    let ids: Vec<u8> = (0..MAX_SESSIONS)
        .map(|_| f.open(op::OPEN_FILE_RO, "etc/hello.txt"))
        .collect();
    let mut unique = ids.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(unique.len(), MAX_SESSIONS, "distinct ids {ids:?}");
    assert_eq!(
        nak(&f.send(op::OPEN_FILE_RO, 0, 0, b"etc/hello.txt")),
        Some(FtpError::NoSessionsAvailable)
    );
    // Another client cannot read or close a session it does not own.
    let r = f.send_from(OTHER, op::READ_FILE, ids[0], 0, b"");
    assert_eq!(nak(&r[0]), Some(FtpError::InvalidSession));
    let r = f.send_from(OTHER, op::TERMINATE_SESSION, ids[0], 0, b"");
    assert_eq!(nak(&r[0]), Some(FtpError::InvalidSession));
    assert_eq!(f.ftp.open_sessions(), MAX_SESSIONS);
    // A session id nobody opened.
    assert_eq!(
        nak(&f.send(op::READ_FILE, 200, 0, b"")),
        Some(FtpError::InvalidSession)
    );
    assert_eq!(ids, [0, 1, 2], "the lowest free id");
    assert_eq!(f.send(op::TERMINATE_SESSION, 1, 0, b"").opcode(), op::ACK);
    assert_eq!(f.open(op::OPEN_FILE_RO, "etc/hello.txt"), 1, "reused");
    assert_eq!(f.send(op::RESET_SESSIONS, 0, 0, b"").opcode(), op::ACK);
    assert_eq!(f.ftp.open_sessions(), 0);
    f.open(op::OPEN_FILE_RO, "etc/hello.txt");
    f.ftp.poll(IDLE_CLOSE_S - 1.0);
    assert_eq!(f.ftp.open_sessions(), 1);
    f.ftp.poll(IDLE_CLOSE_S + 1.0);
    assert_eq!(f.ftp.open_sessions(), 0, "idle sessions close");
}

#[test]
fn a_repeated_request_gets_the_last_reply_and_runs_once() {
    let mut f = fixture("retransmit");
    let first = f.ftp.handle(
        GCS,
        &req(10, op::CREATE_DIRECTORY, 0, 0, b"logs"),
        0.0,
        &mut f.params,
    );
    assert_eq!(first[0].opcode(), op::ACK);
    // The ACK got lost: the same request again gets the same ACK, not FileExists.
    let again = f.ftp.handle(
        GCS,
        &req(10, op::CREATE_DIRECTORY, 0, 0, b"logs"),
        0.0,
        &mut f.params,
    );
    assert_eq!(again, first);
    // Another client with the same sequence number is a new request.
    let other = f.ftp.handle(
        OTHER,
        &req(10, op::CREATE_DIRECTORY, 0, 0, b"logs"),
        0.0,
        &mut f.params,
    );
    assert_eq!(nak(&other[0]), Some(FtpError::FileExists));
    // The write counts once: a repeated WriteFile is not appended twice (same offset anyway), and
    // its reply is the cached one.
    let s = f.open(op::CREATE_FILE, "logs/a.bin");
    let w = req(f.seq + 2, op::WRITE_FILE, s, 0, b"abc");
    let r1 = f.ftp.handle(GCS, &w, 0.0, &mut f.params);
    let r2 = f.ftp.handle(GCS, &w, 0.0, &mut f.params);
    assert_eq!(r1, r2);
    assert_eq!(r1[0].data(), &3u32.to_le_bytes());
    // A different request with the same sequence number (MAVSDK starts each operation at 0) runs.
    std::fs::write(f.dir.join("one"), b"1").unwrap();
    std::fs::write(f.dir.join("two"), b"2").unwrap();
    let one = f.ftp.handle(
        GCS,
        &req(0, op::CALC_FILE_CRC32, 0, 0, b"one"),
        0.0,
        &mut f.params,
    );
    let two = f.ftp.handle(
        GCS,
        &req(0, op::CALC_FILE_CRC32, 0, 0, b"two"),
        0.0,
        &mut f.params,
    );
    assert_eq!(one[0].data(), &crc32part(b"1", 0).to_le_bytes());
    assert_eq!(two[0].data(), &crc32part(b"2", 0).to_le_bytes());
}

#[test]
fn create_write_read_back_truncate_rename_remove() {
    let mut f = fixture("write");
    assert_eq!(f.send(op::CREATE_DIRECTORY, 0, 0, b"/fs").opcode(), op::ACK);
    assert_eq!(
        nak(&f.send(op::CREATE_DIRECTORY, 0, 0, b"/fs")),
        Some(FtpError::FileExists)
    );
    let s = f.open(op::CREATE_FILE, "/fs/data.bin");
    let data: Vec<u8> = (0..600u32).map(|i| (i * 7 % 251) as u8).collect();
    for (k, chunk) in data.chunks(MAX_DATA).enumerate() {
        let r = f.send(op::WRITE_FILE, s, (k * MAX_DATA) as u32, chunk);
        assert_eq!(r.data(), &(chunk.len() as u32).to_le_bytes());
    }
    f.send(op::TERMINATE_SESSION, s, 0, b"");
    assert_eq!(std::fs::read(f.dir.join("fs/data.bin")).unwrap(), data);
    let crc = f.send(op::CALC_FILE_CRC32, 0, 0, b"/fs/data.bin");
    assert_eq!(crc.data(), &crc32part(&data, 0).to_le_bytes());
    // Truncate to 100, rename, remove.
    assert_eq!(
        f.send(op::TRUNCATE_FILE, 0, 100, b"/fs/data.bin").opcode(),
        op::ACK
    );
    assert_eq!(
        std::fs::metadata(f.dir.join("fs/data.bin")).unwrap().len(),
        100
    );
    assert_eq!(
        f.send(op::RENAME, 0, 0, b"/fs/data.bin\0/fs/b.bin")
            .opcode(),
        op::ACK
    );
    assert!(f.dir.join("fs/b.bin").exists() && !f.dir.join("fs/data.bin").exists());
    assert_eq!(
        nak(&f.send(op::RENAME, 0, 0, b"/fs/b.bin")),
        Some(FtpError::FailErrno)
    );
    assert_eq!(
        nak(&f.send(op::REMOVE_DIRECTORY, 0, 0, b"/fs")),
        Some(FtpError::FailErrno),
        "not empty"
    );
    assert_eq!(
        f.send(op::REMOVE_FILE, 0, 0, b"/fs/b.bin").opcode(),
        op::ACK
    );
    assert_eq!(
        nak(&f.send(op::REMOVE_FILE, 0, 0, b"/fs/b.bin")),
        Some(FtpError::FileNotFound)
    );
    assert_eq!(f.send(op::REMOVE_DIRECTORY, 0, 0, b"/fs").opcode(), op::ACK);
    // A read-only session does not write.
    let s = f.open(op::OPEN_FILE_RO, "etc/hello.txt");
    assert_eq!(
        nak(&f.send(op::WRITE_FILE, s, 0, b"x")),
        Some(FtpError::FailErrno)
    );
    assert_eq!(
        std::fs::read(f.dir.join("etc/hello.txt")).unwrap(),
        b"hello, vehicle\n"
    );
}

#[test]
fn crc32_is_px4s_crc32part() {
    // PX4's crc32part starts at 0 and does not invert: zlib's CRC-32 of "123456789" is 0xCBF43926;
    // crc32part's is 0x2DFD2D88.
    assert_eq!(crc32part(b"123456789", 0), 0x2DFD_2D88);
    assert_eq!(crc32part(b"", 0), 0);
}

#[test]
fn list_directory_in_pages() {
    let mut f = fixture("list");
    for i in 0..30 {
        std::fs::write(f.dir.join(format!("etc/file_{i:02}.txt")), vec![0u8; i]).unwrap();
    }
    std::fs::create_dir(f.dir.join("etc/sub")).unwrap();
    let r = f.send(op::LIST_DIRECTORY, 0, 0, b"/");
    assert_eq!(r.data(), b"Detc\0");
    let mut names = Vec::new();
    let mut offset = 0;
    loop {
        let r = f.send(op::LIST_DIRECTORY, 0, offset, b"/etc");
        if nak(&r) == Some(FtpError::Eof) {
            break;
        }
        assert_eq!(r.opcode(), op::ACK);
        for e in r.data().split(|&b| b == 0).filter(|e| !e.is_empty()) {
            names.push(String::from_utf8(e.to_vec()).unwrap());
            offset += 1;
        }
    }
    assert_eq!(names.len(), 32);
    assert_eq!(names[0], "Ffile_00.txt\t0");
    assert_eq!(names[29], "Ffile_29.txt\t29");
    assert!(names.contains(&"Fhello.txt\t15".to_string()));
    assert!(names.contains(&"Dsub".to_string()));
    assert_eq!(
        nak(&f.send(op::LIST_DIRECTORY, 0, 0, b"/etc/sub")),
        Some(FtpError::Eof),
        "empty"
    );
    assert_eq!(
        nak(&f.send(op::LIST_DIRECTORY, 0, 0, b"/nope")),
        Some(FtpError::FileNotFound)
    );
}

#[test]
fn burst_read_streams_the_file_then_eof() {
    let mut f = fixture("burst");
    let data: Vec<u8> = (0..1000u32).map(|i| (i % 256) as u8).collect();
    std::fs::write(f.dir.join("big.bin"), &data).unwrap();
    let s = f.open(op::OPEN_FILE_RO, "big.bin");
    let seq = f.seq + 2;
    let r = f.ftp.handle(
        GCS,
        &req(seq, op::BURST_READ_FILE, s, 100, &[]),
        0.0,
        &mut f.params,
    );
    // 900 bytes in 239-byte packets: 4 data packets, then the EOF NAK.
    assert_eq!(r.len(), 5);
    let mut got = Vec::new();
    for (k, p) in r.iter().enumerate() {
        assert_eq!(p.seq(), seq + 1 + k as u16);
        assert_eq!(p.req_opcode(), op::BURST_READ_FILE);
        assert_eq!(p.session(), s);
        if k < 4 {
            assert_eq!(p.offset() as usize, 100 + got.len());
            got.extend_from_slice(p.data());
            assert!(!p.burst_complete());
        }
    }
    assert_eq!(got, &data[100..]);
    assert_eq!(nak(&r[4]), Some(FtpError::Eof));
    assert!(r[4].burst_complete());
    // The burst size the client asks for.
    let r = f.ftp.handle(
        GCS,
        &req(seq + 20, op::BURST_READ_FILE, s, 0, &[0; 80]),
        0.0,
        &mut f.params,
    );
    assert_eq!(r[0].size(), 80);
    assert_eq!(
        nak(&f.send(op::BURST_READ_FILE, 9, 0, b"")),
        Some(FtpError::InvalidSession)
    );
}

#[test]
fn a_large_burst_stops_after_a_chunk() {
    let mut f = fixture("chunk");
    std::fs::write(f.dir.join("big.bin"), vec![7u8; 100_000]).unwrap();
    let s = f.open(op::OPEN_FILE_RO, "big.bin");
    let r = f.ftp.handle(
        GCS,
        &req(f.seq + 2, op::BURST_READ_FILE, s, 0, &[]),
        0.0,
        &mut f.params,
    );
    let bytes: usize = r.iter().map(|p| p.data().len()).sum();
    assert!(
        bytes > BURST_CHUNK_BYTES && bytes <= BURST_CHUNK_BYTES + MAX_DATA,
        "{bytes}"
    );
    let last = r.last().unwrap();
    assert!(last.burst_complete() && last.opcode() == op::ACK);
    assert!(r[..r.len() - 1].iter().all(|p| !p.burst_complete()));
}

#[test]
fn paths_out_of_the_root_are_protected_and_change_nothing() {
    let mut f = fixture("escape");
    let outside =
        std::env::temp_dir().join(format!("gustpilot-ftp-unit-outside-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&outside);
    std::fs::create_dir_all(&outside).unwrap();
    std::fs::write(outside.join("secret"), b"keep").unwrap();
    std::os::unix::fs::symlink(&outside, f.dir.join("out")).unwrap();
    let before = f.tree();
    let escapes: &[&[u8]] = &[
        b"../x",
        b"/../etc/passwd",
        b"etc/../../x",
        b"out/secret",
        b"out/new",
        b"..",
    ];
    for &path in escapes {
        for opcode in [
            op::OPEN_FILE_RO,
            op::CREATE_FILE,
            op::OPEN_FILE_WO,
            op::REMOVE_FILE,
            op::CREATE_DIRECTORY,
            op::REMOVE_DIRECTORY,
            op::TRUNCATE_FILE,
            op::CALC_FILE_CRC32,
            op::LIST_DIRECTORY,
        ] {
            let r = f.send(opcode, 0, 0, path);
            assert_eq!(
                nak(&r),
                Some(FtpError::FileProtected),
                "opcode {opcode} {}",
                String::from_utf8_lossy(path)
            );
        }
        let mut both = b"etc/hello.txt\0".to_vec();
        both.extend_from_slice(path);
        assert_eq!(
            nak(&f.send(op::RENAME, 0, 0, &both)),
            Some(FtpError::FileProtected)
        );
    }
    // The root itself is not removed or renamed.
    assert_eq!(
        nak(&f.send(op::REMOVE_DIRECTORY, 0, 0, b"/")),
        Some(FtpError::FileProtected)
    );
    assert_eq!(
        nak(&f.send(op::RENAME, 0, 0, b"/\0/x")),
        Some(FtpError::FileProtected)
    );
    assert_eq!(f.tree(), before);
    assert_eq!(std::fs::read(outside.join("secret")).unwrap(), b"keep");
    assert_eq!(std::fs::read_dir(&outside).unwrap().count(), 1);
    assert_eq!(f.ftp.open_sessions(), 0);
    std::fs::remove_dir_all(outside).unwrap();
}

#[test]
fn param_pck_is_the_parameter_table_read_only_as_a_file() {
    let mut f = fixture("parampck");
    let before = f.tree();
    let s = f.open(op::OPEN_FILE_RO, "@PARAM/param.pck?withdefaults=1");
    let mut data = Vec::new();
    loop {
        let r = f.send(op::READ_FILE, s, data.len() as u32, b"");
        if nak(&r) == Some(FtpError::Eof) {
            break;
        }
        assert_eq!(r.opcode(), op::ACK);
        data.extend_from_slice(r.data());
    }
    assert_eq!(f.send(op::TERMINATE_SESSION, s, 0, b"").opcode(), op::ACK);
    let pck = param_pck::decode(&data).unwrap();
    assert_eq!(pck.magic, param_pck::MAGIC_WITH_DEFAULTS);
    assert_eq!(pck.entries.len(), f.params.len());
    for (e, d) in pck.entries.iter().zip(f.params.defs()) {
        assert_eq!((e.name.as_str(), e.value), (d.name, d.value));
    }
    // a refused query; the root is untouched (nothing named @PARAM appears)
    let r = f.send(op::OPEN_FILE_RO, 0, 0, b"@PARAM/param.pck?withdefaults=2");
    assert_eq!(nak(&r), Some(FtpError::FailErrno));
    assert_eq!(f.tree(), before);
}

#[test]
fn a_param_pck_upload_sets_the_table_when_the_session_ends() {
    let mut f = fixture("parampckup");
    let before = f.tree();
    let name = b"NAV_ACC_RAD";
    let mut body = vec![4u8, ((name.len() - 1) as u8) << 4];
    body.extend_from_slice(name);
    body.extend_from_slice(&7.5f32.to_le_bytes());
    let mut file = param_pck::MAGIC.to_le_bytes().to_vec();
    file.extend_from_slice(&1u16.to_le_bytes());
    file.extend_from_slice(&((6 + body.len()) as u16).to_le_bytes());
    file.extend_from_slice(&body);
    let s = f.open(op::CREATE_FILE, "@PARAM/param.pck");
    let (a, b) = file.split_at(5);
    assert_eq!(f.send(op::WRITE_FILE, s, 0, a).opcode(), op::ACK);
    assert_eq!(f.send(op::WRITE_FILE, s, 5, b).opcode(), op::ACK);
    assert_ne!(
        f.params.get_f32("NAV_ACC_RAD"),
        Some(7.5),
        "set before the end"
    );
    assert_eq!(f.send(op::TERMINATE_SESSION, s, 0, b"").opcode(), op::ACK);
    assert_eq!(f.params.get_f32("NAV_ACC_RAD"), Some(7.5));
    // a truncated upload: NAK Fail at the end, nothing set
    let s = f.open(op::CREATE_FILE, "@PARAM/param.pck");
    let mut other = file.clone();
    let n = other.len();
    other[n - 4..].copy_from_slice(&9.5f32.to_le_bytes());
    assert_eq!(
        f.send(op::WRITE_FILE, s, 0, &other[..n - 1]).opcode(),
        op::ACK
    );
    assert_eq!(
        nak(&f.send(op::TERMINATE_SESSION, s, 0, b"")),
        Some(FtpError::Fail)
    );
    assert_eq!(f.params.get_f32("NAV_ACC_RAD"), Some(7.5));
    // a gap in the writes fails at once
    let s = f.open(op::CREATE_FILE, "@PARAM/param.pck");
    assert_eq!(
        nak(&f.send(op::WRITE_FILE, s, 3, b"xx")),
        Some(FtpError::Fail)
    );
    assert_eq!(f.tree(), before);
}

#[test]
fn an_open_takes_the_id_it_asks_for_when_free() {
    // pymavlink's MAVFTP after a download of session 0: it counts its id up to 1, opens with 1 and
    // may send WriteFile under 1 before the CreateFile ACK comes.
    let mut f = fixture("asked-id");
    let s = f.open(op::OPEN_FILE_RO, "/etc/hello.txt");
    assert_eq!(s, 0);
    assert_eq!(f.send(op::TERMINATE_SESSION, s, 0, b"").opcode(), op::ACK);
    let r = f.send(op::CREATE_FILE, 1, 0, b"/etc/up.bin");
    assert_eq!((r.opcode(), r.session()), (op::ACK, 1), "{r:?}");
    let r = f.send(op::WRITE_FILE, 1, 0, b"abc");
    assert_eq!((r.opcode(), r.session()), (op::ACK, 1), "{r:?}");
    assert_eq!(
        nak(&f.send(op::WRITE_FILE, 0, 0, b"x")),
        Some(FtpError::InvalidSession)
    );
    assert_eq!(f.send(op::TERMINATE_SESSION, 1, 0, b"").opcode(), op::ACK);
    assert_eq!(std::fs::read(f.dir.join("etc/up.bin")).unwrap(), b"abc");
    // An id in use: the lowest free one.
    assert_eq!(
        f.send(op::OPEN_FILE_RO, 7, 0, b"/etc/hello.txt").session(),
        7
    );
    assert_eq!(
        f.send(op::OPEN_FILE_RO, 7, 0, b"/etc/hello.txt").session(),
        0
    );
    assert_eq!(
        f.send(op::OPEN_FILE_RO, 7, 0, b"/etc/hello.txt").session(),
        1
    );
}
