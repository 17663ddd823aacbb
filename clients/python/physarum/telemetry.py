"""telemetry.py - the daemon's LCM channels, received with liblcm (lcm.py), checked and
decoded with the lcm-gen classes (check.py).

    tele = physarum.Telemetry(prefix="PHYSARUM_")
    tele.on("BLOBS", lambda m: print(m.step, len(m.msg.blobs)))   # callbacks
    for m in tele.messages(timeout=2.0): ...                     # an iterator
    tele.latest("STATUS")                                        # the latest of each

Messages are handled when the caller asks (handle, spin, get, messages, wait_for) or, after
start(), by a thread of the Telemetry's own. A datagram that fails its checks is skipped
and counted in stats (by channel and reason), never raised: telemetry is anyone's to send
(msgs/PROTOCOL.md "Trust"). What is held is bounded: a queue of at most `queue` messages
and `queue_bytes` bytes of them as they came on the wire (the oldest dropped first,
counted), and one latest message per channel.
"""
import collections
import re
import threading
import time

from . import check
from .lcm import DEFAULT_URL, Lcm

# Channel suffix -> LCM type (msgs/PROTOCOL.md "Telemetry").
CHANNELS = {"FLUX": "flux_frame_t", "BLOBS": "blobs_t", "STIMULI": "stimuli_t",
            "STATUS": "status_t", "EVENTS": "event_t"}
REASONS = ("too_large", "fingerprint", "truncated", "count", "string", "trailing",
           "invariant", "decoder")


class Message(collections.namedtuple("Message", "kind channel msg recv_utime size")):
    """One decoded message: kind ("BLOBS"), channel ("PHYSARUM_BLOBS"), msg (the generated
    class's instance: msg.step, msg.blobs...), recv_utime (microseconds, liblcm's), size
    (bytes on the wire)."""

    @property
    def step(self):
        return self.msg.step


