"""test_telemetry.py - every channel received over real LCM udpm (liblcm through ctypes) and
decoded, its contents checked against the command replies: the same step, the same
blobs, the same stimuli, the same state hash; a flux frame's array against `frame`."""
import select
import time

import pytest

import physarum
from conftest import LCM_URL, SMALL, harness

PREFIX = "TT_"
MASK = 0xFFFFFFFFFFFFFFFF


@pytest.fixture(scope="module")
def setup():
    d = harness.Daemon(SMALL, prefix=PREFIX)
    tele = physarum.Telemetry(LCM_URL, prefix=PREFIX, lcm_queue=256)
    c = physarum.Client(d.endpoint, name="tele")
    yield d, c, tele
    c.close()
    tele.close()
    d.stop()


def test_blobs_are_the_step_replys(setup):
    _, c, tele = setup
    r = c.step(10)
    m = tele.wait_for("BLOBS", lambda m: m.step == r["step"])
    assert m.channel == PREFIX + "BLOBS" and m.size > 0 and m.recv_utime > 0
    assert m.msg.strays == r["strays"] and m.msg.nblobs == len(r["blobs"])
    for got, want in zip(m.msg.blobs, r["blobs"]):
        for f in ("id", "parent", "count", "area", "cx", "cy", "x0", "y0", "x1", "y1",
                  "eccentricity", "vx", "vy", "born"):
            assert getattr(got, f) == want[f], f
        assert list(got.absorbed) == want["absorbed"]
    assert m.msg.particles == c.status()["particles"]
    assert tele.latest("BLOBS").step >= r["step"]


def test_status_carries_the_state_hash_and_instance(setup):
    _, c, tele = setup
    r = c.step(10)
    st = c.status(hash=True)
    m = tele.wait_for("STATUS", lambda m: m.step == r["step"])
    assert m.msg.state_hash & MASK == int(r["state_hash"], 16) == int(st["state_hash"], 16)
    assert m.msg.instance_id & MASK == int(r["instance"], 16)
    assert m.msg.config_hash & MASK == int(st["config_hash"], 16)
    assert (m.msg.mode, m.msg.particles, m.msg.seed) == ("lockstep", st["particles"], st["seed"])


def test_stimuli_are_the_lists(setup):
    _, c, tele = setup
    c.clear()
    a = c.attract(30, 40, radius=4, value=6)["stimulus"]
    p = c.irradiate_polygon([[10, 10], [40, 12], [20, 35]], weight=0.3)["stimulus"]
    m = tele.wait_for("STIMULI", lambda m: {s.id for s in m.msg.items} == {a, p}, timeout=5)
    listed = {s["stimulus"]: s for s in c.list()["stimuli"]}
    for s in m.msg.items:
        want = listed[s.id]
        assert (s.kind, s.shape, s.owner, s.placed, s.expires) == (
            want["kind"], want["shape"], want["owner"], want["placed"], want["expires"])
        if s.shape == "polygon":
            assert [[x, y] for x, y in zip(s.vx, s.vy)] == want["geometry"]
            assert s.weight == want["weight"]
        else:
            assert [s.x, s.y, s.r] == [want["geometry"][0], want["geometry"][1],
                                       want["geometry"][4]]
            assert (s.value, s.covered) == (want["value"], want["covered"])
    c.clear()


def test_events_record_commands_and_refusals(setup):
    _, c, tele = setup
    r = c.attract(50, 50)
    m = tele.wait_for("EVENTS", lambda m: m.msg.command == "attract" and m.step == r["step"])
    assert (m.msg.client, m.msg.result) == ("tele", "ok")
    with pytest.raises(physarum.CommandError):
        c.remove(999)
    m = tele.wait_for("EVENTS", lambda m: m.msg.command == "remove")
    assert m.msg.result == "not_found" and "999" in m.msg.args
    c.clear()


def test_a_flux_frame_is_the_frame_reply(setup):
    _, c, tele = setup
    c.telemetry(frame_every=10)
    try:
        r = c.step(10)
        m = tele.wait_for("FLUX", lambda m: m.step == r["step"])
        f = physarum.Frame.of(m)
        reply = c.frame(downsample=f.downsample)  # lockstep: still that step
        g = physarum.Frame.of(reply)
        assert (f.step, f.width, f.height, f.x0, f.y0) == (g.step, g.width, g.height, 0, 0)
        assert f.auto_scale and f.scale == g.scale
        assert f.array.shape == (120, 120) and (f.array == g.array).all()
        assert f.array.sum() > 0
    finally:
        c.telemetry(frame_every=0)


