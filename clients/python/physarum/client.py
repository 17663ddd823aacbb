"""client.py - the command channel: a ZeroMQ DEALER speaking msgpack to physarumd.

    c = physarum.Client("tcp://127.0.0.1:7700", name="my-controller")
    s = c.attract(120, 80, radius=3)["stimulus"]
    c.irradiate_rect(0, 0, 60, 200, weight=0.4)
    c.set(pID=0.01)
    r = c.step(500)            # {'ok': True, 'id': 7, 'step': 500, 'blobs': [...], ...}

Every command of msgs/PROTOCOL.md is a method (built from commands.py), returning the
reply as a dict: `ok`, `id`, `step`, `instance` and the command's fields. A refusal raises
CommandError (.code, .field, .message); no reply within the timeout raises TimeoutError; a
daemon that refuses the CURVE handshake raises HandshakeError as soon as it does. A reply
that is not physarumd's raises ProtocolError from the request it answers: the one its `id`
names or, without an `id`, the one a reply without `id` answers (see _route); one that
answers no request in flight is dropped. Either way it is counted (bad_replies).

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
# What decoding one reply may allocate (PROTOCOL.md "Limits"). The largest reply is a
# frame: commands.max_frame_bytes (4 MiB by default, 64 MiB at most) of pixels in a map of
# a dozen fields. msgpack checks each count below before it allocates for it.
FRAME_MAX = 64 << 20
REPLY_MAX = FRAME_MAX + (64 << 10)
_UNPACK_LIMITS = {
    "max_bin_len": FRAME_MAX,    # a frame's data
    "max_str_len": 1 << 20,      # names, messages, instance ids: a few hundred bytes
    # The longest arrays are list's stimuli and blobs' blobs: maps of 137 bytes or more,
    # so fewer than 2^19 fit in REPLY_MAX.
    "max_array_len": 1 << 20,
    "max_map_len": 1024,         # status's ~50 fields, get's ~30 parameters
    "max_ext_len": 0,            # the daemon sends no extension types
}
# A map or an array costs Python 56 to 72 bytes, from one byte of msgpack: a reply of
# N bytes may decode to at most N / CONTAINER_BYTES + CONTAINERS_MIN of them. The densest
# the daemon sends are a polygon's vertices, [x, y] in 19 bytes.
CONTAINER_BYTES = 16
CONTAINERS_MIN = 64
# A reply without an id answers a request the daemon could not read (PROTOCOL.md
# "Request envelope"), and is always one of these refusals.
_UNREAD_REFUSALS = ("bad_format", "limit_exceeded")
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
    """A reply that is not physarumd talking: not one msgpack map with a boolean `ok`, or
    beyond what a daemon sends (_UNPACK_LIMITS, CONTAINER_BYTES), or without a field
    its command always has."""


class HandshakeError(ConnectionError):
    """The daemon refused this client's handshake (CURVE key unlisted, wrong server key, or
    no keys given to a daemon that requires them); it will never answer this socket."""


class Pending:
    """A request in flight; result() waits for its reply."""

    def __init__(self, client, rid, cmd, timeout):
        self._client, self.id, self.cmd, self.timeout = client, rid, cmd, timeout
        self._reply = None
        self._error = None  # the ProtocolError of a reply to it that was not physarumd's

    def done(self):
        return self._reply is not None or self._error is not None

    def result(self, timeout=None):
        """The reply (a dict); CommandError when refused, ProtocolError when the reply was
        not physarumd's, TimeoutError when none comes within timeout seconds (default:
        the request's)."""
        if not self.done():
            self._client._wait(self, self.timeout if timeout is None else timeout)
        if self._error is not None:
            raise self._error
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
                 timeout=10.0, context=None, max_in_flight=256, max_reply_bytes=REPLY_MAX):
        """endpoint: the daemon's commands.endpoint. name: the ZMQ_ROUTING_ID, the daemon's
        name for this client and the owner of its stimuli (1 to 255 bytes; None: libzmq's).
        server_key, key: CURVE, as physarum-ctl's --server-key (the daemon's public key,
        Z85 or its .pub file) and --key (this client's secret .key file, mode 0600).
        timeout: seconds a call waits for its reply. max_in_flight: requests submitted
        and not answered at most; submit() waits for replies beyond it. max_reply_bytes:
        the largest reply taken (libzmq drops the connection, and the request times out,
        beyond it): by default a 64 MiB frame's, the most commands.max_frame_bytes allows;
        a daemon with the default 4 MiB frames never sends more than 4 MiB + 64 KiB, and
        decoding a hostile reply may hold about 24 times its bytes (README)."""
        if not isinstance(endpoint, str) or "://" not in endpoint:
            raise ValueError(f"bad endpoint {endpoint!r}: e.g. tcp://127.0.0.1:7700")
        if not (timeout > 0):
            raise ValueError("timeout must be a positive number of seconds")
        if not (isinstance(max_reply_bytes, int) and 0 < max_reply_bytes):
            raise ValueError("max_reply_bytes must be a positive number of bytes")
        self.max_reply_bytes = max_reply_bytes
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
        self.stray_replies = 0  # replies to no request in flight (one that timed out)
        self.bad_replies = 0    # replies that were not physarumd's (ProtocolError)
        self._last_dropped = None  # why the last that answered no request was, for
                                   # TimeoutError

    def _setup(self, name, curve):
        s = self._sock
        s.setsockopt(zmq.LINGER, 0)
        s.setsockopt(zmq.MAXMSGSIZE, self.max_reply_bytes)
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
        while not pending.done():
            left = deadline - time.monotonic()
            ready = dict(poller.poll(max(0, int(left * 1000)))) if left > 0 else {}
            if self._mon in ready:
                self._handshake_failed()
            if self._sock in ready:
                # until the queue is empty, but no longer than pending's wait: a daemon
                # that sends replies faster than they decode keeps it full for ever
                while not pending.done() and time.monotonic() < deadline:
                    try:
                        data = self._sock.recv(zmq.NOBLOCK)
                    except zmq.Again:
                        break
                    self._take(data)
            elif left <= 0 or not ready:
                if not pending.done() and time.monotonic() >= deadline:
                    self._pending.pop(pending.id, None)  # a late reply will be dropped
                    raise TimeoutError(f"no reply to {pending.cmd} from {self.endpoint} "
                                       f"within {timeout:g} s ({self._why_none()})")

    def _why_none(self):
        if self._last_dropped is None:
            return "is physarumd running?"
        return f"a reply that was not physarumd's was dropped: {self._last_dropped}"

    def _take(self, data):
        """One reply, settled: its request gets it (or the ProtocolError of a bad one), or
        it is dropped. It never raises: raising here left the request it answers in
        _pending for ever, and the replies behind it unread."""
        try:
            reply = _parse(data)
        except ProtocolError as e:
            self._refuse(_id_of(data), e)
            return
        self._route(reply)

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

    def _refuse(self, rid, error):
        """A reply that was not physarumd's (error) fails the request it answers: the one
        its id rid names, or without one (_NO_ID) the one a reply without id answers.
        When that is no request in flight (an id not ours), it is dropped."""
        self.bad_replies += 1
        if rid is _NO_ID:
            rid = self._oldest_unread()
        p = self._pending.pop(rid, None) if _is_id(rid) else None
        if p is None:
            self._last_dropped = str(error)
            return
        p._error = error

    def _route(self, reply):
        if "id" in reply:
            rid = reply["id"]
            if not _is_id(rid):
                self._refuse(rid, ProtocolError(f"a reply whose id {rid!r} is not an "
                                                "integer: this client sent no such id"))
                return
        elif _answers_unread(reply):
            rid = self._oldest_unread()
        else:
            self._refuse(_NO_ID, ProtocolError(
                f"a reply without an id that is not a refusal of "
                f"{' or '.join(_UNREAD_REFUSALS)}: physarumd echoes every id it read"))
            return
        p = self._pending.pop(rid, None)
        if p is None:
            self.stray_replies += 1  # the reply to a request that timed out
            return
        inst = reply.get("instance")
        if inst is not None:
            if self.instance is not None and inst != self.instance:
                self.restarts += 1
            self.instance = inst
        p._reply = reply

    def _oldest_unread(self):
        """The id of the request a reply without id answers (None when none is in
        flight). Replies come in the order requests are read but for lockstep steps',
        which wait for their steps: so it is the oldest request in flight that is not a
        step."""
        return next((i for i, p in self._pending.items() if p.cmd != "step"),
                    next(iter(self._pending), None))

    # ---- lockstep ----------------------------------------------------------------------

    def run(self, steps, every=1, callback=None, timeout=None):
        """A deterministic control loop: puts the daemon in lockstep and runs `steps` steps,
        `every` at a time; after each chunk calls callback(reply) with the step reply
        (blobs, strays, state_hash, step) and stops early when it returns True. The same
        seed, names and callback give the same states (PROTOCOL.md "Writing a controller", Hashes).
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
        return {"steps": done, "step": _required_int(last, "step"),
                "state_hash": last.get("state_hash"), "stopped": stopped, "reply": last}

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


class _TooManyContainers(Exception):
    pass


class _ContainerBudget:
    """msgpack's object_hook and list_hook: counts the maps and arrays a reply decodes to
    and stops the decoding past its share (CONTAINER_BYTES), so that what it holds stays
    a few times the reply's bytes (an array of empty maps was 83 times)."""

    def __init__(self, nbytes):
        self.left = nbytes // CONTAINER_BYTES + CONTAINERS_MIN

    def __call__(self, container):
        self.left -= 1
        if self.left < 0:
            raise _TooManyContainers
        return container


