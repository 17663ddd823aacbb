"""test_spoof.py - hostile telemetry on a live daemon's channels, published by a spoofer of
its own process with the real transport (tests/adversary/lcm_spoof, and datagrams made
here sent through it): physarum.Telemetry skips every one, counted by reason, decodes the
daemon's own meanwhile, and its memory stays flat over more than 10,000 of them;
physarum.decode raises DecodeError on each."""
import json
import math
import os
import struct
import subprocess
import tempfile
import time

import physarum
from physarum.lcm import Lcm
from conftest import LCM_URL, SANITIZED, SMALL, TOOLS, harness

PREFIX = "SP_"
# Growth allowed over 10,000+ hostile datagrams once warm. Measured: 16 to 104 KiB (and 4
# to 28 KiB a round over five rounds); keeping each skipped datagram grew it by 5.8 MiB.
RSS_BOUND_KIB = 1024 if not SANITIZED else 4096
CONFIG = dict(SMALL, run={"mode": "running", "rate": 100},
              telemetry={"blobs_every": 5, "status_hz": 10, "frame_hz": 2})


def rss_kib():
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))


def spoof(channel, payload, count, rate, *args):
    p = subprocess.run([TOOLS["lcm_spoof"], LCM_URL, PREFIX + channel, payload, str(count),
                        str(rate)] + [str(a) for a in args], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0, (payload, p.stdout, p.stderr)
    return json.loads(p.stdout)["sent"]


def crafted(tmp):
    """Datagrams lcm_spoof does not make, as files for its `file` payload: (channel, path)."""
    out = []

    def save(name, channel, data):
        path = os.path.join(tmp, name)
        with open(path, "wb") as f:
            f.write(data)
        out.append((channel, path))

    ss = physarum.stimuli_t()
    s = physarum.stimulus_t()
    s.kind, s.shape, s.owner = "light", "polygon", "x"
    s.vx, s.vy, s.nverts = [1.0] * 3, [2.0] * 3, 3
    ss.items, ss.count = [s], 1
    data = bytearray(ss.encode())
    # stimulus_t.nverts: after the fingerprint, utime, step, count (28 bytes), the id (4),
    # kind "light" (4 + 6), shape "polygon" (4 + 8) and five doubles (40)
    i = 28 + 4 + 10 + 12 + 40
    assert struct.unpack_from(">i", data, i)[0] == 3
    struct.pack_into(">i", data, i, -3)
    save("negative-nverts", "STIMULI", bytes(data))
    ev = physarum.event_t()
    ev.client, ev.command, ev.args, ev.result, ev.message = "c", "attract", "{}", "ok", "m"
    data = bytearray(ev.encode())
    data[-1] = ord("!")  # the last string's NUL
    save("no-nul", "EVENTS", bytes(data))
    st = physarum.status_t()
    st.mode = "running"
    save("trailing", "STATUS", st.encode() + b"\x00" * 16)
    save("cut", "STATUS", st.encode()[:60])
    save("random", "BLOBS", physarum.blobs_t._get_packed_fingerprint() + os.urandom(600))
    save("wrong-type", "FLUX", st.encode())
    return out


class Watch:
    """What decoded BLOBS held: a spoofed descriptor must never be among them."""

    def __init__(self, tele):
        self.bad, self.decoded = [], 0
        tele.on("BLOBS", self.blobs)

    def blobs(self, m):
        self.decoded += 1
        for b in m.msg.blobs:
            if not (math.isfinite(b.cx) and math.isfinite(b.cy)) or b.count == 2**31 - 1:
                self.bad.append(b)


def settle(tele, skipped, timeout=5.0):
    """Waits until the receiver has skipped `skipped` in all (or timeout seconds)."""
    deadline = time.monotonic() + timeout
    while tele.stats["skipped"] < skipped and time.monotonic() < deadline:
        time.sleep(0.02)


def attack(tele, tmp, scale):
    """One round of every kind of hostile datagram, 1,030 times scale in all; returns how
    many were sent (each must be skipped)."""
    n, start = 0, tele.stats["skipped"]
    for channel, payload in (("BLOBS", "huge-blobs"), ("BLOBS", "truncated-blobs"),
                             ("STIMULI", "huge-stimuli"), ("STIMULI", "truncated-stimuli"),
                             ("FLUX", "huge-frame")):
        n += spoof(channel, payload, 150 * scale, 4000)
        settle(tele, start + n, 1.0)
    n += spoof("BLOBS", "nan-blobs", 100 * scale, 4000)
    for channel, path in crafted(tmp):
        n += spoof(channel, "file", 30 * scale, 4000, path)
    settle(tele, start + n)
    return n


def test_spoofed_datagrams_are_skipped_and_memory_stays_flat():
    d = harness.Daemon(CONFIG, prefix=PREFIX)
    # A queue of 16: the daemon's own messages fill it at once, so that what it holds is
    # the same before and after (nobody reads it here).
    tele = physarum.Telemetry(LCM_URL, prefix=PREFIX, queue=16, lcm_queue=4096)
    watch = Watch(tele)
    tmp = tempfile.TemporaryDirectory()
    tele.start()
    try:
        time.sleep(0.5)
        sent = attack(tele, tmp.name, 1)  # warm: every path taken once
        assert tele.stats["skipped"] >= 0.95 * sent, (sent, tele.stats)
        before_rss, before = rss_kib(), dict(tele.stats)
        decoded_before = watch.decoded
        sent = attack(tele, tmp.name, 11)  # 11,330: 10,000 even if some are lost
        after_rss = rss_kib()
        skipped = tele.stats["skipped"] - before["skipped"]
        print(f"sent {sent} hostile datagrams, skipped {skipped}; RSS {before_rss} -> "
              f"{after_rss} KiB; {watch.decoded - decoded_before} real BLOBS decoded meanwhile")
        print("skipped by reason:", {k: {r: n for r, n in v.items() if n}
                                     for k, v in tele.stats["skipped_by"].items()})
        assert skipped >= 10000 and skipped >= 0.95 * sent, (sent, skipped)
        assert after_rss - before_rss < RSS_BOUND_KIB, (before_rss, after_rss)
        by = tele.stats["skipped_by"]
        assert by["BLOBS"]["count"] and by["BLOBS"]["invariant"] and by["STIMULI"]["count"]
        assert by["FLUX"]["count"] and by["FLUX"]["fingerprint"] and by["EVENTS"]["string"]
        assert by["STATUS"]["trailing"] and by["STATUS"]["truncated"]
        assert watch.bad == [] and watch.decoded > decoded_before  # the daemon's still come
        assert tele.stats["callback_errors"] == 0 and tele._lcm.handler_errors == 0
    finally:
        tele.close()
        d.stop()


def test_decode_raises_on_each_spoofed_datagram():
    # The same datagrams captured raw, with liblcm alone: each is a DecodeError.
    raw = []
    lcm = Lcm(LCM_URL)
    lcm.subscribe(PREFIX + "(BLOBS|STIMULI|FLUX)", lambda ch, data, t: raw.append((ch, data)))
    types = {PREFIX + k: v for k, v in physarum.CHANNELS.items()}
    for channel, payload in (("BLOBS", "huge-blobs"), ("BLOBS", "truncated-blobs"),
                             ("BLOBS", "nan-blobs"), ("STIMULI", "huge-stimuli"),
                             ("STIMULI", "truncated-stimuli"), ("FLUX", "huge-frame")):
        spoof(channel, payload, 1, 0)
        deadline = time.monotonic() + 2
        n = len(raw)
        while len(raw) == n and time.monotonic() < deadline:
            lcm.handle(0.1)
        assert len(raw) == n + 1, payload
        try:
            physarum.decode(types[raw[-1][0]], raw[-1][1])
        except physarum.DecodeError as e:
            assert e.reason in ("count", "truncated", "invariant"), (payload, str(e))
        else:
            raise AssertionError(f"{payload} decoded")
    lcm.close()


def test_a_plausible_forgery_decodes_and_a_hostile_string_prints_escaped():
    # What passes every check may still be forged (PROTOCOL.md "Trust"): it decodes, and
    # its strings are printed through physarum.escape.
    with physarum.Telemetry(LCM_URL, prefix=PREFIX, channels=("STATUS", "BLOBS")) as tele:
        spoof("STATUS", "evil-status", 1, 0)
        m = tele.wait_for("STATUS", timeout=3)
        assert "\x1b" in m.msg.mode and "\x1b" not in physarum.escape(m.msg.mode)
        assert physarum.escape(m.msg.mode).startswith("\\x1b]0;pwned")
        spoof("BLOBS", "goal", 1, 0, 100, 60)
        m = tele.wait_for("BLOBS", timeout=3)
        assert (m.msg.blobs[0].cx, m.msg.blobs[0].cy) == (100, 60)
