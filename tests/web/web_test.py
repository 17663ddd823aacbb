#!/usr/bin/python3
"""web_test.py - physarum-web against the real daemon, with real clients: the npm
@foxglove/ws-protocol client under node (tests/web/fox.js) and headless Chromium
through Selenium (browser_test.py).

Run inside a private network namespace (tests/integration/netns_run.sh):
    web_test.py BUILD_DIR SOURCE_DIR MODE
MODE: client, hostile, admission, load, browser, perf (perf prints figures; README
"physarum-web" gives its command).
"""
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time

BUILD, SOURCE, MODE = sys.argv[1:4]
sys.path.insert(0, os.path.join(SOURCE, "tests", "integration"))
import harness  # noqa: E402

WEB = os.path.join(BUILD, "clients", "web", "physarum-web")
FOX = os.path.join(SOURCE, "tests", "web", "fox.js")
NODE_DIR = os.path.join(BUILD, "tests", "web")
harness.setup(os.path.join(BUILD, "server", "physarumd"))


def default_config(**telemetry):
    with open(os.path.join(SOURCE, "configs", "default.json")) as f:
        cfg = json.load(f)
    cfg["telemetry"].update(telemetry)
    return cfg


class Bridge:
    """A physarum-web for daemon d; url is what it printed, with its token."""

    def __init__(self, d, *args, port=8088, preexec_fn=None):
        self.port = port
        self.err = open(os.path.join(d.tmp.name, f"web{port}.err"), "w+")
        self.proc = subprocess.Popen(
            [WEB, "--listen", f"127.0.0.1:{port}", "--endpoint", d.endpoint, "--prefix", d.prefix,
             "--lcm-url", harness.LCM_URL] + list(args),
            stdout=subprocess.PIPE, stderr=self.err, text=True, preexec_fn=preexec_fn)
        self.out = []
        while True:
            line = self.proc.stdout.readline()
            if not line:
                raise RuntimeError("physarum-web did not start: " + self.stderr())
            self.out.append(line)
            m = re.search(r"open (http://\S+)", line)
            if m:
                self.page_url = m.group(1)
                self.token = self.page_url.split("token=")[1]
                self.url = f"ws://127.0.0.1:{port}/?token={self.token}"
            if "Foxglove:" in line:
                return

    def stderr(self):
        self.err.flush()
        self.err.seek(0)
        return self.err.read()

    def rss_kib(self):
        with open(f"/proc/{self.proc.pid}/status") as f:
            return int(re.search(r"VmRSS:\s+(\d+)", f.read()).group(1))

    def cpu_s(self):
        with open(f"/proc/{self.proc.pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def stop(self):
        """SIGTERM; the bridge must exit 0 by itself, and have printed its token once."""
        assert self.proc.poll() is None, "physarum-web died: " + self.stderr()
        self.proc.send_signal(signal.SIGTERM)
        rest, _ = self.proc.communicate(timeout=10)
        assert self.proc.returncode == 0, f"exit {self.proc.returncode}: {self.stderr()}"
        printed = "".join(self.out) + rest
        assert printed.count(self.token) == 2, "the token is printed once, with each URL: " + printed
        assert self.token not in self.stderr(), "the token never goes to the log"


class Raw:
    """A WebSocket client with no library between it and the socket: one that never reads
    (a small receive buffer, non-blocking sends), or reads when told."""

    def __init__(self, b, rcvbuf=None):
        import base64
        import socket
        self.s = socket.socket()
        if rcvbuf:
            self.s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        self.s.settimeout(5)
        self.s.connect(("127.0.0.1", b.port))
        key = base64.b64encode(os.urandom(16)).decode()
        self.s.sendall((f"GET /?token={b.token} HTTP/1.1\r\nHost: 127.0.0.1:{b.port}\r\n"
                        "Upgrade: websocket\r\nConnection: Upgrade\r\n"
                        f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                        "Sec-WebSocket-Protocol: foxglove.websocket.v1\r\n\r\n").encode())
        self.buf = b""
        while b"\r\n\r\n" not in self.buf:
            got = self.s.recv(4096)
            if not got:
                raise ConnectionError("closed during the handshake")
            self.buf += got
        head, self.buf = self.buf.split(b"\r\n\r\n", 1)
        self.status = head.split(b"\r\n")[0].decode()
        if " 101 " not in self.status:
            raise ConnectionError(self.status)

    @staticmethod
    def frame(payload, op=2):
        import struct
        n, mask = len(payload), os.urandom(4)
        head = struct.pack("!BB", 0x80 | op, 0x80 | n) if n < 126 else \
            struct.pack("!BBH", 0x80 | op, 0x80 | 126, n)
        return head + mask + bytes(c ^ mask[i % 4] for i, c in enumerate(payload))

    def call(self, req, call_id, block=True):
        import struct
        body = (req if isinstance(req, str) else json.dumps(req)).encode()  # str: as written
        data = self.frame(b"\x02" + struct.pack("<III", 1, call_id, 4) + b"json" + body)
        if block:
            self.s.sendall(data)
            return True
        try:
            return self.s.send(data) == len(data)
        except (BlockingIOError, OSError):
            return False

    def messages(self):
        """Takes the whole frames read so far off the buffer: (opcode, payload) each; a
        frame not yet whole stays."""
        import struct
        while len(self.buf) >= 2:
            n, off = self.buf[1] & 0x7f, 2
            if n == 126:
                n, off = struct.unpack("!H", self.buf[2:4])[0], 4
            elif n == 127:
                n, off = struct.unpack("!Q", self.buf[2:10])[0], 10
            if len(self.buf) < off + n:
                return
            op, m, self.buf = self.buf[0] & 0x0f, self.buf[off:off + n], self.buf[off + n:]
            yield op, m

    def reply(self, call_id, seconds):
        """The response to call_id (its JSON), or its failure's message."""
        import struct
        end = time.time() + seconds
        while time.time() < end:
            for op, m in self.messages():
                if op == 2 and m[:1] == b"\x03" and struct.unpack("<I", m[5:9])[0] == call_id:
                    return json.loads(m[17:])
                if op == 1 and json.loads(m).get("callId") == call_id:
                    return json.loads(m)["message"]
            self.s.settimeout(max(0.05, end - time.time()))
            got = self.s.recv(1 << 20)
            if not got:
                raise EOFError("closed")
            self.buf += got
        raise TimeoutError(f"no reply to call {call_id} in {seconds} s")

    def closed_by_peer(self, seconds):
        """True when the bridge has closed the socket (read to its end)."""
        self.s.settimeout(seconds)
        try:
            while self.s.recv(1 << 20):
                pass
            return True
        except ConnectionResetError:
            return True
        except OSError:
            return False


def npm_setup():
    """@foxglove/ws-protocol and ws into the build tree (what .ci/setup does)."""
    if not os.path.isdir(os.path.join(NODE_DIR, "node_modules", "@foxglove", "ws-protocol")):
        # Inside the test's namespace there is no network: fail in seconds, not at ctest's
        # timeout, when .ci/setup (or npm_setup.sh BUILD) has not installed them.
        subprocess.run(["bash", os.path.join(SOURCE, "tests", "web", "npm_setup.sh"), BUILD],
                       check=True, timeout=30)


def fox(*args, timeout=120):
    env = dict(os.environ, NODE_PATH=os.path.join(NODE_DIR, "node_modules"))
    p = subprocess.run(["node", FOX] + [str(a) for a in args], capture_output=True, text=True,
                       timeout=timeout, env=env)
    sys.stdout.write(p.stdout)
    assert p.returncode == 0, f"fox.js {args[0]} failed: {p.stderr}{p.stdout[-2000:]}"
    return p.stdout


def run_client(d):
    b = Bridge(d)
    fox("client", b.url)
    one_slow_browser(b)
    unreadable_step(b)
    b.stop()


def one_slow_browser(b):
    """Browser A's long steps hold up only A: the bridge pipelines its calls on the one
    link and matches replies by id, and the daemon serves others between steps."""
    a, other = Raw(b), Raw(b)
    assert a.call({"cmd": "pause"}, 1) and a.reply(1, 5)["ok"]
    for i in range(2):
        a.call({"cmd": "step", "n": 100000}, 10 + i)
    time.sleep(0.2)
    t0 = time.time()
    other.call({"cmd": "status"}, 2)
    st = other.reply(2, 5)
    took = time.time() - t0
    assert st["ok"] and st["mode"] == "paused" and took < 1.5, (took, st)
    other.call({"cmd": "resume", "id": [1, "x"]}, 3)  # answers A's steps at once
    r = other.reply(3, 5)
    assert r["ok"] and r["id"] == [1, "x"], r  # the browser's own id comes back as it was
    done = [a.reply(10 + i, 5) for i in range(2)]
    assert all(isinstance(x, dict) and not x["ok"] for x in done), done
    print(f"ok: another browser's status answered in {took:.2f} s during 2 x step 100000; "
          f"A's steps answered {[x['error'] for x in done]} on resume")


def unreadable_step(b):
    """A step the daemon cannot read (a key twice) is refused by the bridge itself: sent
    on, its id-less bad_format went to the oldest call in flight that is not a step,
    another browser's status, whose own reply was then dropped."""
    a, other = Raw(b), Raw(b)
    a.call('{"cmd": "step", "n": 1, "n": 2}', 30)
    other.call({"cmd": "status"}, 31)
    mine, theirs = a.reply(30, 5), other.reply(31, 5)
    assert isinstance(theirs, dict) and theirs["ok"] and "mode" in theirs, theirs
    assert not (isinstance(mine, dict) and mine.get("ok")) and "twice" in str(mine), mine
    print(f"ok: a step holding a key twice refused by the bridge ({str(mine)[:60]}); "
          "another browser's status got its own reply")


def run_hostile(d):
    b = Bridge(d)
    fox("hostile", b.url)
    assert b.proc.poll() is None
    b.stop()
    non_readers(d)
    heavy_messages(d)
    frame_floods(d)
    forged_blobs(d)
    forged_text(d)


def heavy_messages(d, k=4, seconds=4):
    """k clients send the costliest message allowed (an unsubscribe of 32,700 ids, 64 KB:
    5 ms each) as fast as their sockets take it: each one's budget counts bytes and is
    read no faster than WEB_RX_BYTES_S, and large messages share one budget, so the
    bridge's CPU stays small (it was a whole core) and a reader keeps its flux frames."""
    b = Bridge(d, port=8096)
    heavy = ('{"op":"unsubscribe","subscriptionIds":[' + ",".join(["0"] * 32700) + "]}").encode()
    frame = Raw.frame(heavy, op=1)
    atk = [Raw(b) for _ in range(k)]
    for a in atk:
        a.s.setblocking(False)
    reader = Raw(b)
    reader.s.sendall(Raw.frame(b'{"op":"subscribe","subscriptions":[{"id":1,"channelId":1}]}', 1))
    cpu0, end, frames, sent = b.cpu_s(), time.time() + seconds, 0, 0
    pending = {id(a): b"" for a in atk}
    reader.s.setblocking(False)
    while time.time() < end:
        for a in atk:
            buf = pending[id(a)] or frame
            try:
                n = a.s.send(buf)
                pending[id(a)] = buf[n:]
                sent += n == len(buf)
            except BlockingIOError:
                pass
            try:
                while a.s.recv(1 << 16):
                    pass
            except BlockingIOError:
                pass
        try:
            while True:
                got = reader.s.recv(1 << 20)
                frames += got.count(b"\x01\x01\x00\x00\x00")  # message data, subscription 1
        except BlockingIOError:
            pass
        time.sleep(0.002)
    spent = b.cpu_s() - cpu0
    print(f"ok: {k} clients sending {len(heavy)}-byte messages for {seconds} s ({sent} sent): "
          f"bridge CPU {spent:.2f} s, the reader got ~{frames} flux frames")
    assert spent < 0.3 * seconds, f"{spent:.2f} s of CPU in {seconds} s"
    assert frames >= 2 * seconds, frames  # 5 Hz
    b.stop()


def frame_floods(d, seconds=3):
    """Frames that carry nothing cost reading and parsing too: empty messages, and pings
    and pongs (lws answers those itself, so the bridge never sees them) were read as fast
    as a client could send, 39 to 150 MB/s, and one client took a whole core. Each frame
    now counts, and so does every byte the socket took (TCP_INFO), against what a socket
    is read at (WEB_RX_BYTES_S)."""
    import struct
    b = Bridge(d, port=8097)

    def framed(payload, op):
        mask = os.urandom(4)
        return struct.pack("!BB", 0x80 | op, 0x80 | len(payload)) + mask + \
            bytes(c ^ mask[i % 4] for i, c in enumerate(payload))

    for name, one in [("empty binary messages", framed(b"", 2)),
                      ("125-byte pings", framed(b"p" * 125, 9)),
                      ("125-byte pongs", framed(b"p" * 125, 10))]:
        c = Raw(b)
        c.s.setblocking(False)
        data, rest, sent = one * (65536 // len(one)), b"", 0
        cpu0, end = b.cpu_s(), time.time() + seconds
        while time.time() < end:
            try:
                n = c.s.send(rest or data)
                rest, sent = (rest or data)[n:], sent + n
            except BlockingIOError:
                time.sleep(0.001)
            try:
                while c.s.recv(1 << 16):
                    pass
            except (BlockingIOError, OSError):
                pass
        spent = b.cpu_s() - cpu0
        c.s.close()
        print(f"ok: {name} for {seconds} s: {sent / 1e6:.1f} MB taken by the socket, bridge "
              f"CPU {spent:.2f} s")
        assert spent < 0.3 * seconds, f"{name}: {spent:.2f} s of CPU in {seconds} s"
    probe = Raw(b)
    assert probe.call({"cmd": "status"}, 1) and probe.reply(1, 5)["ok"]
    b.stop()


def forged_blobs(d, seconds=3, rate=100):
    """Anyone on the LCM group may publish BLOBS: 100 a second of 256 blobs (what the
    daemon lists at most; 3.4 MB/s) took the bridge a whole core, 29 ms each to draw as
    annotations, and a browser got no flux frames meanwhile (the daemon's were lost in the
    socket's buffer). The channels made of the latest message are built at most 30 times
    a second (annotations 5), and a BLOBS of more than 256 blobs is refused."""
    spoof = os.path.join(BUILD, "tests", "adversary", "lcm_spoof")
    b = Bridge(d, port=8098)
    reader = Raw(b)
    subs = [{"id": i, "channelId": i} for i in range(1, 9)]
    reader.s.sendall(Raw.frame(json.dumps({"op": "subscribe", "subscriptions": subs}).encode(), 1))
    reader.s.setblocking(False)
    p = subprocess.Popen([spoof, harness.LCM_URL, d.prefix + "BLOBS", "many-blobs",
                          str(rate * seconds), str(rate), "256"], stdout=subprocess.PIPE,
                         text=True)
    cpu0, frames = b.cpu_s(), 0
    while p.poll() is None:
        try:
            reader.buf += reader.s.recv(1 << 20)
        except BlockingIOError:
            time.sleep(0.002)
        for _, m in reader.messages():  # whole frames only, to count the flux among them
            frames += m[:5] == b"\x01\x01\x00\x00\x00"
    spent = b.cpu_s() - cpu0
    print(f"ok: {rate * seconds} forged BLOBS of 256 blobs in {seconds} s ({p.stdout.read().strip()}): "
          f"bridge CPU {spent:.2f} s, a reader got {frames} flux frames")
    # Half a core (0.8 under the sanitizers, which slow the decoding: 1.65 s was seen in
    # 3 s): before the bounds it took a whole core.
    share = 0.8 if os.environ.get("PHYSARUM_ADVERSARY_SANITIZED") == "1" else 0.5
    assert spent < share * seconds, f"{spent:.2f} s of CPU in {seconds} s"
    assert frames >= 3 * seconds, frames  # of 5 a second
    reader.s.setblocking(True)
    reader.s.close()
    probe = Raw(b)
    assert probe.call({"cmd": "status"}, 1) and probe.reply(1, 5)["ok"]
    b.stop()


def forged_text(d):
    """Anyone on the LCM group may send strings that are not UTF-8: the bridge passed
    them on as they came, and a strict client (Python's json on the bytes) refused the
    whole message. Each byte that is not UTF-8, and each C1 control, is U+FFFD now; what
    is UTF-8 (an e acute) stays."""
    spoof = os.path.join(BUILD, "tests", "adversary", "lcm_spoof")
    b = Bridge(d, port=8099)
    reader = Raw(b)
    subs = [{"id": i, "channelId": i} for i in range(1, 9)]
    reader.s.sendall(Raw.frame(json.dumps({"op": "subscribe", "subscriptions": subs}).encode(), 1))
    reader.s.settimeout(0.2)
    p = subprocess.Popen([spoof, harness.LCM_URL, d.prefix + "STATUS", "not-utf8-status", "40",
                          "20"], stdout=subprocess.DEVNULL)
    found, deadline = None, time.time() + 10
    while found is None and time.time() < deadline:
        try:
            reader.buf += reader.s.recv(1 << 20)
        except (socket.timeout, BlockingIOError):
            pass
        for _, m in reader.messages():
            if m[:1] == b"\x01" and b"full" in m:
                found = m[13:]
                break
    p.wait(10)
    assert found is not None, "no forged STATUS reached the reader"
    text = found.decode("utf-8")  # strict: raised before
    error = json.loads(text)["persistence_error"]
    assert error == "disk \ufffd\ufffd \ufffd( \ufffd\ufffd \ufffd\ufffd\ufffd full \u00e9", repr(error)
    print("ok: a forged STATUS of bytes that are not UTF-8 reached a browser as UTF-8:", repr(error))
    reader.s.close()
    b.stop()


def non_readers(d, n=2):
    """Clients that never read, flooding calls with large replies: once the bridge decides
    to close them it does so at once, not at a writeable callback that never comes. Their
    slots are free for a browser (--max-clients n), their queues gone, their calls off the
    daemon's link; the bridge says so in its log."""
    b = Bridge(d, "--max-clients", str(n), port=8093)
    rss0 = b.rss_kib()
    slow = [Raw(b, rcvbuf=4096) for _ in range(n)]
    for c in slow:
        c.s.setblocking(False)
    call_id, end = 1, time.time() + 30
    while b.stderr().count("does not read") < n and time.time() < end:
        for c in slow:
            for _ in range(4):
                call_id += c.call({"cmd": "frame"}, call_id, block=False)
        time.sleep(0.05)
    assert b.stderr().count("does not read") == n, b.stderr()
    peak = b.rss_kib()
    time.sleep(0.5)
    probe = Raw(b)  # was 503 for as long as the non-readers stayed
    assert probe.call({"cmd": "status"}, 7) and probe.reply(7, 5)["ok"]
    for c in slow:
        c.s.setblocking(True)
        assert c.closed_by_peer(5), "a connection the bridge gave up on is still open"
    print(f"ok: {n} clients that never read closed at once: a browser admitted with "
          f"--max-clients {n}; RSS {rss0} KiB at start, {peak} KiB at the decision, "
          f"{b.rss_kib()} KiB after")
    if not os.environ.get("PHYSARUM_SOAK_RSS_REPORT_ONLY"):  # ASan's quarantine keeps it
        assert b.rss_kib() < rss0 + 4 * 1024 * n, "their queues are freed"
    b.stop()


def run_admission(d):
    b = Bridge(d)
    fox("admission", b.url)
    err = b.stderr()
    assert "origin 'http://evil.example' is not allowed" in err, err
    assert "no token, or a wrong one" in err, err
    b.stop()
    ro = Bridge(d, "--read-only", port=8089)
    fox("readonly", ro.url)
    ro.stop()
    full = Bridge(d, "--max-clients", "3", port=8090)
    fox("full", full.url, 3)
    full.stop()
    # Not loopback (in this namespace every address is this test's): a loud warning.
    wide = subprocess.Popen([WEB, "--listen", "0.0.0.0:8091", "--endpoint", d.endpoint,
                             "--lcm-url", harness.LCM_URL], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    lines = [wide.stdout.readline() for _ in range(3)]
    wide.send_signal(signal.SIGTERM)
    out, err = wide.communicate(timeout=10)
    assert "open http://0.0.0.0:8091/?token=" in "".join(lines), lines
    assert err.count("WARNING") >= 3 and "NOT loopback" in err, err
    print("ok: --listen 0.0.0.0: served, with a loud warning")
    for bad, why in [(["--listen", "127.0.0.1"], "HOST:PORT"), (["--listen", "host:80"], "numeric"),
                     (["--key", "k"], "both --server-key and --key"), (["--bogus"], "unknown option")]:
        p = subprocess.run([WEB] + bad, capture_output=True, text=True, timeout=10)
        assert p.returncode == 2 and why in p.stderr, (bad, p.returncode, p.stderr)
    print("ok: bad options exit 2 naming the option")
    http_checks()
    log_flood(d)


def log_flood(d, n=300):
    """libwebsockets' own line per bad request is limited like the bridge's refusals: 20,
    then one in 1,000 (it was one line for each of 3,000 requests with a 5 KB header)."""
    import socket
    b = Bridge(d, port=8094)
    before = b.stderr().count("\n")
    for _ in range(n):
        with socket.create_connection(("127.0.0.1", b.port), timeout=2) as s:
            s.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nX-A: " + b"a" * 5000 + b"\r\n\r\n")
            try:
                while s.recv(65536):
                    pass
            except OSError:
                pass
    lines = b.stderr().count("\n") - before
    assert 20 <= lines <= 22, f"{lines} lines for {n} bad requests: {b.stderr()[-600:]}"
    c = Raw(b)  # and it still serves
    assert c.call({"cmd": "status"}, 1) and c.reply(1, 5)["ok"]
    print(f"ok: {n} requests with a 5 KB header: {lines} lines of log, then one in 1,000")
    b.stop()
    few_descriptors(d)


def few_descriptors(d, n=300):
    """With 256 descriptors (a hard limit it cannot raise) and 300 connections that say
    nothing, the bridge neither spins on accept() (it did: 84% of a core) nor stops
    serving: lws holds at most (256 - 64) / 2 sockets, and the silent ones make room."""
    import resource
    import socket
    b = Bridge(d, port=8095, preexec_fn=lambda: resource.setrlimit(
        resource.RLIMIT_NOFILE, (256, 256)))
    idle = [socket.create_connection(("127.0.0.1", b.port), timeout=2) for _ in range(n)]
    cpu0, t0 = b.cpu_s(), time.time()
    time.sleep(2)
    spent = b.cpu_s() - cpu0
    with socket.create_connection(("127.0.0.1", b.port), timeout=10) as s:
        s.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n")
        head = s.recv(100)
    took = time.time() - t0 - 2
    fds = len(os.listdir(f"/proc/{b.proc.pid}/fd"))
    for s in idle:
        s.close()
    assert spent < 0.5, f"{spent:.2f} s of CPU in 2 s while out of descriptors"
    assert head.startswith(b"HTTP/1.1 200") and took < 8, (head, took)
    assert fds < 256, fds
    print(f"ok: {n} silent connections, 256 descriptors: {spent:.2f} s CPU in 2 s, the page "
          f"served in {took:.1f} s, {fds} descriptors open")
    b.stop()


def http_checks():
    """The page over plain HTTP: its assets, JavaScript as JavaScript, no CDN, the CSP."""
    import http.client
    ro = subprocess.Popen([WEB, "--listen", "127.0.0.1:8092", "--lcm-url", harness.LCM_URL],
                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    for _ in range(3):
        ro.stdout.readline()
    try:
        page = os.path.join(SOURCE, "clients", "web", "page")
        for name in sorted(os.listdir(page)):
            c = http.client.HTTPConnection("127.0.0.1", 8092, timeout=5)
            c.request("GET", "/" + name)
            r = c.getresponse()
            body = r.read()
            assert r.status == 200, (name, r.status)
            with open(os.path.join(page, name), "rb") as f:
                assert body == f.read(), name
            if name.endswith(".js"):
                assert "javascript" in r.getheader("content-type"), r.getheader("content-type")
                assert not re.search(rb"(import|from)\s*['\"]https?:", body), name + " imports a URL"
            if name.endswith(".html"):
                csp = r.getheader("content-security-policy") or ""
                assert "default-src 'self'" in csp and "frame-ancestors 'none'" in csp, csp
                assert not re.search(rb"(src|href)=\"https?:", body), name + " loads a URL"
        c = http.client.HTTPConnection("127.0.0.1", 8092, timeout=5)
        c.request("GET", "/../../../etc/passwd")
        r = c.getresponse()
        assert r.status in (400, 403, 404) and b"root:" not in r.read(), r.status
        print(f"ok: the page's {len(os.listdir(page))} files served as they are, with the CSP")
    finally:
        ro.send_signal(signal.SIGTERM)
        ro.wait(10)


def run_load(d, clients=20, seconds=8, hz=20):
    """20 clients, one of which never reads. Each reader must get the frames the daemon
    published meanwhile (counted on LCM by lcm_tap), the non-reader's queue stays small,
    and the bridge's memory does not grow."""
    harness.LCM_TAP = os.path.join(BUILD, "tests", "lcm_tap")
    tap = harness.Tap(prefix=d.prefix, seconds=60)
    b = Bridge(d)
    env = dict(os.environ, NODE_PATH=os.path.join(NODE_DIR, "node_modules"))
    p = subprocess.Popen(["node", FOX, "load", b.url, str(clients), str(seconds)],
                         stdout=subprocess.PIPE, text=True, env=env)
    assert p.stdout.readline().strip() == "ready"
    rss, marks = [], {}
    import threading

    def read():
        for line in p.stdout:
            if line.strip() in ("start", "end"):
                marks[line.strip()] = tap.mark()
            else:
                marks["out"] = line

    t = threading.Thread(target=read, daemon=True)
    t.start()
    while p.poll() is None:
        rss.append(b.rss_kib())
        time.sleep(0.25)
    t.join(5)
    tap.stop()
    assert p.returncode == 0 and "out" in marks, marks
    with tap.lock:
        published = sum(1 for m in tap.lines[marks["start"]:marks["end"]]
                        if m["channel"] == d.prefix + "FLUX")
    result = json.loads(marks["out"])
    got, bridge = result["flux"], result["bridge"]
    print(f"flux frames per client in {seconds} s at {hz} Hz: {got}; published meanwhile: "
          f"{published}")
    print(f"bridge RSS: first {rss[0]} KiB, max {max(rss)} KiB, last {rss[-1]} KiB; "
          f"bridge says: {bridge}")
    sanitized = bool(os.environ.get("PHYSARUM_SOAK_RSS_REPORT_ONLY"))
    if not sanitized:  # under ASan the daemon itself publishes fewer
        assert published >= 0.8 * hz * seconds, f"the daemon published {published} frames"
    slow = [n for n in got[1:] if n < 0.9 * published - 2]
    assert not slow, f"readers got fewer than 90% of the {published} frames published: {got}"
    assert got[0] < published / 2, f"the client that never reads was not held back: {got[0]}"
    assert bridge["browsers"] == clients and bridge["dropped"] > 0, bridge
    # the largest queue, the non-reader's: its newest frame and a few small messages
    assert bridge["queued_bytes_max"] < 1 << 20, bridge
    # Bounded: the non-reader costs at most its queue, nothing that grows with time.
    if sanitized:  # ASan's quarantine grows it by design
        print("RSS reported, not judged (PHYSARUM_SOAK_RSS_REPORT_ONLY)")
    else:
        assert max(rss) < 96 * 1024, f"RSS {max(rss)} KiB"
        # after the first 2 s (the kernel's buffers of the non-reader fill meanwhile)
        assert max(rss) - rss[8] < 5 * 1024, f"RSS grew from {rss[8]} to {max(rss)} KiB"
    print(f"ok: {clients - 1} readers got the frames published, the non-reader dropped "
          "alone, RSS bounded")
    b.stop()


def main():
    npm_setup() if MODE in ("client", "hostile", "admission", "load") else None
    hz = {"load": 20, "perf": 20, "browser": 10}.get(MODE, 5)
    cfg = default_config(frame_hz=hz)
    if MODE == "perf":  # README "physarum-web": 256 x 256 frames, whole (downsample 1)
        cfg["arena"] = {"width": 256, "height": 256}
        cfg["setup"] = [{"cmd": "add_walls", "x": 0, "y": 0, "w": 256, "h": 16},
                        {"cmd": "add_walls", "x": 0, "y": 240, "w": 256, "h": 16},
                        {"cmd": "add_walls", "x": 0, "y": 16, "w": 16, "h": 224},
                        {"cmd": "add_walls", "x": 240, "y": 16, "w": 16, "h": 224},
                        {"cmd": "add_blob", "x": 128, "y": 128, "n": 3000}]
        cfg["telemetry"]["frame_max_bytes"] = 70000
    d = harness.Daemon(config=cfg)
    try:
        if MODE == "browser" or MODE == "perf":
            sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
            import browser_test
            browser_test.run(d, Bridge, BUILD, SOURCE, perf=MODE == "perf")
        else:
            {"client": run_client, "hostile": run_hostile, "admission": run_admission,
             "load": run_load}[MODE](d)
    finally:
        d.stop()
    print(f"web {MODE}: passed")


if __name__ == "__main__":
    main()