def _decoding(nbytes):
    """msgpack's options for a reply of nbytes: the bounds above, and any key (a bad one
    must be a ProtocolError, not msgpack's refusal of a non-string key)."""
    budget = _ContainerBudget(nbytes)
    return dict(raw=False, unicode_errors="surrogateescape", strict_map_key=False,
                object_hook=budget, list_hook=budget, **_UNPACK_LIMITS)


# What decoding a hostile reply may raise: TypeError for a map key that is an array or a
# map (unhashable), ValueError for a count beyond _UNPACK_LIMITS or an extension, msgpack's
# StackError for nesting too deep, OutOfData (an UnpackException) for truncated input.
_DECODE_ERRORS = (msgpack.UnpackException, ValueError, TypeError, _TooManyContainers)


def _parse(data):
    """One reply, decoded within the bounds above; ProtocolError if it is not one."""
    try:
        reply = msgpack.unpackb(data, **_decoding(len(data)))
    except _TooManyContainers:
        raise ProtocolError(f"a reply of {len(data)} bytes holding more maps and arrays "
                            f"than physarumd sends (one per {CONTAINER_BYTES} bytes)") from None
    except _DECODE_ERRORS as e:
        why = str(e) or type(e).__name__  # StackError says nothing
        raise ProtocolError(f"a reply that is not one msgpack map: {why}") from None
    if not isinstance(reply, dict) or not isinstance(reply.get("ok"), bool):
        raise ProtocolError("a reply without a boolean 'ok': not physarumd")
    if not reply["ok"]:
        _check_refusal(reply)
    return reply


