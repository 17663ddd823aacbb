"""client.py - the command channel: a ZeroMQ DEALER speaking msgpack to physarumd.

    c = physarum.Client("tcp://127.0.0.1:7700", name="my-controller")
    s = c.attract(120, 80, radius=3)["stimulus"]
    c.irradiate_rect(0, 0, 60, 200, weight=0.4)
    c.set(pID=0.01)
    r = c.step(500)            # {'ok': True, 'id': 7, 'step': 500, 'blobs': [...], ...}

Every command of msgs/PROTOCOL.md is a method (built from commands.py), returning the
reply as a dict: `ok`, `id`, `step`, `instance` and the command's fields. A refusal raises
CommandError (.code, .field, .message); no reply within the timeout raises TimeoutError; a
daemon that refuses the CURVE handshake raises HandshakeError as soon as it does.

A Client is NOT thread-safe (a ZeroMQ socket is not): give each thread its own. Using one
from two threads at once raises RuntimeError rather than corrupting the exchange. For many
requests in flight, use submit() or pipeline(): replies are matched to requests by `id`.
"""
import inspect
import itertools
import struct
import threading
import time

import msgpack
import zmq

from . import commands, keys

DEFAULT_ENDPOINT = "tcp://127.0.0.1:7700"
REPLY_MAX = 65 << 20  # a 64 MiB frame (commands.max_frame_bytes at most) and its map
# Handshake failures the monitor reports: an unlisted key is AUTH; a wrong server key only
# NO_DETAIL (the daemon cannot decrypt and hangs up). No keys to a CURVE daemon is PROTOCOL
# when this side reads the daemon's greeting first, NO_DETAIL when the daemon hangs up
# first, which is a race: on a loaded machine PROTOCOL took up to 10 s of retries to come.
# To a plain client one NO_DETAIL may be any early close, so it fails on EARLY_CLOSES of
# them in a row with no handshake between (about 0.3 s of libzmq's retries).
_FAILED = zmq.EVENT_HANDSHAKE_FAILED_AUTH | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
_NO_DETAIL = zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL
_WATCHED = _FAILED | _NO_DETAIL | zmq.EVENT_HANDSHAKE_SUCCEEDED
EARLY_CLOSES = 3


class CommandError(Exception):
    """The daemon refused a request: code (PROTOCOL.md "Error codes"), field (the one at
    fault, "" when none is), message (the daemon's sentence), reply (all of it; an
    interrupted step's carries steps_done). The daemon changed nothing (but for
    `interrupted`)."""

    def __init__(self, cmd, reply):
        self.cmd, self.reply = cmd, reply
        self.code = reply.get("error", "")
        self.field = reply.get("field", "")
        self.message = reply.get("message", "")
        where = f" ({self.field})" if self.field else ""
        super().__init__(f"{cmd}: {self.code}{where}: {self.message}")


class ProtocolError(Exception):
    """A reply that is not one msgpack map with a boolean `ok`: not physarumd talking."""


class HandshakeError(ConnectionError):
    """The daemon refused this client's handshake (CURVE key unlisted, wrong server key, or
    no keys given to a daemon that requires them); it will never answer this socket."""


class Pending:
    """A request in flight; result() waits for its reply."""

    def __init__(self, client, rid, cmd, timeout):
        self._client, self.id, self.cmd, self.timeout = client, rid, cmd, timeout
        self._reply = None

    def done(self):
        return self._reply is not None

    def result(self, timeout=None):
        """The reply (a dict); CommandError when refused, TimeoutError when it does not
        come within timeout seconds (default: the request's)."""
        if self._reply is None:
            self._client._wait(self, self.timeout if timeout is None else timeout)
        if not self._reply.get("ok"):
            raise CommandError(self.cmd, self._reply)
        return self._reply