def test_every_channel_was_decoded_and_nothing_skipped(setup):
    _, _, tele = setup
    assert set(tele.latest()) == set(physarum.CHANNELS)
    assert tele.stats["skipped"] == 0 and tele.stats["decoded"] > 10


def test_callbacks_iterator_and_latest(setup):
    _, c, tele = setup
    got = []
    fn = tele.on("BLOBS", lambda m: got.append(m.step))
    tele.drain()
    r = c.step(30)
    steps = [m.step for m in tele.messages(timeout=0.5, kinds=("BLOBS",))]
    tele.off("BLOBS", fn)
    assert steps[-3:] == [r["step"] - 20, r["step"] - 10, r["step"]]
    assert got[-3:] == steps[-3:]
    assert tele.latest("BLOBS").step == r["step"]
    assert set(tele.latest()) >= {"BLOBS", "STATUS"}


def test_the_iterator_ends_when_nothing_comes():
    with physarum.Telemetry(LCM_URL, prefix="NOBODY_") as quiet:
        t0 = time.monotonic()
        assert list(quiet.messages(timeout=0.3)) == []
        assert 0.25 < time.monotonic() - t0 < 3.0
        assert quiet.get(timeout=0.1) is None


def test_a_background_thread_and_fileno(setup):
    _, c, tele = setup
    r, w, _ = select.select([tele.fileno()], [], [], 2.0)  # STATUS at 20 Hz
    assert r
    tele.start()
    try:
        got = []
        tele.on("STATUS", got.append)
        r = c.step(10)
        m = tele.wait_for("BLOBS", lambda m: m.step == r["step"])
        assert m.step == r["step"]
        st = tele.wait_for("STATUS", lambda m: m.step == r["step"])  # 20 Hz, on the thread
        time.sleep(0.1)
        assert st in got
        assert tele.get(timeout=2) is not None
    finally:
        tele.stop()


def test_channels_can_be_chosen_and_checked():
    with pytest.raises(ValueError, match="unknown channel"):
        physarum.Telemetry(LCM_URL, channels=("BLOB",))
    with pytest.raises(ValueError, match="prefix"):
        physarum.Telemetry(LCM_URL, prefix="\x1b[2J")


def test_an_lcm_that_cannot_start_is_said():
    with pytest.raises(OSError, match="LCM could not start"):
        physarum.Telemetry("nosuch://provider")


def test_a_failing_callback_is_counted_and_the_others_still_run(setup):
    _, c, tele = setup
    seen = []

    def bad(m):
        raise ValueError("a bug in a callback")

    def recursive(m):
        tele.handle(0)  # not allowed from inside: RuntimeError, counted

    tele.on("BLOBS", bad)
    tele.on("BLOBS", recursive)
    tele.on("BLOBS", seen.append)
    before = tele.stats["callback_errors"]
    try:
        r = c.step(10)
        tele.wait_for("BLOBS", lambda m: m.step == r["step"])
    finally:
        for fn in (bad, recursive, seen.append):
            tele.off("BLOBS", fn)
    assert seen and tele.stats["callback_errors"] >= before + 2
    assert "callback" in tele.last_error


def test_unread_queue_is_bounded_by_bytes(setup):
    """Nobody reading: the queue keeps at most queue_bytes of messages as they came (a
    count alone let 64 MB forged datagrams pile up 627 MB each), the oldest dropped."""
    d, _, _ = setup
    tele = physarum.Telemetry(LCM_URL, prefix=PREFIX, queue=1000, queue_bytes=2_000,
                              lcm_queue=256)
    try:
        tele.start()
        time.sleep(1.5)  # STATUS at 20 Hz, a few hundred bytes each
        with tele._lock:
            held = [m.size for m in tele._queue]
        assert sum(held) <= 2_000, held
        assert tele.stats["decoded"] > len(held) and tele.stats["dropped"] > 0, tele.stats
    finally:
        tele.close()