class Telemetry:
    def __init__(self, lcm_url=DEFAULT_URL, prefix="PHYSARUM_", channels=tuple(CHANNELS),
                 queue=1000, lcm_queue=None, queue_bytes=32 << 20):
        """Subscribes to prefix + each of channels (FLUX, BLOBS, STIMULI, STATUS, EVENTS).
        queue: messages held for get()/messages(), and queue_bytes their bytes on the wire
        (decoded, a message takes a few times that: 64 MB datagrams took 627 MB each when
        only the count was bounded); lcm_queue: liblcm's per-channel queue
        (its default is 30: raise it for a consumer that must not miss any)."""
        if not isinstance(prefix, str) or not prefix.isprintable() or len(prefix) > 50:
            raise ValueError("prefix must be printable text of at most 50 characters")
        unknown = [c for c in channels if c not in CHANNELS]
        if unknown:
            raise ValueError(f"unknown channel {unknown[0]!r}: one of {', '.join(CHANNELS)}")
        for t in CHANNELS.values():
            check.message_class(t)  # fail here, clearly, if the generated classes are missing
        self.prefix = prefix
        self._lcm = Lcm(lcm_url)
        self._queue = collections.deque()
        self._queue_cap = max(1, int(queue))
        self._queue_bytes_cap = max(1, int(queue_bytes))
        self._queued_bytes = 0
        self._latest = {}
        self._callbacks = {c: [] for c in CHANNELS}
        self._lock = threading.Lock()      # the queue, latest and stats, under start()
        self._arrived = threading.Condition(self._lock)  # a message was delivered
        self._handling = threading.Lock()  # one thread in liblcm at a time
        self._inside = threading.local()   # set while this thread runs the handlers
        self._thread, self._stop = None, threading.Event()
        self.last_error = None
        self.stats = {"received": 0, "decoded": 0, "skipped": 0, "dropped": 0,
                      "callback_errors": 0,
                      "skipped_by": {c: dict.fromkeys(REASONS, 0) for c in CHANNELS}}
        for c in channels:
            sub = self._lcm.subscribe(re.escape(prefix + c), self._make_handler(c))
            if lcm_queue:
                sub.set_queue_capacity(lcm_queue)

    # ---- receiving ---------------------------------------------------------------------

    def _make_handler(self, kind):
        t = CHANNELS[kind]

        def handler(channel, data, recv_utime):
            with self._lock:
                self.stats["received"] += 1
            try:
                msg = check.decode(t, data)
            except check.DecodeError as e:
                with self._lock:
                    self.stats["skipped"] += 1
                    self.stats["skipped_by"][kind][e.reason] += 1
                    self.last_error = str(e)[:300]
                return
            self._deliver(Message(kind, channel, msg, recv_utime, len(data)))

        return handler

    def _deliver(self, m):
        with self._lock:
            self.stats["decoded"] += 1
            self._latest[m.kind] = m
            while self._queue and (len(self._queue) >= self._queue_cap or
                                   self._queued_bytes + m.size > self._queue_bytes_cap):
                self._queued_bytes -= self._queue.popleft().size
                self.stats["dropped"] += 1
            self._queue.append(m)
            self._queued_bytes += m.size
            self._arrived.notify_all()
            callbacks = list(self._callbacks[m.kind])
        for fn in callbacks:
            try:
                fn(m)
            except Exception as e:  # noqa: BLE001 - one bad callback must not stop the rest
                with self._lock:
                    self.stats["callback_errors"] += 1
                    self.last_error = f"callback {fn!r}: {e!r}"[:300]

    def handle(self, timeout=0.0):
        """Handles at most one message, waiting up to timeout seconds: True if one came.
        Callbacks run inside it, and may not call it (nor spin, get, messages, wait_for)."""
        self._not_in_callback()
        with self._handling:
            self._inside.on = True
            try:
                return self._lcm.handle(timeout)
            finally:
                self._inside.on = False

    def _not_in_callback(self):
        # A callback runs inside handle(): waiting there for messages would wait for itself.
        if getattr(self._inside, "on", False):
            raise RuntimeError("a Telemetry callback cannot wait for messages itself")

    def spin(self, seconds):
        """Handles messages for `seconds`; returns how many decoded meanwhile."""
        before = self.stats["decoded"]
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            self.handle(min(left, 0.1))
        return self.stats["decoded"] - before

    def start(self):
        """Handles messages on a thread of its own (callbacks then run on it) until stop()."""
        if self._thread:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="physarum-telemetry",
                                        daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            self.handle(0.05)

    def stop(self):
        if self._thread:
            self._stop.set()
            self._thread.join()
            self._thread = None

    # ---- consuming ---------------------------------------------------------------------

    def on(self, kind, fn):
        """Calls fn(message) for every decoded message of kind; returns fn (for off)."""
        if kind not in CHANNELS:
            raise ValueError(f"unknown channel {kind!r}: one of {', '.join(CHANNELS)}")
        with self._lock:
            self._callbacks[kind].append(fn)
        return fn

    def off(self, kind, fn):
        with self._lock:
            if fn in self._callbacks.get(kind, ()):
                self._callbacks[kind].remove(fn)

    def get(self, timeout=None, kinds=None):
        """The next queued message (of kinds, if given; others queued meanwhile are passed
        over), or None when none comes within timeout seconds (None: wait for ever)."""
        self._not_in_callback()
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if deadline is None else deadline - time.monotonic()
            step = 0.1 if left is None else max(0.0, min(left, 0.1))
            with self._lock:
                while self._queue:
                    m = self._queue.popleft()
                    self._queued_bytes -= m.size
                    if kinds is None or m.kind in kinds:
                        return m
                if left is not None and left <= 0:
                    return None
                if self._thread:
                    self._arrived.wait(step)
                    continue
            self.handle(step)

    def messages(self, timeout=1.0, kinds=None):
        """Yields messages as they come, until none has come for timeout seconds."""
        while True:
            m = self.get(timeout, kinds)
            if m is None:
                return
            yield m

    def __iter__(self):
        return self.messages(timeout=None)

    def latest(self, kind=None):
        """The latest message of kind (None if none yet), or without kind a dict of each."""
        with self._lock:
            return self._latest.get(kind) if kind else dict(self._latest)

    def wait_for(self, kind, pred=lambda m: True, timeout=10.0):
        """The first message of kind for which pred(message) holds: the latest already
        received, or one to come; TimeoutError if none within timeout seconds. (With
        start(), what a command caused may have arrived before this is called.)"""
        self._not_in_callback()
        found, event = [], threading.Event()

        def watch(m):
            if not found and pred(m):
                found.append(m)
                event.set()

        self.on(kind, watch)
        latest = self.latest(kind)
        if latest is not None:
            watch(latest)
        try:
            deadline = time.monotonic() + timeout
            while not found:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"no {self.prefix}{kind} message matched within "
                                       f"{timeout} s")
                if self._thread:
                    event.wait(min(left, 0.1))
                else:
                    self.handle(min(left, 0.1))
            return found[0]
        finally:
            self.off(kind, watch)

    def drain(self):
        """Empties the queue (latest is kept); returns how many were dropped from it."""
        with self._lock:
            n = len(self._queue)
            self._queue.clear()
            self._queued_bytes = 0
            return n

    def fileno(self):
        """liblcm's descriptor: readable when a message waits (for select with other I/O)."""
        return self._lcm.fileno()

    def close(self):
        self.stop()
        with self._handling:
            self._lcm.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
