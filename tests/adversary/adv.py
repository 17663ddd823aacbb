"""adv.py - what the adversary tests share: a raw ZMTP peer (an attacker does not use
libzmq), and the measures each attack is judged by: the daemon's RSS, a well-behaved
client's round trips, and the model's steps per second.

Import after harness.setup(). Everything talks to 127.0.0.0/8 only, inside the test's
private network namespace (netns_run.sh).
"""
import json
import os
import socket
import struct
import subprocess
import sys
import time

PROBE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "probe.py")

# Under AddressSanitizer, memory and time are not the release build's: its quarantine
# holds freed memory by design, and every call is slower. .ci/sanitize sets this; the
# bounds are then reported, and the daemon's own byte counts are still asserted.
SANITIZED = os.environ.get("PHYSARUM_ADVERSARY_SANITIZED") == "1"
RTT_P99_S = 0.100 if SANITIZED else 0.020
MIB = 1 << 20


def rss_kib(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise RuntimeError("no VmRSS")


def port_of(endpoint):
    return int(endpoint.rsplit(":", 1)[1])


def _prop(name, value):
    return bytes([len(name)]) + name + struct.pack(">I", len(value)) + value


def frame(data, more=False):
    """One ZMTP 3 message frame."""
    if len(data) <= 255:
        return bytes([0x01 if more else 0x00, len(data)]) + data
    return bytes([0x03 if more else 0x02]) + struct.pack(">Q", len(data)) + data


class RawPeer:
    """A ZMTP 3.0 DEALER over a plain socket, NULL mechanism: what an attacker writes,
    free to send frames libzmq would never send, and to never read."""

    def __init__(self, endpoint, src="127.0.0.1", name=None, rcvbuf=None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        if rcvbuf:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        self.sock.bind((src, 0))
        self.sock.connect(("127.0.0.1", port_of(endpoint)))
        greeting = (b"\xff" + b"\x00" * 8 + b"\x7f" + b"\x03\x00" + b"NULL".ljust(20, b"\x00")
                    + b"\x00" + b"\x00" * 31)
        props = _prop(b"Socket-Type", b"DEALER")
        if name:
            props += _prop(b"Identity", name)
        ready = b"\x05READY" + props
        self.sock.sendall(greeting + bytes([0x04, len(ready)]) + ready)
        self._await_ready()

    def _await_ready(self):
        """Reads the daemon's greeting and READY: frames sent before the handshake ends
        are a protocol error, and the attack would only test that."""
        got = b""
        self.sock.settimeout(5)
        while len(got) < 66 or len(got) < 66 + got[65]:
            b = self.sock.recv(4096)
            if not b:
                raise ConnectionResetError("closed during the handshake")
            got += b
        self.sock.settimeout(None)

    def send(self, data):
        self.sock.sendall(data)

    def _exact(self, n):
        got = b""
        while len(got) < n:
            b = self.sock.recv(n - len(got))
            if not b:
                raise ConnectionResetError("closed before the reply")
            got += b
        return got

    def ask(self, body, timeout=10):
        """Sends body as one request and returns the reply's body (a well-behaved peer's
        one round trip: the churn tests' peers make one each, then leave)."""
        self.sock.settimeout(timeout)
        self.send(frame(body))
        while True:
            flags = self._exact(1)[0]
            size = self._exact(8 if flags & 0x02 else 1)
            data = self._exact(int.from_bytes(size, "big"))
            if not flags & 0x04:  # a message frame, not a command
                return data

    def close(self):
        try:
            self.sock.close()
        except OSError:
            pass


class Prober:
    """A well-behaved client asking for status in a loop, in a process of its own
    (probe.py): its round trips are what everyone else sees during an attack."""

    def __init__(self, endpoint):
        self.proc = subprocess.Popen([sys.executable, PROBE, endpoint], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True)
        self.rtts, self.errors = [], []
        if self.proc.stdout.readline().strip() != "ready":
            raise RuntimeError("the probe did not connect")

    def finish(self):
        """Stops it and collects its figures."""
        if self.proc.poll() is None:
            out, _ = self.proc.communicate("", timeout=15)
            got = json.loads(out.strip().splitlines()[-1])
            self.rtts, self.errors = got["rtts"], got["errors"]
        return self

    def p99(self):
        s = sorted(self.rtts)
        return s[min(len(s) - 1, int(len(s) * 0.99))] if s else float("inf")


def steps_per_s(call, seconds=1.0):
    """The model's steps per second, from the step every reply carries."""
    s0, t0 = call(cmd="status")["step"], time.time()
    time.sleep(seconds)
    s1, t1 = call(cmd="status")["step"], time.time()
    return (s1 - s0) / (t1 - t0)