def _signature(cmd, shape=None):
    """The method's signature: positional fields first (required ones without default),
    every other field keyword-only, and timeout (seconds, this call only)."""
    P = inspect.Parameter
    params = [P("self", P.POSITIONAL_ONLY)]
    taken = set(commands.SHAPE_FIELDS) if shape else set()
    positional = commands.SHAPES[shape] if shape else cmd.positional
    fields = {f.name: f for f in cmd.fields}
    for name in positional:
        required = shape is not None or fields[name].required
        params.append(P(name, P.POSITIONAL_OR_KEYWORD,
                        default=P.empty if required else None))
    for f in cmd.fields:
        if f.name not in positional and f.name not in taken:
            params.append(P(f.name, P.KEYWORD_ONLY, default=None))
    params.append(P("timeout", P.KEYWORD_ONLY, default=None))
    if cmd.name == "set":
        params.append(P("parameters", P.VAR_KEYWORD))
    return inspect.Signature(params)


def _method(cmd, shape=None):
    sig = _signature(cmd, shape)

    def method(self, *args, **kwargs):
        bound = sig.bind(self, *args, **kwargs)
        fields = {k: v for k, v in bound.arguments.items()
                  if k not in ("self", "timeout", "parameters") and v is not None}
        if shape:
            fields["shape"] = shape
        more = bound.arguments.get("parameters")
        if more:  # set(pID=0.01, SO=9): a params map, all or nothing
            fields["params"] = {**fields.get("params", {}), **more}
        return self._dispatch(cmd.name, fields, bound.arguments.get("timeout"))

    method.__name__ = f"{cmd.name}_{shape}" if shape else cmd.name
    method.__qualname__ = method.__name__
    method.__signature__ = sig
    method.__doc__ = cmd.doc if not shape else f"{cmd.name} with shape {shape}. {cmd.doc}"
    return method


class _Methods:
    """One method per command of commands.COMMANDS, and per shape of the region commands."""


for _c in commands.COMMANDS:
    setattr(_Methods, _c.name, _method(_c))
    if _c.name in commands.REGION_COMMANDS:
        for _s in commands.REGION_COMMANDS[_c.name]:
            setattr(_Methods, f"{_c.name}_{_s}", _method(_c, _s))


class Pipeline(_Methods):
    """The client's methods returning Pending instead of waiting: many requests in flight.

        p = c.pipeline()
        pending = [p.status() for _ in range(100)]
        replies = p.results()
    """

    def __init__(self, client):
        self._client, self.pending = client, []

    def _dispatch(self, name, fields, timeout):
        p = self._client.submit(name, timeout=timeout, **fields)
        self.pending.append(p)
        return p

    def results(self, timeout=None):
        """Every reply, in the order of the requests (CommandError for the first refused)."""
        return [p.result(timeout) for p in self.pending]


