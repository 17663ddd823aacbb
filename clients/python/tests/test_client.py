"""test_client.py - every method of physarum.Client against the real daemon, a refusal for
each error code of PROTOCOL.md, CURVE from physarum-keygen's files, timeouts, pipelining,
the thread guard and the lockstep run(); and fake daemons sending what physarumd never
does (ProtocolError, bounded memory, nothing left pending)."""
import os
import re
import resource
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
import tracemalloc

import msgpack
import pytest
import zmq

import physarum
from physarum import commands
from conftest import SANITIZED, SMALL, SOURCE, TOOLS, harness

METHODS = [c.name for c in commands.COMMANDS] + [
    f"{name}_{shape}" for name, shapes in commands.REGION_COMMANDS.items() for shape in shapes]
CALLED = set()  # the methods that got an ok reply, for the coverage check at the end


class Recorder(physarum.Client):
    """A Client noting which of its methods were answered."""


def _recorded(name):
    base = getattr(physarum.Client, name)

    def method(self, *args, **kw):
        reply = base(self, *args, **kw)
        CALLED.add(name)
        return reply

    return method


for _name in METHODS:
    setattr(Recorder, _name, _recorded(_name))


@pytest.fixture(scope="module")
def c(world):
    client = Recorder(world.endpoint, name="pytest")
    yield client
    client.close()


@pytest.fixture
def clean(c):
    """Each test starts without stimuli and in lockstep."""
    c.clear()
    c.lockstep()
    yield c
    c.clear()


def listed(c, sid):
    return next((s for s in c.list()["stimuli"] if s["stimulus"] == sid), None)


def refusal(code, fn, *args, **kw):
    with pytest.raises(physarum.CommandError) as e:
        fn(*args, **kw)
    assert e.value.code == code, str(e.value)
    assert e.value.message and e.value.reply["ok"] is False
    return e.value


# ---- every method ----------------------------------------------------------------------

def test_replies_are_plain_data_with_id_step_and_fields(clean):
    r = clean.status()
    assert isinstance(r, dict) and r["ok"] is True and isinstance(r["id"], int)
    assert r["mode"] == "lockstep" and r["width"] == 120 and r["particles"] == 800
    assert re.fullmatch(r"[0-9a-f]{16}", r["instance"]) and clean.instance == r["instance"]
    h = clean.status(hash=True)
    assert re.fullmatch(r"[0-9a-f]{16}", h["state_hash"]) and h["id"] == r["id"] + 1


def test_attract_and_every_field(clean):
    r = clean.attract(30, 40, radius=3, value=7, covered=1.5, capacity=100, expires=50)
    s = listed(clean, r["stimulus"])
    assert s["kind"] == "attract" and s["shape"] == "disc" and s["owner"] == "pytest"
    assert (s["value"], s["covered"], s["capacity"], s["expires"]) == (7, 1.5, 100, 50)
    assert s["geometry"][:2] == [30, 40] and s["geometry"][4] == 3
    assert listed(clean, clean.attract(10, 10)["stimulus"])["shape"] == "point"


def test_irradiate_and_its_shapes(clean):
    shapes = {
        clean.irradiate(shape="rect", x=0, y=0, w=10, h=20, weight=0.3)["stimulus"]: "rect",
        clean.irradiate_rect(5, 5, 10, 10, weight=0.4, expires=9)["stimulus"]: "rect",
        clean.irradiate_disc(50, 50, 8)["stimulus"]: "disc",
        clean.irradiate_polygon([[0, 0], [20, 0], [10, 15]], weight=0.2)["stimulus"]: "polygon",
    }
    for sid, shape in shapes.items():
        s = listed(clean, sid)
        assert s["kind"] == "light" and s["shape"] == shape
    assert listed(clean, min(shapes))["weight"] == 0.3


def test_move_change_remove(clean):
    sid = clean.irradiate_rect(5, 5, 10, 10)["stimulus"]
    assert clean.move(sid, 40, 45)["stimulus"] == sid
    assert listed(clean, sid)["geometry"][:2] == [40, 45]
    clean.change(sid, weight=0.25, w=12)
    s = listed(clean, sid)
    assert s["weight"] == 0.25 and s["geometry"][2] == 12
    assert clean.remove(sid)["stimulus"] == sid and listed(clean, sid) is None


def test_clear_all_or_by_owner(clean, world):
    clean.attract(10, 10)
    other = physarum.Client(world.endpoint, name="other")
    try:
        other.attract(20, 20)
        assert clean.clear(owner="other")["removed"] == 1
        assert [s["owner"] for s in clean.list()["stimuli"]] == ["pytest"]
        assert clean.clear()["removed"] == 1 and clean.list()["stimuli"] == []
    finally:
        other.close()


