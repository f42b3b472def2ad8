"""Viewer taps (``bus.Tap``) over real Zenoh on loopback: decimated, silent while unwatched, and
outside the namespace so a recorder's ``<ns>/**`` never receives them."""

import threading
import time

import zenoh

from pipeline import bus


def _pair():
    port = bus.free_port()
    a = zenoh.open(bus.config(listen=[f"tcp/127.0.0.1:{port}"]))
    b = zenoh.open(bus.config(connect=[f"tcp/127.0.0.1:{port}"]))
    return a, b


def _wait(cond, timeout_s=10.0):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end and not cond():
        time.sleep(0.02)
    return cond()


def test_tap_sends_only_when_watched_and_at_most_its_rate():
    a, b = _pair()
    try:
        tap = bus.Tap(a, "laundry/camera/depth", bus.encoding("sensor_msgs/msg/Image"), rate_hz=20.0)
        assert tap.key == "_tap/laundry/camera/depth"
        # Unwatched: nothing is put.
        for i in range(50):
            tap.offer(b"x" * 1000, bus.attachment(i + 1, time.time_ns(), 7), time.time_ns())
        assert tap.sent == 0
        got, ns_got = [], []
        lock = threading.Lock()

        def on(sample):
            with lock:
                got.append(bus.parse_attachment(sample.attachment)[0])

        sub = b.declare_subscriber(bus.tap_key("laundry/**"), on)
        rec = b.declare_subscriber("laundry/**", lambda s: ns_got.append(str(s.key_expr)))
        assert _wait(lambda: tap.matched)
        # 1 s of a 500 Hz stream: about 20 copies go out, each with the stream's sequence number.
        t0 = time.monotonic()
        seq = 100
        while time.monotonic() - t0 < 1.0:
            seq += 1
            tap.offer(b"x" * 1000, bus.attachment(seq, time.time_ns(), 7), time.time_ns())
            time.sleep(0.002)
        assert _wait(lambda: len(got) >= tap.sent)
        assert 15 <= tap.sent <= 23, tap.sent
        assert got == sorted(got) and got[-1] - got[0] > 5 * len(got)   # gaps: what the tap skipped
        assert ns_got == []                                              # laundry/** never matches a tap
        sub.undeclare()
        assert _wait(lambda: not tap.matched)
        before = tap.sent
        tap.offer(b"x", bus.attachment(seq + 1, time.time_ns(), 7), time.time_ns() + 10**10)
        assert tap.sent == before
        rec.undeclare()
        tap.undeclare()
    finally:
        b.close()
        a.close()


def test_untapped_maps_tap_keys_back():
    assert bus.untapped("_tap/laundry/tf") == "laundry/tf"
    assert bus.untapped("laundry/tf") == "laundry/tf"
