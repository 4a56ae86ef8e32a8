"""MAVLink 2 message signing with pymavlink's own implementation (`mav.setup_signing`): a key from a
file or from SETUP_SIGNING on the GCS link, and `--require-signing`, in which every unsigned or badly
signed command is refused (never acted on, never answered)."""

import os
import time

import mav
from mav import mavlink

UNSIGNED_TRIES = 20


def _refused(conn, watcher, sends, what):
    """Sends `sends` commands on `conn`; none may be acknowledged on conn or on the watcher's link."""
    for _ in range(sends):
        mav.send_command_long(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
        mav.send_command_long(conn, mavlink.MAV_CMD_DO_SET_MODE, 1, mav.MAIN_AUTO, mav.SUB_LAND)
        time.sleep(0.02)
    acks = [m for m in mav.messages(conn, "COMMAND_ACK", 2.0)]
    acks += [m for m in mav.messages(watcher, "COMMAND_ACK", 0.5)]
    assert not acks, "%s: %d of %d commands were acknowledged: %r" % (what, len(acks), 2 * sends, acks[:3])


def test_signed_commands_are_obeyed_and_every_unsigned_one_is_refused(start_vehicle, tmp_path):
    key = os.urandom(32)
    key_file = tmp_path / "signing.key"
    key_file.write_text(key.hex() + "\n")
    v = start_vehicle("--signing-key", str(key_file), "--require-signing")

    gcs = v.connect_gcs()
    gcs.setup_signing(key, sign_outgoing=True)  # from here pymavlink drops what is not signed with `key`
    mav.arm(gcs)  # the ACK and the heartbeats come back signed, or pymavlink would not see them
    mav.set_mode(gcs, mav.MAIN_POSCTL)

    # 100 % of unsigned commands refused: an unsigned client on the offboard link.
    unsigned = v.connect_offboard()
    _refused(unsigned, gcs, UNSIGNED_TRIES, "unsigned")
    # Signed with a wrong key.
    wrong = v.connect_offboard()
    wrong.setup_signing(os.urandom(32), sign_outgoing=True, allow_unsigned_callback=lambda *_: True)
    _refused(wrong, gcs, UNSIGNED_TRIES // 4, "wrong key")
    # A zeroed signature (the right key's frame with the signature bytes cleared).
    signer = mavlink.MAVLink(None, srcSystem=255, srcComponent=0)
    signer.signing.secret_key = key
    signer.signing.sign_outgoing = True
    signer.signing.timestamp = int((time.time() - 1420070400) * 100_000)
    frame = bytearray(
        signer.command_long_encode(gcs.target_system, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0).pack(signer)
    )
    frame[-6:] = b"\x00" * 6
    unsigned.write(bytes(frame))
    assert mav.recv(unsigned, "COMMAND_ACK", 1.5) is None, "a zeroed signature was acknowledged"

    hb = mav.wait_heartbeat(gcs, 3.0)
    assert hb is not None and mav.is_armed(hb), "disarmed by a refused command"
    assert hb.custom_mode == mav.MODE_POSCTL, "mode changed by a refused command: %s" % mav.mode_name(hb.custom_mode)
    # The signed link still works.
    mav.expect_ack(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)


def test_setup_signing_on_the_gcs_link_sets_the_key(start_vehicle):
    v = start_vehicle("--require-signing")
    gcs = v.connect_gcs()
    # No key yet: unsigned commands are refused.
    assert mav.command_long(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=1.5) is None
    key = os.urandom(32)
    ts = int((time.time() - 1420070400) * 100_000)
    with gcs.send_lock:
        gcs.mav.setup_signing_send(gcs.target_system, 1, key, ts)
    time.sleep(0.3)
    gcs.setup_signing(key, sign_outgoing=True)
    mav.arm(gcs)