def test_place_add_blob_and_remove_particles(clean):
    n = clean.status()["particles"]
    r = clean.place(20)
    assert r["placed"] == 20 and r["particles"] == n + 20
    r = clean.place(10, where="shape", shape="disc", x=20, y=20, r=6)
    assert r["placed"] == 10
    assert clean.add_blob(90, 90, 30)["added"] == 30
    removed = 0
    removed += clean.remove_particles(shape="rect", x=0, y=0, w=1, h=1)["removed"]
    removed += clean.remove_particles_rect(14, 14, 12, 12)["removed"]
    removed += clean.remove_particles_disc(90, 90, 9)["removed"]
    removed += clean.remove_particles_point(60, 60)["removed"]
    removed += clean.remove_particles_polygon([[100, 0], [119, 0], [119, 19]])["removed"]
    assert clean.status()["particles"] == n + 60 - removed and removed >= 40


def test_walls_of_every_shape(clean):
    for shape, args in (("rect", (0, 100, 5, 5)), ("disc", (110, 10, 3)), ("point", (2, 2)),
                        ("polygon", ([[0, 0], [6, 0], [0, 6]],))):
        getattr(clean, f"add_walls_{shape}")(*args)
        getattr(clean, f"clear_walls_{shape}")(*args)
    assert clean.add_walls(shape="rect", x=0, y=110, w=3, h=3)["ok"]
    assert clean.clear_walls(shape="rect", x=0, y=110, w=3, h=3)["ok"]


def test_set_and_get(clean):
    before = clean.get()["params"]
    try:
        clean.set(pID=0.02, SO=9)
        assert clean.get("pID")["value"] == 0.02 and clean.get(name="SO")["value"] == 9
        clean.set(name="turn_random", value=True)
        assert clean.get("turn_random")["value"] is True
        clean.set(params={"SA": 60})
        assert clean.get()["params"]["SA"] == 60
    finally:
        clean.set(params={k: before[k] for k in ("pID", "SO", "turn_random", "SA")})


def test_modes_rate_step_reset(clean):
    assert clean.pause()["mode"] == "paused"
    assert clean.rate(150)["rate"] == 150
    s0 = clean.status()["step"]
    r = clean.step(5)
    assert r["step"] == s0 + 5 and r["blobs_step"] == s0 + 5 and len(r["state_hash"]) == 16
    assert r["blobs"] and r["strays"] >= 0
    assert clean.step()["step"] == s0 + 6
    assert clean.resume()["mode"] == "running"
    assert clean.lockstep()["mode"] == "lockstep"
    clean.rate(200)
    r = clean.reset(seed=4)
    assert r["seed"] == 4 and r["step"] == 0 and clean.status()["seed"] == 4
    assert clean.reset(1)["seed"] == 1


def test_barrier(clean):
    """A member alone is the whole barrier: its barrier_step runs at once, with the
    commands it carries applied before the first step."""
    clean.lockstep()
    r = clean.barrier_join(1)
    assert r["members"] and r["quorum"] == 1
    s0 = clean.status()["step"]
    r = clean.barrier_step(3, commands=[{"cmd": "attract", "x": 30, "y": 30}])
    assert r["step"] == s0 + 3 and r["state_hash"]
    assert any(s["kind"] == "attract" for s in clean.list()["stimuli"])
    assert clean.barrier_leave()["members"] == []
    with pytest.raises(physarum.CommandError) as e:
        clean.barrier_leave()
    assert e.value.code == "bad_state"


def test_save_snapshots_load(daemon, tmp_path):
    # A daemon with a data directory: a world saved, stepped on and loaded back is the
    # saved one, bit for bit; names are names, not paths.
    d = daemon(dict(SMALL, persistence={"save_interval_s": 0}),
               args=("--data-dir", str(tmp_path / "data")))
    with Recorder(d.endpoint, name="pytest-persist") as c:
        c.step(5)
        saved = c.save("five")
        assert saved["name"] == "five" and saved["snapshot_step"] == 5
        assert [s["name"] for s in c.snapshots()["snapshots"] if s["name"] == "five"]
        c.step(7)
        assert c.status(hash=True)["state_hash"] != saved["state_hash"]
        loaded = c.load("five")
        assert loaded["state_hash"] == saved["state_hash"]
        assert c.status(hash=True)["state_hash"] == saved["state_hash"]
        assert c.status()["step"] == 5
        assert refusal("invalid_argument", c.save, "../escape").field == "name"
        refusal("not_found", c.load, "never-saved")
    assert not (tmp_path / "escape").exists() and not (tmp_path / "escape.snap").exists()


def test_blobs(clean):
    r = clean.blobs()
    b = max(r["blobs"], key=lambda b: b["count"])
    assert {"id", "cx", "cy", "area", "count", "vx", "absorbed"} <= set(b)
    assert r["strays"] + sum(x["count"] for x in r["blobs"]) == clean.status()["particles"]


def test_telemetry_settings(clean):
    r = clean.telemetry(frame_hz=0, blobs_every=10, blobs_hz=30, frame_every=0,
                        frame_max_bytes=60000, frame_downsample=0)
    assert (r["frame_hz"], r["blobs_every"], r["frame_max_bytes"]) == (0, 10, 60000)


