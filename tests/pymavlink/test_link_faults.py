"""Link faults on demand (`sim --link-loss P --link-delay A..B`): real time, wall-clock latency and
seeded loss on every link, both directions."""

import time

import pytest

import mav


@pytest.mark.vehicle_args("--link-delay", "150ms")
def test_link_delay_adds_latency_both_ways(vehicle):
    conn = vehicle.connect_gcs()
    rtts = []
    for seq in range(3):
        t0 = time.monotonic()
        with conn.send_lock:
            conn.mav.ping_send(int(time.time() * 1e6), seq, 0, 0)
        reply = mav.recv(conn, "PING", 3.0, lambda m, s=seq: m.seq == s)
        assert reply is not None, "no PING reply with 150 ms of added latency"
        rtts.append(time.monotonic() - t0)
    assert min(rtts) >= 0.28, "round trips %r: 150 ms each way was not added" % rtts
    assert max(rtts) < 1.5, "round trips %r" % rtts


@pytest.mark.vehicle_args("--link-loss", "0.5", "--link-seed", "3")
def test_link_loss_drops_about_that_share_of_datagrams(vehicle):
    conn = vehicle.connect_gcs()
    list(mav.messages(conn, None, 0.5))
    n = sum(1 for _ in mav.messages(conn, "ATTITUDE", 4.0))
    rate = n / 4.0
    assert 15 * 0.25 <= rate <= 15 * 0.75, "ATTITUDE at %.1f Hz with half the datagrams lost (15 Hz sent)" % rate