class Client(_Methods):
    def __init__(self, endpoint=DEFAULT_ENDPOINT, name=None, server_key=None, key=None,
                 timeout=10.0, context=None, max_in_flight=256):
        """endpoint: the daemon's commands.endpoint. name: the ZMQ_ROUTING_ID, the daemon's
        name for this client and the owner of its stimuli (1 to 255 bytes; None: libzmq's).
        server_key, key: CURVE, as physarum-ctl's --server-key (the daemon's public key,
        Z85 or its .pub file) and --key (this client's secret .key file, mode 0600).
        timeout: seconds a call waits for its reply. max_in_flight: requests submitted
        and not answered at most; submit() waits for replies beyond it."""
        if not isinstance(endpoint, str) or "://" not in endpoint:
            raise ValueError(f"bad endpoint {endpoint!r}: e.g. tcp://127.0.0.1:7700")
        if not (timeout > 0):
            raise ValueError("timeout must be a positive number of seconds")
        self.endpoint, self.timeout, self.max_in_flight = endpoint, timeout, max(1, max_in_flight)
        curve = None
        if server_key is not None or key is not None:
            if server_key is None:
                raise keys.KeyFileError("CURVE needs both server_key and key")
            curve = keys.curve_keys(server_key, key)
        self.curve = curve is not None
        self._early_closes = 0  # NO_DETAIL failures in a row (a plain client's)
        self._ctx = context or zmq.Context.instance()
        self._sock = self._ctx.socket(zmq.DEALER)
        self._mon = None
        try:
            self._setup(name, curve)
        except BaseException:
            self.close()
            raise
        self._ids = itertools.count(1)
        self._pending = {}  # id -> Pending, in the order sent
        self._busy = threading.Lock()
        self.instance = None  # the daemon's instance id, from the last reply
        self.restarts = 0     # times it changed: the daemon restarted (stimulus ids void)
        self.stray_replies = 0

    def _setup(self, name, curve):
        s = self._sock
        s.setsockopt(zmq.LINGER, 0)
        s.setsockopt(zmq.MAXMSGSIZE, REPLY_MAX)
        if name is not None:
            rid = name.encode() if isinstance(name, str) else bytes(name)
            if not 1 <= len(rid) <= 255:
                raise ValueError("name must be 1 to 255 bytes")
            s.setsockopt(zmq.ROUTING_ID, rid)
        if curve:
            s.curve_serverkey, s.curve_publickey, s.curve_secretkey = curve
        # Watched with or without CURVE: a daemon that requires CURVE fails a plain
        # client's handshake without a word, and the monitor is the only way to say why.
        self._mon = s.get_monitor_socket(_WATCHED)
        try:
            s.connect(self.endpoint)
        except zmq.ZMQError as e:
            raise ValueError(f"bad endpoint {self.endpoint!r}: {e}") from None

    # ---- requests ----------------------------------------------------------------------

    def _guard(self):
        if not self._busy.acquire(blocking=False):
            raise RuntimeError("a physarum.Client was used by two threads at once: give "
                               "each thread its own Client")

    def submit(self, cmd, timeout=None, **fields):
        """Sends one request and returns its Pending at once (fields as PROTOCOL.md names
        them; None values are left out)."""
        self._guard()
        try:
            return self._submit(cmd, fields, timeout)
        finally:
            self._busy.release()

    def _submit(self, cmd, fields, timeout):
        if self._sock is None:
            raise ValueError("this Client is closed")
        while len(self._pending) >= self.max_in_flight:
            self._pump(self.timeout, next(iter(self._pending.values())))
        rid = next(self._ids)
        req = {"cmd": cmd, "id": rid}
        req.update((k, v) for k, v in fields.items() if v is not None)
        p = Pending(self, rid, cmd, self.timeout if timeout is None else timeout)
        self._sock.send(msgpack.packb(req, use_bin_type=True))
        self._pending[rid] = p
        return p

    def call(self, cmd, timeout=None, **fields):
        """Sends one request and waits for its reply (see Pending.result)."""
        return self.submit(cmd, timeout, **fields).result()

    def _dispatch(self, name, fields, timeout):
        return self.call(name, timeout, **fields)

    def request(self, req, timeout=None):
        """A request given whole as a dict ({"cmd": ..., fields}); its id is the client's."""
        req = dict(req)
        cmd = req.pop("cmd", None)
        req.pop("id", None)
        if not isinstance(cmd, str):
            raise ValueError("a request needs a 'cmd' string")
        return self.call(cmd, timeout, **req)

    def pipeline(self):
        return Pipeline(self)

    # ---- replies -----------------------------------------------------------------------

    def _wait(self, pending, timeout):
        self._guard()
        try:
            self._pump(timeout, pending)
        finally:
            self._busy.release()

    def _pump(self, timeout, pending):
        """Reads replies until pending's has come; TimeoutError after timeout seconds."""
        deadline = time.monotonic() + timeout
        poller = zmq.Poller()
        poller.register(self._sock, zmq.POLLIN)
        poller.register(self._mon, zmq.POLLIN)
        while pending._reply is None:
            left = deadline - time.monotonic()
            ready = dict(poller.poll(max(0, int(left * 1000)))) if left > 0 else {}
            if self._mon in ready:
                self._handshake_failed()
            if self._sock in ready:
                while True:
                    try:
                        data = self._sock.recv(zmq.NOBLOCK)
                    except zmq.Again:
                        break
                    self._route(_parse(data))
            elif left <= 0 or not ready:
                if pending._reply is None and time.monotonic() >= deadline:
                    self._pending.pop(pending.id, None)  # a late reply will be dropped
                    raise TimeoutError(f"no reply to {pending.cmd} from {self.endpoint} "
                                       f"within {timeout:g} s (is physarumd running?)")

    def _handshake_failed(self):
        failed = False
        while True:
            try:
                frames = self._mon.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                break
            if len(frames[0]) == 6:  # the event frame: uint16 event, uint32 value
                failed |= self._failed_by(struct.unpack("<HI", frames[0])[0])
        if not failed:
            return
        self._pending.clear()
        if self.curve:
            raise HandshakeError(f"{self.endpoint} refused this client's CURVE key (or the "
                                 "server key is wrong)")
        raise HandshakeError(f"{self.endpoint} failed the handshake: a daemon with CURVE on "
                             "needs server_key and key (or it is not physarumd)")

    def _failed_by(self, event):
        """Whether a monitor event says the handshake failed (see _FAILED above)."""
        if event & zmq.EVENT_HANDSHAKE_SUCCEEDED:
            self._early_closes = 0
            return False
        if event & _FAILED:
            return True
        if event & _NO_DETAIL:
            self._early_closes += 1
            return self.curve or self._early_closes >= EARLY_CLOSES
        return False

    def _route(self, reply):
        rid = reply.get("id")
        if "id" not in reply and self._pending:
            # Only a request the daemon could not read is answered without its id (over
            # commands.max_message_bytes, or bad_format). Replies come in the order
            # requests are read but for lockstep steps', which wait for their steps: so it
            # is the oldest request in flight that is not a step.
            rid = next((i for i, p in self._pending.items() if p.cmd != "step"),
                       next(iter(self._pending)))
        p = self._pending.pop(rid, None) if isinstance(rid, int) else None
        if p is None:
            self.stray_replies += 1  # the reply to a request that timed out
            return
        inst = reply.get("instance")
        if inst is not None:
            if self.instance is not None and inst != self.instance:
                self.restarts += 1
            self.instance = inst
        p._reply = reply

    # ---- lockstep ----------------------------------------------------------------------

    def run(self, steps, every=1, callback=None, timeout=None):
        """A deterministic control loop: puts the daemon in lockstep and runs `steps` steps,
        `every` at a time; after each chunk calls callback(reply) with the step reply
        (blobs, strays, state_hash, step) and stops early when it returns True. The same
        seed, names and callback give the same states (PROTOCOL.md "Hashes").
        Returns {"steps": run, "step": the daemon's step, "state_hash", "stopped", "reply"}."""
        if steps < 0 or every < 1:
            raise ValueError("steps must be >= 0 and every >= 1")
        self.lockstep()
        done, last, stopped = 0, None, False
        while done < steps:
            n = min(every, steps - done)
            last = self.step(n, timeout=timeout)
            done += n
            if callback is not None and callback(last):
                stopped = True
                break
        if last is None:
            last = self.status(hash=True)
        return {"steps": done, "step": last["step"], "state_hash": last.get("state_hash"),
                "stopped": stopped, "reply": last}

    # ---- lifetime ----------------------------------------------------------------------

    def close(self):
        """Closes the socket; pending requests are abandoned. Closing twice is harmless."""
        if self._mon is not None:
            try:
                self._sock.disable_monitor()
            except zmq.ZMQError:
                pass
            self._mon.close(0)
            self._mon = None
        if self._sock is not None:
            self._sock.close(0)
            self._sock = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass


def _parse(data):
    try:
        reply = msgpack.unpackb(data, raw=False, unicode_errors="surrogateescape",
                                strict_map_key=False)
    except (msgpack.ExtraData, ValueError, msgpack.UnpackException) as e:
        raise ProtocolError(f"a reply that is not one msgpack map: {e}") from None
    if not isinstance(reply, dict) or not isinstance(reply.get("ok"), bool):
        raise ProtocolError("a reply without a boolean 'ok': not physarumd")
    return reply