def test_frame_as_numpy(clean):
    clean.step(10)  # some trail
    r = clean.frame(downsample=2)
    f = physarum.Frame.of(r)
    assert (r["width"], r["height"], f.array.shape) == (60, 60, (60, 60))
    assert f.array.dtype.name == "uint8" and f.array.max() == 255  # auto scale: max is 255
    assert abs(f.flux().max() - r["scale"]) < 1e-9
    # rows are y, columns x: 15 particles filling cells x 100..104, y 5..7 of an empty crop
    clean.remove_particles_rect(90, 0, 30, 12)
    assert clean.place(15, where="shape", shape="rect", x=100, y=5, w=5, h=3)["placed"] == 15
    occ = physarum.Frame.of(clean.frame(kind="occupancy", x0=95, y0=0, w=20, h=10))
    assert occ.array.shape == (10, 20) and (occ.x0, occ.y0) == (95, 0)
    ys, xs = occ.array.nonzero()
    assert sorted(zip(ys.tolist(), xs.tolist())) == [(y, x) for y in range(5, 8)
                                                     for x in range(5, 10)]
    assert occ.cell(5, 5) == (100, 5)
    with pytest.raises(ValueError):
        occ.flux()
    s = clean.frame(scale=1000.0)
    assert s["scale"] == 1000.0


def test_call_and_request_send_anything(clean):
    assert clean.call("status")["mode"] == "lockstep"
    assert clean.request({"cmd": "get", "name": "SA"})["value"] == 90


# ---- a refusal for each error code -----------------------------------------------------

def test_invalid_argument(clean):
    e = refusal("invalid_argument", clean.irradiate, shape="point", x=1, y=1)
    assert e.field == "shape"
    assert refusal("invalid_argument", clean.clear, owner="").field == "owner"


def test_out_of_range(clean):
    e = refusal("out_of_range", clean.set, name="SA", value=500)
    assert e.field == "value" and "500" in e.message
    assert refusal("out_of_range", clean.attract, float("nan"), 1).field == "x"


def test_no_space(clean):
    assert refusal("no_space", clean.place, 10**6).field == "n"


def test_not_found(clean):
    assert refusal("not_found", clean.remove, 12345).field == "stimulus"


def test_bad_format(clean):
    deep = {}
    for _ in range(40):
        deep = {"a": deep}
    assert refusal("bad_format", clean.set, params={"SA": deep}).code == "bad_format"


def test_limit_exceeded(clean):
    assert refusal("limit_exceeded", clean.step, 10**6).field == "n"


def test_unknown_name(clean):
    e = refusal("unknown_name", clean.set, pid=0.01)
    assert "pid" in e.message
    assert refusal("unknown_name", clean.call, "no_such_command").field == "cmd"


def test_wrong_type(clean):
    assert refusal("wrong_type", clean.attract, "left", 1).field == "x"
    assert refusal("wrong_type", clean.status, hash=1).field == "hash"


def test_missing_field(clean):
    sid = clean.attract(10, 10)["stimulus"]
    assert refusal("missing_field", clean.change, sid).code == "missing_field"
    assert refusal("missing_field", clean.frame, x0=1).field == "y0"


def test_bad_state(clean):
    clean.resume()
    try:
        assert refusal("bad_state", clean.step, 1).code == "bad_state"
    finally:
        clean.lockstep()


def test_io_error(daemon):
    tmp = tempfile.TemporaryDirectory()
    img = os.path.join(tmp.name, "arena.pgm")
    with open(img, "wb") as f:
        f.write(b"P5 32 32 255\n" + bytes([255]) * 1024)
    d = daemon({"arena": {"image": img}, "run": {"mode": "lockstep"},
                "setup": [{"cmd": "add_blob", "x": 16, "y": 16, "n": 50}]})
    with physarum.Client(d.endpoint) as c:
        os.remove(img)
        e = refusal("io_error", c.reset)
        assert img in e.message and c.status()["step"] == 0


@pytest.mark.skipif(SANITIZED, reason="AddressSanitizer aborts instead of returning NULL")
def test_no_memory(daemon):
    # The daemon's address space capped just above what it uses (prlimit on its pid):
    # a frame of its 2048 x 2048 lattice (4 MiB) cannot be allocated, and it says so.
    d = daemon({"arena": {"width": 2048, "height": 2048}, "run": {"mode": "lockstep"},
                "commands": {"max_frame_bytes": 8 << 20}},
               args=("--no-telemetry",))
    with physarum.Client(d.endpoint) as c:
        with open(f"/proc/{d.proc.pid}/status") as f:
            vm = next(int(line.split()[1]) for line in f if line.startswith("VmSize:")) * 1024
        old = resource.prlimit(d.proc.pid, resource.RLIMIT_AS)
        resource.prlimit(d.proc.pid, resource.RLIMIT_AS, (vm + (1 << 20), old[1]))
        try:
            e = refusal("no_memory", c.frame)
            assert "frame" in e.message
        finally:
            resource.prlimit(d.proc.pid, resource.RLIMIT_AS, old)
        assert c.frame(downsample=64)["width"] == 32  # it serves on