def _check_refusal(reply):
    """A refusal's error, message and field are strings (PROTOCOL.md "Reply"): CommandError
    and the no-id matching read them as such."""
    if not isinstance(reply.get("error"), str):
        raise ProtocolError("a refusal without a string 'error': not physarumd")
    for field in ("message", "field"):
        if not isinstance(reply.get(field, ""), str):
            raise ProtocolError(f"a refusal whose '{field}' is not a string: not physarumd")


_NO_ID = object()  # a reply without an id, or whose id cannot be read


def _id_of(data):
    """The id of a reply _parse refused, so that the refusal fails its request: read when
    it is a map whose "id" can be (decoding its keys one by one, skipping their values);
    _NO_ID otherwise."""
    try:
        u = msgpack.Unpacker(max_buffer_size=max(len(data), 1), **_decoding(len(data)))
        u.feed(data)
        for _ in range(u.read_map_header()):
            if u.unpack() == "id":
                return u.unpack()
            u.skip()
    except _DECODE_ERRORS:
        pass
    return _NO_ID


def _is_id(rid):
    """Whether rid can be the id of one of this client's requests: an int (not a bool,
    which Python counts as one: True would be request 1)."""
    return type(rid) is int


def _answers_unread(reply):
    """Whether a reply without an id can be physarumd's: only a request the daemon could
    not read is answered without its id (over commands.max_message_bytes, or
    bad_format), and always with that refusal."""
    return reply["ok"] is False and reply["error"] in _UNREAD_REFUSALS


def _required_int(reply, field):
    """reply[field], an integer, or ProtocolError naming the field."""
    value = reply.get(field)
    if type(value) is not int:
        raise ProtocolError(f"a reply without an integer '{field}': not physarumd")
    return value
