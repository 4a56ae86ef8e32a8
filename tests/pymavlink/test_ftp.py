"""MAVLink FTP against the real vehicle (`gustpilot sim --ftp-root DIR`): pymavlink's MAVFTP client
(MAVProxy's ftp module logic) lists, downloads (burst read), uploads and checks the CRC; raw requests
check PX4's replies (mavlink_ftp.cpp) to bad input: a path out of the root, an oversized read, a
session that is not open, the session limit, a repeated request. Nothing outside the root changes."""

import os
import struct
import zlib

import pytest
from pymavlink import mavftp

import mav
from mav import mavlink

# PX4's opcodes and error codes (mavlink_ftp.h)
OPEN_RO, READ, CREATE, WRITE, REMOVE, MKDIR, RMDIR, OPEN_WO, TRUNCATE, RENAME, CRC32, BURST = (
    4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15,
)
TERMINATE, RESET = 1, 2
ACK, NAK = 128, 129
ERR_FAIL_ERRNO, ERR_INVALID_DATA_SIZE, ERR_INVALID_SESSION, ERR_NO_SESSIONS, ERR_EOF = 2, 3, 4, 5, 6
ERR_FILE_EXISTS, ERR_FILE_PROTECTED, ERR_FILE_NOT_FOUND = 8, 9, 10
MAX_DATA = 239


def px4_crc32(data: bytes) -> int:
    """PX4's crc32part from 0: the IEEE polynomial without zlib's inversions."""
    return zlib.crc32(data, 0xFFFFFFFF) ^ 0xFFFFFFFF


def tree(*dirs):
    """Every path under `dirs` with its contents (None for directories, the target for links)."""
    out = {}
    for d in dirs:
        for base, subdirs, files in os.walk(d):
            for name in subdirs + files:
                p = os.path.join(base, name)
                if os.path.islink(p):
                    out[p] = "-> " + os.readlink(p)
                elif os.path.isdir(p):
                    out[p] = None
                else:
                    with open(p, "rb") as f:
                        out[p] = f.read()
    return out


@pytest.fixture
def served(tmp_path, start_vehicle):
    """A vehicle serving tmp_path/root (etc/hello.txt, a 20 kB file, fs/microsd/, a link out), and a
    directory beside it that must never change."""
    root = tmp_path / "root"
    outside = tmp_path / "outside"
    (root / "etc").mkdir(parents=True)
    (root / "fs" / "microsd").mkdir(parents=True)
    outside.mkdir()
    (outside / "secret").write_bytes(b"keep out")
    (root / "etc" / "hello.txt").write_bytes(b"hello, vehicle\n")
    (root / "big.bin").write_bytes(os.urandom(20_000))
    os.symlink(outside, root / "out")
    v = start_vehicle("--ftp-root", root)
    return v, root, outside


class Raw:
    """One FTP request at a time, matched to its reply by sequence number and request opcode."""

    def __init__(self, conn):
        self.conn = conn
        self.seq = 100

    def send(self, opcode, data=b"", session=0, offset=0, size=None, seq=None):
        if seq is None:
            self.seq += 1
            seq = self.seq
        size = len(data) if size is None else size
        payload = struct.pack("<HBBBBBBI", seq, session, opcode, size, 0, 0, 0, offset) + data
        payload = list(payload.ljust(251, b"\0"))
        self.conn.mav.file_transfer_protocol_send(0, self.conn.target_system, 1, payload)
        return seq

    def request(self, opcode, data=b"", **kw):
        seq = self.send(opcode, data, **kw)
        return self.reply(seq, opcode)

    def reply(self, seq, opcode, timeout=3.0):
        def ours(m):
            p = bytes(m.payload)
            return struct.unpack("<H", p[:2])[0] == (seq + 1) & 0xFFFF and p[5] == opcode

        m = mav.recv(self.conn, "FILE_TRANSFER_PROTOCOL", timeout, ours)
        assert m is not None, "no FTP reply to opcode %d seq %d" % (opcode, seq)
        p = bytes(m.payload)
        return {"opcode": p[3], "session": p[2], "size": p[4], "data": p[12 : 12 + p[4]], "raw": p}


def nak(r):
    assert r["opcode"] == NAK, "expected a NAK, got %r" % (r,)
    return r["data"][0]