def test_interrupted(daemon):
    d = daemon(dict(SMALL, telemetry={"enabled": False}))
    with physarum.Client(d.endpoint, timeout=30) as c:
        p = c.submit("step", n=100000)
        time.sleep(0.5)
        d.proc.send_signal(signal.SIGTERM)
        with pytest.raises(physarum.CommandError) as e:
            p.result()
        assert e.value.code == "interrupted" and 0 < e.value.reply["steps_done"] < 100000
        assert e.value.reply["step"] == e.value.reply["steps_done"]


def test_denied(keys):
    # Under CURVE, a key taken out of allowed_keys_file by a reload (SIGHUP): the
    # connection it opened stays, and each of its requests is refused.
    def text(*names):
        return "".join(open(keys[n] + ".pub").read() for n in names)
    d = harness.Daemon(dict(SMALL, curve={"secret_key_file": "server.key",
                                          "allowed_keys_file": "clients.pub"}),
                       prefix="D_", files={"server.key": open(keys["server"] + ".key").read(),
                                           "clients.pub": text("alice", "mallory")},
                       curve=physarum.keys.curve_keys(keys["server"] + ".pub",
                                                      keys["alice"] + ".key"))
    try:
        with physarum.Client(d.endpoint, server_key=keys["server"] + ".pub",
                             key=keys["mallory"] + ".key") as c:
            assert c.status()["auth"] == "curve"
            with open(os.path.join(d.tmp.name, "clients.pub.new"), "w") as f:
                f.write(text("alice"))
            os.replace(os.path.join(d.tmp.name, "clients.pub.new"),
                       os.path.join(d.tmp.name, "clients.pub"))
            d.proc.send_signal(signal.SIGHUP)
            deadline = time.time() + 5
            while time.time() < deadline and "SIGHUP" not in d.log_text():
                time.sleep(0.05)
            e = refusal("denied", c.status)
            assert "no longer allowed" in e.message
    finally:
        d.stop()


def test_every_error_code_is_tested():
    with open(os.path.join(SOURCE, "msgs", "PROTOCOL.md")) as f:
        table = f.read().split("### Error codes", 1)[1].split("\n## ", 1)[0]
    codes = set(re.findall(r"^\| `([a-z_]+)` \|", table, re.M))
    with open(__file__) as f:
        tested = set(re.findall(r"^def test_([a-z_]+)\(", f.read(), re.M))
    assert codes <= tested, codes - tested


# ---- the exchange itself ---------------------------------------------------------------

def test_no_daemon_is_a_timeout():
    with physarum.Client("tcp://127.0.0.1:7999", timeout=0.3) as c:
        t0 = time.monotonic()
        with pytest.raises(TimeoutError, match="within 0.3 s"):
            c.status()
        assert 0.25 < time.monotonic() - t0 < 1.5


def test_bad_endpoint_at_once():
    with pytest.raises(ValueError, match="endpoint"):
        physarum.Client("127.0.0.1:7700")
    with pytest.raises(ValueError, match="endpoint"):
        physarum.Client("tcp://no:such:port")


def test_pipelined_requests_are_matched_by_id(clean):
    # a lockstep step first: its reply comes after its steps, behind the others'
    p = clean.pipeline()
    step = p.step(300)
    pending = [p.status() if i % 3 else p.get("SA") for i in range(300)]
    replies = p.results()
    assert [r["id"] for r in replies] == [step.id] + [x.id for x in pending]
    assert replies[0]["blobs_step"] == replies[0]["step"] and "state_hash" in replies[0]
    assert all("mode" in r if i % 3 else r["value"] == 90 for i, r in enumerate(replies[1:]))


def test_max_in_flight_bounds_what_is_outstanding(world):
    with physarum.Client(world.endpoint, max_in_flight=4) as c:
        pending = [c.submit("status") for _ in range(50)]
        assert len(c._pending) <= 4
        assert [p.result()["id"] for p in pending] == [p.id for p in pending]


def test_a_request_too_large_is_refused_not_timed_out(clean):
    # over commands.max_message_bytes: answered without an id (the daemon could not read
    # it), so the oldest request in flight takes the reply
    e = refusal("limit_exceeded", clean.request, {"cmd": "list", "pad": "x" * 70000})
    assert e.field == ""
    assert clean.status()["ok"]
    # ... and not a lockstep step in flight, whose reply comes after its steps
    step = clean.submit("step", n=2000)
    big = clean.submit("list", pad="x" * 70000)
    with pytest.raises(physarum.CommandError, match="limit_exceeded"):
        big.result()
    assert "state_hash" in step.result()


