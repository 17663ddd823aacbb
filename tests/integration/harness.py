"""harness.py - the pieces the integration tests share: a real physarumd, DEALER
clients, and an LCM tap recording telemetry.

Call setup(physarumd, lcm_tap) before use. Everything binds loopback only; run inside
a private network namespace (netns_run.sh).
"""
import json
import os
import signal
import subprocess
import tempfile
import threading
import time

import msgpack
import zmq

LCM_URL = "udpm://239.255.76.67:7667?ttl=0"
PHYSARUMD = LCM_TAP = KEYGEN = None


def setup(physarumd, lcm_tap=None):
    global PHYSARUMD, LCM_TAP, KEYGEN
    PHYSARUMD, LCM_TAP = physarumd, lcm_tap
    build = os.path.dirname(os.path.dirname(os.path.abspath(physarumd)))
    KEYGEN = os.path.join(build, "clients", "physarum-keygen")


def read_key(path):
    lines = [l.strip() for l in open(path) if l.strip() and not l.startswith("#")]
    assert len(lines) == 1, lines
    return lines[0].encode()


class Keys:
    """Key pairs made by physarum-keygen in a temporary directory."""

    def __init__(self, *names):
        self.tmp = tempfile.TemporaryDirectory()
        self.public, self.secret, self.path = {}, {}, {}
        for n in names:
            base = os.path.join(self.tmp.name, n)
            p = subprocess.run([KEYGEN, base], capture_output=True, text=True)
            assert p.returncode == 0, p.stderr
            self.path[n] = base
            self.public[n] = read_key(base + ".pub")
            self.secret[n] = read_key(base + ".key")
            assert p.stdout.strip().encode() == self.public[n]

    def curve(self, client):
        """(server public, client public, client secret): a Client's or Daemon's curve."""
        return (self.public["server"], self.public[client], self.secret[client])

    def files(self, *allowed):
        """The daemon's key files, for Daemon(files=...)."""
        return {"server.key": open(self.path["server"] + ".key").read(),
                "clients.pub": "".join(open(self.path[a] + ".pub").read() for a in allowed)}


_port = [7710]


def next_endpoint():
    _port[0] += 1
    return f"tcp://127.0.0.1:{_port[0]}"


class Client:
    """A DEALER client; every request must get exactly one reply."""

    def __init__(self, endpoint, name=None, ctx=None, curve=None):
        """curve: (server public key, client public key, client secret key), Z85 bytes."""
        self.ctx = ctx or zmq.Context.instance()
        self.sock = self.ctx.socket(zmq.DEALER)
        self.sock.setsockopt(zmq.LINGER, 0)
        if curve:
            self.sock.curve_serverkey, self.sock.curve_publickey, self.sock.curve_secretkey = curve
        if name:
            self.sock.setsockopt(zmq.ROUTING_ID, name.encode())
        self.sock.connect(endpoint)

    def send_raw(self, data):
        self.sock.send(data)

    def recv(self, timeout=10.0):
        if not self.sock.poll(int(timeout * 1000)):
            raise TimeoutError("no reply")
        return msgpack.unpackb(self.sock.recv(), raw=False)

    def call(self, timeout=10.0, **req):
        self.send_raw(msgpack.packb(req, use_bin_type=True))
        return self.recv(timeout)

    def close(self):
        self.sock.close()


class Daemon:
    def __init__(self, config=None, args=(), endpoint=None, prefix="T_", files=None,
                 curve=None):
        """files: {name: text} written beside the config (keys, arenas), mode 0600;
        curve: the test client's keys, as for Client."""
        self.endpoint = endpoint or next_endpoint()
        self.prefix = prefix
        self.tmp = tempfile.TemporaryDirectory()
        for name, text in (files or {}).items():
            path = os.path.join(self.tmp.name, name)
            with open(path, "w") as f:
                f.write(text)
            os.chmod(path, 0o600)  # the daemon refuses a secret key others may read
        cmd = [PHYSARUMD, "--endpoint", self.endpoint, "--prefix", prefix, "--lcm-url", LCM_URL]
        if config is not None:
            path = os.path.join(self.tmp.name, "config.json")
            with open(path, "w") as f:
                f.write(config if isinstance(config, str) else json.dumps(config))
            cmd += ["--config", path]
        self.log = open(os.path.join(self.tmp.name, "log"), "w+")
        self.proc = subprocess.Popen(cmd + list(args), stderr=self.log)
        self.client = Client(self.endpoint, "tester", curve=curve)
        deadline = time.time() + 10
        # One request, waited for: the DEALER delivers it once the daemon has bound, and a
        # request sent again after a timeout would leave a reply behind that the test's
        # next call would take for its own.
        self.client.send_raw(msgpack.packb({"cmd": "status"}))
        while True:
            try:
                if self.client.recv(timeout=0.5)["ok"]:
                    break
            except TimeoutError:
                if self.proc.poll() is not None or time.time() > deadline:
                    raise RuntimeError("daemon did not start: " + self.log_text())

    def call(self, **req):
        return self.client.call(**req)

    def log_text(self):
        self.log.flush()
        self.log.seek(0)
        return self.log.read()

    def stop(self):
        """Stops the daemon with SIGTERM. A daemon must shut down cleanly: a non-zero exit
        (under LeakSanitizer, a leak) is an error, with its log."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
                raise RuntimeError("the daemon did not stop within 10 s: " + self.log_text())
        self.client.close()
        if self.proc.returncode != 0:
            raise RuntimeError(f"the daemon exited with {self.proc.returncode}: "
                               + self.log_text()[-3000:])
        return self.proc.returncode


class Tap:
    """Records the daemon's telemetry through lcm_tap, in the background."""

    def __init__(self, prefix="T_", seconds=30, url=None):
        self.proc = subprocess.Popen([LCM_TAP, url or LCM_URL, prefix, str(seconds)],
                                     stdout=subprocess.PIPE, text=True)
        self.prefix = prefix
        self.lines = []
        self.lock = threading.Lock()
        ready = self.proc.stdout.readline()
        assert "(ready)" in ready, ready
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self):
        for line in self.proc.stdout:
            if not line.endswith("\n"):
                break  # cut short by stop(): the tap was killed while printing it
            with self.lock:
                self.lines.append(json.loads(line))

    def mark(self):
        """The position after which wait_for(..., since=mark) looks."""
        with self.lock:
            return len(self.lines)

    def messages(self, suffix, since=0):
        with self.lock:
            return [m for m in self.lines[since:] if m["channel"] == self.prefix + suffix]

    def wait_for(self, suffix, pred=lambda m: True, timeout=10.0, since=0):
        deadline = time.time() + timeout
        while time.time() < deadline:
            found = [m for m in self.messages(suffix, since) if pred(m)]
            if found:
                return found[-1]
            time.sleep(0.02)
        raise AssertionError(f"no {suffix} message matched within {timeout} s")

    def stop(self):
        self.proc.terminate()
        self.proc.wait()