def test_mavftp_lists_downloads_uploads_and_checks_the_crc(served, tmp_path):
    v, root, _ = served
    conn = v.connect_gcs()
    ftp = mavftp.MAVFTP(conn, conn.target_system, conn.target_component)

    ret = ftp.cmd_list(["/"])
    assert ret.error_code == mavftp.FtpError.Success, ret
    listing = {(e.name, e.is_dir, e.size_b) for e in ftp.list_result}
    assert ("etc", True, 0) in listing and ("fs", True, 0) in listing, listing
    assert ("big.bin", False, 20_000) in listing, listing
    assert not any(e.name == "out" for e in ftp.list_result), "a link is listed as skipped (PX4: S)"

    local = tmp_path / "big.copy"
    ret = ftp.cmd_get(["/big.bin", str(local)])
    assert ret.error_code == mavftp.FtpError.Success, ret
    ret = ftp.process_ftp_reply("OpenFileRO", timeout=10)
    assert ret.error_code == mavftp.FtpError.Success, ret
    assert local.read_bytes() == (root / "big.bin").read_bytes(), "burst read gave the file"

    upload = tmp_path / "upload.bin"
    upload.write_bytes(os.urandom(3_000))
    ret = ftp.cmd_put([str(upload), "/fs/microsd/upload.bin"])
    assert ret.error_code == mavftp.FtpError.Success, ret
    ret = ftp.process_ftp_reply("CreateFile", timeout=10)
    assert ret.error_code == mavftp.FtpError.Success, ret
    assert (root / "fs" / "microsd" / "upload.bin").read_bytes() == upload.read_bytes()

    # Read it back, and its CRC as PX4 computes it.
    raw = Raw(conn)
    r = raw.request(OPEN_RO, b"/fs/microsd/upload.bin")
    assert r["opcode"] == ACK and struct.unpack("<I", r["data"])[0] == 3_000
    session, back, offset = r["session"], b"", 0
    while True:
        r = raw.request(READ, session=session, offset=offset, size=MAX_DATA)
        if r["opcode"] == NAK:
            assert r["data"][0] == ERR_EOF
            break
        back += r["data"]
        offset += r["size"]
    assert back == upload.read_bytes()
    assert raw.request(TERMINATE, session=session)["opcode"] == ACK
    r = raw.request(CRC32, b"/fs/microsd/upload.bin")
    assert r["opcode"] == ACK
    assert struct.unpack("<I", r["data"])[0] == px4_crc32(upload.read_bytes())

    # AUTOPILOT_VERSION advertises FTP, as PX4 does.
    mav.expect_ack(conn, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    av = mav.recv(conn, "AUTOPILOT_VERSION", 2.0)
    assert av is not None and av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_FTP


def test_bad_ftp_requests_are_refused_as_px4_does_and_change_nothing(served):
    v, root, outside = served
    conn = v.connect_gcs()
    raw = Raw(conn)
    before = tree(root, outside)

    # Out of the root: `..`, through the link, for every path operation.
    for path in [b"../outside/secret", b"/etc/../../outside/secret", b"out/secret", b"out/new", b"/out"]:
        for opcode in [OPEN_RO, CREATE, OPEN_WO, REMOVE, MKDIR, RMDIR, TRUNCATE, CRC32]:
            assert nak(raw.request(opcode, path)) == ERR_FILE_PROTECTED, (opcode, path)
        assert nak(raw.request(RENAME, b"etc/hello.txt\0" + path)) == ERR_FILE_PROTECTED, path
    assert nak(raw.request(RMDIR, b"/")) == ERR_FILE_PROTECTED, "the root itself stays"
    assert nak(raw.request(OPEN_RO, b"/etc/missing")) == ERR_FILE_NOT_FOUND
    assert nak(raw.request(MKDIR, b"/etc")) == ERR_FILE_EXISTS

    # An oversized read, a session nobody opened, past the end.
    r = raw.request(OPEN_RO, b"/etc/hello.txt")
    assert r["opcode"] == ACK
    s = r["session"]
    assert nak(raw.request(READ, session=s, size=MAX_DATA + 1)) == ERR_INVALID_DATA_SIZE
    assert nak(raw.request(READ, session=s, size=255)) == ERR_INVALID_DATA_SIZE
    assert nak(raw.request(READ, session=(s + 1) % 256)) == ERR_INVALID_SESSION
    assert nak(raw.request(WRITE, b"x", session=(s + 1) % 256)) == ERR_INVALID_SESSION
    assert nak(raw.request(BURST, session=(s + 7) % 256)) == ERR_INVALID_SESSION
    assert nak(raw.request(READ, session=s, offset=15)) == ERR_EOF
    r = raw.request(WRITE, b"overwrite", session=s)
    assert nak(r) == ERR_FAIL_ERRNO and r["data"][1] == 9, "a read-only session does not write (EBADF)"
    assert raw.request(READ, session=s, size=5)["data"] == b"hello"

    # The session limit (PX4: 3); ResetSessions frees them.
    opened = [raw.request(OPEN_RO, b"/big.bin") for _ in range(2)]
    assert all(r["opcode"] == ACK for r in opened)
    assert nak(raw.request(OPEN_RO, b"/big.bin")) == ERR_NO_SESSIONS
    assert raw.request(RESET)["opcode"] == ACK
    assert nak(raw.request(READ, session=s)) == ERR_INVALID_SESSION
    assert tree(root, outside) == before, "nothing changed on disk"

    # A repeated request (its ACK lost) gets the same reply, and runs once: no FileExists.
    seq = raw.send(MKDIR, b"/fs/new")
    first = raw.reply(seq, MKDIR)
    raw.send(MKDIR, b"/fs/new", seq=seq)
    again = raw.reply(seq, MKDIR)
    assert first["opcode"] == ACK and again["raw"] == first["raw"]
    assert (root / "fs" / "new").is_dir()


def test_mavsdk_ftp_lists_downloads_in_bursts_uploads_and_compares(served, tmp_path):
    """MAVSDK 4.1.0's ftp plugin (its own client, its own CRC32) on the offboard link."""
    import queue

    from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
    from mavsdk.plugins.ftp import FilesystemEntry, Ftp, FtpResult

    v, root, outside = served
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert sdk.add_any_connection("udpin://0.0.0.0:%d" % v.offboard_port) == ConnectionResult.SUCCESS
        system = sdk.first_autopilot(10.0)
        assert system is not None, "MAVSDK found no autopilot"
        ftp = Ftp(system)

        entries = {e.name: e for e in ftp.list_directory("/").entries}
        assert entries["etc"].entry_type == FilesystemEntry.EntryType.DIRECTORY, entries
        assert entries["big.bin"].entry_type == FilesystemEntry.EntryType.FILE
        assert entries["big.bin"].size_bytes == 20_000

        def transfer(start):
            done = queue.Queue()
            start(lambda result, progress, _: done.put(result) if result != FtpResult.NEXT else None)
            result = done.get(timeout=20)
            assert result == FtpResult.SUCCESS, result

        for burst in (True, False):
            dest = tmp_path / ("mavsdk-burst" if burst else "mavsdk-read")
            dest.mkdir()
            transfer(lambda cb: ftp.download_async("/big.bin", str(dest), burst, cb))
            assert (dest / "big.bin").read_bytes() == (root / "big.bin").read_bytes(), "burst %s" % burst

        up = tmp_path / "from-mavsdk.bin"
        up.write_bytes(os.urandom(1_234))
        transfer(lambda cb: ftp.upload_async(str(up), "/fs/microsd", cb))
        assert (root / "fs" / "microsd" / "from-mavsdk.bin").read_bytes() == up.read_bytes()
        # are_files_identical compares MAVSDK's CRC32 of the local file with the vehicle's.
        assert ftp.are_files_identical(str(up), "/fs/microsd/from-mavsdk.bin")
        assert not ftp.are_files_identical(str(up), "/big.bin")
        assert not (outside / "from-mavsdk.bin").exists()
    finally:
        sdk = None


def test_the_default_root_is_a_fresh_directory_removed_at_exit(start_vehicle):
    import tempfile
    from pathlib import Path

    v = start_vehicle()
    root = Path(tempfile.gettempdir()) / ("gustpilot-ftp-%d-%d" % (v.instance, v.proc.pid))
    assert (root / "fs" / "microsd").is_dir(), "default root %s" % root
    conn = v.connect_gcs()
    raw = Raw(conn)
    r = raw.request(3, b"/")  # ListDirectory
    assert r["opcode"] == ACK and r["data"] == b"Dfs\0", r
    assert raw.request(CREATE, b"/fs/microsd/x.bin")["opcode"] == ACK
    assert (root / "fs" / "microsd" / "x.bin").exists()
    assert v.stop() == 0
    assert not root.exists(), "the default root is removed when the vehicle stops"