def test_two_threads_on_one_client_are_refused(clean):
    errors = []
    p = clean.submit("step", n=3000, timeout=30)
    t = threading.Thread(target=lambda: errors.append(p.result()))
    t.start()
    deadline = time.monotonic() + 5
    while not clean._busy.locked() and time.monotonic() < deadline:  # t is waiting in it
        time.sleep(0.001)
    with pytest.raises(RuntimeError, match="two threads"):
        clean.status()
    t.join()
    assert errors and errors[0]["ok"]


def test_a_restart_is_noticed(daemon):
    d = daemon()
    c = physarum.Client(d.endpoint)
    first = c.status()["instance"]
    d.stop()
    d2 = daemon(endpoint=d.endpoint)
    assert c.status(timeout=10)["instance"] != first and c.restarts == 1
    c.close()
    assert d2


class FakeServer:
    """A ROUTER answering every request with the bytes given: not physarumd."""

    def __init__(self, reply):
        self.sock = zmq.Context.instance().socket(zmq.ROUTER)
        self.port = self.sock.bind_to_random_port("tcp://127.0.0.1")
        self.reply = reply
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        if self.sock.poll(5000):
            ident, _ = self.sock.recv_multipart()
            self.sock.send_multipart([ident, self.reply])

    def close(self):
        self.thread.join()
        self.sock.close(0)


@pytest.mark.parametrize("reply", [b"\xc1", msgpack.packb({"ok": True}) + b"\x00",
                                   msgpack.packb([1, 2]), msgpack.packb({"ok": 1})])
def test_a_reply_that_is_not_physarumd_s(reply):
    s = FakeServer(reply)
    with physarum.Client(f"tcp://127.0.0.1:{s.port}", timeout=5) as c:
        with pytest.raises(physarum.ProtocolError):
            c.status()
    s.close()


# ---- hostile daemons: replies physarumd never sends ------------------------------------

class FakeDaemon:
    """A ROUTER on 127.0.0.1 answering its n-th request (from 1) with answer(request, n):
    the bytes of one reply, a list of them, or None for no reply. The Client must survive
    whatever it sends: ProtocolError (or a TimeoutError saying why), no state left."""

    def __init__(self, answer):
        self.sock = zmq.Context.instance().socket(zmq.ROUTER)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.endpoint = f"tcp://127.0.0.1:{self.sock.bind_to_random_port('tcp://127.0.0.1')}"
        self.answer, self.served = answer, 0
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        while not self._stop.is_set():
            if not self.sock.poll(20):
                continue
            ident, data = self.sock.recv_multipart()
            self.served += 1
            replies = self.answer(msgpack.unpackb(data), self.served)
            for r in [replies] if isinstance(replies, bytes) else replies or []:
                self.sock.send_multipart([ident, r])

    def close(self):
        self._stop.set()
        self.thread.join()
        self.sock.close(0)


@pytest.fixture
def fake():
    made = []

    def start(answer, **client_kw):
        d = FakeDaemon(answer)
        made.append(d)
        return d, physarum.Client(d.endpoint, **{"timeout": 5, **client_kw})

    yield start
    for d in made:
        d.close()


def ok(req, **fields):
    """A well-formed success reply to req."""
    return msgpack.packb({"ok": True, "id": req["id"], "step": 1, **fields})


def with_id(req, rest):
    """A map of 2 + rest's entries: ok, req's id, then the raw msgpack of rest."""
    return b"\x83\xa2ok\xc3\xa2id" + msgpack.packb(req["id"]) + rest


@pytest.mark.parametrize("key", [b"\x91\x01", b"\x81\x01\x02"], ids=["list", "map"])
def test_a_map_key_that_is_a_list_or_a_map_is_a_protocol_error(fake, key):
    _, c = fake(lambda req, n: with_id(req, key + b"\x02"))
    with pytest.raises(physarum.ProtocolError, match="unhashable"):
        c.status()
    assert c._pending == {}


def test_a_bad_reply_without_id_fails_the_request_one_without_id_answers(fake):
    # fake_daemon.py's list_key: {"ok": true, [1]: 2}; as any reply without id, it answers
    # the oldest request in flight that is not a step
    _, c = fake(lambda req, n: None if req["cmd"] == "step" else
                b"\x82\xa2ok\xc3\x91\x01\x02")
    step, status = c.submit("step", n=1), c.submit("status")
    with pytest.raises(physarum.ProtocolError, match="unhashable"):
        status.result()
    assert c.bad_replies == 1 and list(c._pending) == [step.id]


def test_a_bad_reply_to_no_request_in_flight_is_dropped_and_said(fake):
    _, c = fake(lambda req, n: with_id({"id": 999}, b"\x91\x01\x02"), timeout=0.3)
    with pytest.raises(TimeoutError, match="not physarumd's was dropped: .*unhashable"):
        c.status()
    assert c.bad_replies == 1 and c._pending == {}


def empty_maps(n):
    """fake_daemon.py's empty_maps: one array of n empty maps."""
    return b"\xdd" + struct.pack(">I", n) + b"\x80" * n


def chunks_of_empty_maps(n):
    """The same in arrays of 65,535 (each within max_array_len)."""
    k = n // 65538
    return b"\xdd" + struct.pack(">I", k) + (b"\xdc\xff\xff" + b"\x80" * 65535) * k


@pytest.mark.parametrize("body", [empty_maps, chunks_of_empty_maps])
def test_a_reply_of_many_empty_maps_is_refused_in_bounded_memory(fake, body):
    # 4 MiB of empty maps decoded to 354 MB (83 times): refused, holding a few times that
    n = 4 << 20
    reply = {}
    d, c = fake(lambda req, n: reply[req["id"]])
    reply[1] = with_id({"id": 1}, b"\xa1x" + body(n))
    tracemalloc.start()
    try:
        with pytest.raises(physarum.ProtocolError, match="max_array_len|maps and arrays"):
            c.status()
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 8 * n, f"{peak >> 20} MiB held decoding a reply of {n >> 20} MiB"
    reply[2] = ok({"id": 2})
    assert c.status()["ok"] and c._pending == {}


def test_the_largest_replies_a_daemon_sends_are_taken():
    # a frame of commands.max_frame_bytes at its most, and a list of polygons: [x, y]
    # vertices are the densest maps and arrays a daemon sends
    frame = {"ok": True, "id": 1, "step": 1, "instance": "0" * 16, "kind": "flux",
             "width": 8192, "height": 8192, "x0": 0, "y0": 0, "downsample": 1,
             "scale": 1.0, "data": bytes(64 << 20)}
    assert len(physarum.client._parse(msgpack.packb(frame))["data"]) == 64 << 20
    polygon = {"stimulus": 1, "kind": "light", "shape": "polygon",
               "geometry": [[float(i), 1.0] for i in range(64)], "placed": 0, "expires": 0,
               "owner": "a", "weight": 0.5, "active": 1}
    many = msgpack.packb({"ok": True, "id": 1, "stimuli": [polygon] * 40000})
    assert len(physarum.client._parse(many)["stimuli"]) == 40000


@pytest.mark.parametrize("bad", [b"\x93\x01\x02\x03", b"\x82\xa2ok\xc3\x91\x01\x02",
                                 msgpack.packb({"ok": True, "step": 1})],
                         ids=["not_a_map", "list_key", "no_id"])
def test_bad_replies_leave_nothing_pending(fake, bad):
    # fake_daemon2.py: 256 such replies left 256 requests pending for ever, and the next
    # call to a daemon behaving again timed out (max_in_flight requests were "in flight")
    _, c = fake(lambda req, n: bad if n <= 6 else ok(req, step=n), timeout=0.3,
                max_in_flight=4)
    for _ in range(6):
        with pytest.raises(physarum.ProtocolError):
            c.status()
    assert c._pending == {} and c.bad_replies == 6
    assert [c.status()["step"] for _ in range(3)] == [7, 8, 9]


def test_a_bad_reply_fails_the_request_it_answers_only(fake):
    def answer(req, n):
        if n < 3:
            return None  # answered below, after the third
        return [ok({"id": 1}), with_id({"id": 2}, b"\x91\x01\x02"), ok(req)]

    _, c = fake(answer)
    p = [c.submit("status") for _ in range(3)]
    assert p[0].result()["id"] == 1
    with pytest.raises(physarum.ProtocolError, match="unhashable"):
        p[1].result()
    assert p[2].result()["id"] == 3 and c._pending == {} and c.bad_replies == 1


# A daemon of its own process, so that it sends faster than the client decodes: on the
# first request, replies to no request in flight, each slow to decode (strings that are
# not UTF-8, 3 to 7 ms each), until it is killed.
STRAY_STREAM = r"""
import struct, sys, zmq
s = zmq.Context().socket(zmq.ROUTER)
print(s.bind_to_random_port("tcp://127.0.0.1"), flush=True)
stray = (b"\x83\xa2ok\xc3\xa2id\xce\x3a\xde\x68\xb1\xa1x\xdd" + struct.pack(">I", 60000)
         + b"\xa2\xff\xfe" * 60000)
ident = s.recv_multipart()[0]
while True:
    s.send_multipart([ident, stray], copy=False)
"""


def test_a_stream_of_stray_replies_does_not_outlast_the_timeout():
    # the reading went on while any reply was queued: a call of timeout 0.5 s returned
    # only when the daemon stopped (here after 3 s) and its queue was read
    d = subprocess.Popen([sys.executable, "-c", STRAY_STREAM], stdout=subprocess.PIPE,
                         text=True)
    stop = threading.Timer(3, d.kill)
    try:
        port = int(d.stdout.readline())
        stop.start()
        with physarum.Client(f"tcp://127.0.0.1:{port}", timeout=0.5) as c:
            t = time.monotonic()
            with pytest.raises(TimeoutError):
                c.status()
            took = time.monotonic() - t
            assert took < 1.5, f"a call of timeout 0.5 s took {took:.1f} s"
            assert c._pending == {} and c.stray_replies > 0
    finally:
        stop.cancel()
        d.kill()
        d.wait()


def test_run_without_step_is_a_protocol_error(fake):
    _, c = fake(lambda req, n: ok(req) if req["cmd"] == "lockstep" else
                msgpack.packb({"ok": True, "id": req["id"]}))
    with pytest.raises(physarum.ProtocolError, match="'step'"):
        c.run(3)


def test_an_id_must_be_an_integer_not_a_bool(fake):
    # True == 1 in Python: it answered request 1
    _, c = fake(lambda req, n: msgpack.packb({"ok": True, "id": True, "step": 1}),
                timeout=0.3)
    with pytest.raises(TimeoutError, match="id True is not an integer"):
        c.status()
    assert c.bad_replies == 1 and c._pending == {}


def test_only_a_refusal_of_an_unread_request_comes_without_id(fake):
    # fake_daemon.py's no_id_many: {"ok": true, "step": 5} was the reply to all three
    _, c = fake(lambda req, n: msgpack.packb({"ok": True, "step": 5}))
    p = [c.submit("status") for _ in range(3)]
    for x in p:
        with pytest.raises(physarum.ProtocolError, match="without an id"):
            x.result()
    assert c.bad_replies == 3 and c._pending == {}
    # ... while a bad_format refusal without id still answers the oldest non-step
    refusal = msgpack.packb({"ok": False, "error": "bad_format", "field": "",
                             "message": "not msgpack", "step": 1})
    _, c = fake(lambda req, n: [refusal] if req["cmd"] == "status" else None, timeout=2)
    step, status = c.submit("step", n=1), c.submit("status")
    with pytest.raises(physarum.CommandError, match="bad_format"):
        status.result()
    assert not step.done() and list(c._pending) == [step.id]


@pytest.mark.parametrize("fields", [{"error": {"a": 1}}, {"error": 7},
                                    {"error": "bad_state", "message": b"\xff"},
                                    {"error": "bad_state", "field": 3}])
def test_a_refusal_of_other_types_is_a_protocol_error(fake, fields):
    _, c = fake(lambda req, n: msgpack.packb({"ok": False, "id": req["id"], **fields}))
    with pytest.raises(physarum.ProtocolError, match="refusal"):
        c.status()


FRAME = {"kind": "flux", "step": 1, "x0": 0, "y0": 0, "downsample": 1, "scale": 1.0}


@pytest.mark.parametrize("size, match", [
    ((1 << 40, 0, b""), r"must be in \[0, 4096\]"),     # fake_daemon.py's frame_bad
    ((-4, -1, b"abcd"), r"must be in \[0, 4096\]"),     # frame_neg: "needs 4 bytes, has 4"
    ((True, 4, b"abcd"), "integers"),
    ((2, 2, "abcd"), "bytes"),
    ((2, 2, b"abc"), "needs 4 bytes, has 3")])
def test_a_frame_that_is_not_its_pixels_is_refused(size, match):
    w, h, data = size
    with pytest.raises(ValueError, match=match):
        physarum.Frame.of(dict(FRAME, width=w, height=h, data=data))


def test_a_frame_reply_without_a_field_is_refused(fake):
    with pytest.raises(ValueError, match="no width, data"):
        physarum.Frame.of(dict(FRAME, height=2))
    _, c = fake(lambda req, n: ok(req, **FRAME, width=2, height=2, data=b"abcd"))
    assert physarum.Frame.of(c.frame()).array.shape == (2, 2)


# ---- CURVE, from physarum-keygen's files -----------------------------------------------

@pytest.fixture(scope="module")
def keys():
    tmp = tempfile.TemporaryDirectory()
    paths = {}
    for n in ("server", "alice", "mallory"):
        base = os.path.join(tmp.name, n)
        subprocess.run([TOOLS["keygen"], base], check=True, capture_output=True)
        paths[n] = base
    yield paths
    tmp.cleanup()


@pytest.fixture(scope="module")
def curve_daemon(keys):
    with open(keys["server"] + ".key") as f:
        secret = f.read()
    with open(keys["alice"] + ".pub") as f:
        allowed = f.read()
    d = harness.Daemon(dict(SMALL, curve={"secret_key_file": "server.key",
                                          "allowed_keys_file": "clients.pub"}),
                       prefix="K_", files={"server.key": secret, "clients.pub": allowed},
                       curve=physarum.keys.curve_keys(keys["server"] + ".pub",
                                                      keys["alice"] + ".key"))
    yield d
    d.stop()


def test_curve_with_keygen_files(keys, curve_daemon):
    with physarum.Client(curve_daemon.endpoint, server_key=keys["server"] + ".pub",
                         key=keys["alice"] + ".key") as c:
        assert c.status()["auth"] == "curve"
        sid = c.attract(10, 10)["stimulus"]
        alice_pub = physarum.keys.read_key_file(keys["alice"] + ".pub").decode()
        assert listed(c, sid)["owner"] == "k-" + alice_pub  # the name is the key
        c.clear()
    server_z85 = physarum.keys.read_key_file(keys["server"] + ".pub").decode()
    with physarum.Client(curve_daemon.endpoint, server_key=server_z85,
                         key=keys["alice"] + ".key") as c:  # the key itself, as ctl takes
        assert c.status()["ok"]


def test_curve_refusals_are_said_at_once(keys, curve_daemon):
    for kw in ({"server_key": keys["server"] + ".pub", "key": keys["mallory"] + ".key"},
               {"server_key": keys["mallory"] + ".pub", "key": keys["alice"] + ".key"}, {}):
        with physarum.Client(curve_daemon.endpoint, timeout=10, **kw) as c:
            t0 = time.monotonic()
            with pytest.raises(physarum.HandshakeError,
                               match="refused" if kw else "needs server_key and key"):
                c.status()
            assert time.monotonic() - t0 < 5  # not the 10 s timeout


def test_key_files_checked_as_ctl_checks_them(keys, tmp_path):
    server = keys["server"] + ".pub"
    with pytest.raises(physarum.KeyFileError, match="both"):
        physarum.Client("tcp://127.0.0.1:1", server_key=server)
    loose = tmp_path / "loose.key"
    loose.write_text(open(keys["alice"] + ".key").read())
    loose.chmod(0o644)
    with pytest.raises(physarum.KeyFileError, match="mode 0644"):
        physarum.Client("tcp://127.0.0.1:1", server_key=server, key=str(loose))
    with pytest.raises(physarum.KeyFileError, match="holds a public key"):
        physarum.Client("tcp://127.0.0.1:1", server_key=server, key=keys["alice"] + ".pub")
    fifo = tmp_path / "fifo.key"
    os.mkfifo(fifo)
    with pytest.raises(physarum.KeyFileError, match="not a regular file"):
        physarum.Client("tcp://127.0.0.1:1", server_key=server, key=str(fifo))  # no hang
    with pytest.raises(physarum.KeyFileError, match="not a regular file"):
        physarum.Client("tcp://127.0.0.1:1", server_key="/dev/zero", key=keys["alice"] + ".key")
    typo = tmp_path / "typo.key"
    typo.write_text("# comment\n" + "~" * 40 + "\n")
    typo.chmod(0o600)
    with pytest.raises(physarum.KeyFileError, match="line 2: not a Z85"):
        physarum.Client("tcp://127.0.0.1:1", server_key=server, key=str(typo))
    # a NAME.key that is not the secret key of the NAME.pub beside it
    (tmp_path / "mixed.key").write_text(open(keys["alice"] + ".key").read())
    (tmp_path / "mixed.key").chmod(0o600)
    (tmp_path / "mixed.pub").write_text(open(keys["mallory"] + ".pub").read())
    with pytest.raises(physarum.KeyFileError, match="not the secret key of"):
        physarum.Client("tcp://127.0.0.1:1", server_key=server, key=str(tmp_path / "mixed.key"))


# ---- lockstep run() --------------------------------------------------------------------

def steer_run(endpoint, seed):
    """run() with a controller that keeps a light behind the blob, away from (100, 60)."""
    with physarum.Client(endpoint, name="runner") as c:
        c.reset(seed=seed)
        sid = [None]

        def control(reply):
            b = max(reply["blobs"], key=lambda b: b["count"])
            x, y = b["cx"] - 30, b["cy"] - 10
            if sid[0] is None:
                sid[0] = c.irradiate_rect(x, y, 20, 20, weight=0.3)["stimulus"]
            else:
                c.move(sid[0], x, y)
            return b["cx"] > 100

        return c.run(400, every=20, callback=control)


def test_run_is_deterministic(daemon):
    d = daemon()
    a, b, other = steer_run(d.endpoint, 3), steer_run(d.endpoint, 3), steer_run(d.endpoint, 4)
    assert a["state_hash"] == b["state_hash"] and a["steps"] == b["steps"]
    assert a["state_hash"] != other["state_hash"]
    assert a["steps"] % 20 == 0 and a["step"] == a["steps"]


def test_run_stops_when_the_callback_says(clean):
    seen = []
    r = clean.run(100, every=7, callback=lambda rep: seen.append(rep["step"]) or len(seen) == 3)
    assert r["stopped"] and r["steps"] == 21 and len(seen) == 3
    assert seen[1] - seen[0] == 7
    r = clean.run(10, every=4)
    assert r["steps"] == 10 and not r["stopped"] and r["state_hash"]


# ---- last: every method was called and answered ----------------------------------------

def test_every_method_was_exercised():
    assert set(METHODS) - CALLED == set()
