"""lcm.py - the real LCM transport, Debian's liblcm1 (liblcm.so.1), through ctypes.

Only the library's own calls: lcm_create, lcm_subscribe with a C callback, lcm_handle_timeout,
lcm_get_fileno, lcm_subscription_set_queue_capacity, lcm_unsubscribe, lcm_publish and
lcm_destroy. No datagram is read or reassembled here: liblcm does that, behind a kernel
filter on its receive socket that drops what liblcm 1.3.1 mishandles (guard.py). A handler gets the
channel, a copy of the message's bytes and the receive time; what the bytes say is checked
elsewhere (check.py) before anything decodes them.

An Lcm is used by one thread at a time (liblcm's lcm_t is not guarded).
"""
import ctypes
import ctypes.util
import time

from . import guard

LIBRARY = "liblcm.so.1"
DEFAULT_URL = "udpm://239.255.76.67:7667?ttl=0"


class _RecvBuf(ctypes.Structure):
    """lcm_recv_buf_t of /usr/include/lcm/lcm.h (LCM 1.3)."""
    _fields_ = [("data", ctypes.c_void_p), ("data_size", ctypes.c_uint32),
                ("recv_utime", ctypes.c_int64), ("lcm", ctypes.c_void_p)]


# void (*lcm_msg_handler_t)(const lcm_recv_buf_t *rbuf, const char *channel, void *user)
_HANDLER = ctypes.CFUNCTYPE(None, ctypes.POINTER(_RecvBuf), ctypes.c_char_p, ctypes.c_void_p)
_lib = None


def _load():
    global _lib
    if _lib is not None:
        return _lib
    try:
        lib = ctypes.CDLL(LIBRARY)
    except OSError:
        name = ctypes.util.find_library("lcm")
        if not name:
            raise OSError("liblcm is not installed: apt-get install liblcm1") from None
        lib = ctypes.CDLL(name)
    vp, cp, i = ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int
    for fn, res, args in (("lcm_create", vp, [cp]), ("lcm_destroy", None, [vp]),
                          ("lcm_get_fileno", i, [vp]),
                          ("lcm_subscribe", vp, [vp, cp, _HANDLER, vp]),
                          ("lcm_unsubscribe", i, [vp, vp]),
                          ("lcm_subscription_set_queue_capacity", i, [vp, i]),
                          ("lcm_handle_timeout", i, [vp, i]),
                          ("lcm_publish", i, [vp, cp, vp, ctypes.c_uint])):
        f = getattr(lib, fn)
        f.restype, f.argtypes = res, args
    _lib = lib
    return lib


class Subscription:
    """One lcm_subscribe; it keeps its C callback alive for as long as liblcm may call it."""

    def __init__(self, ptr, callback):
        self._ptr, self._callback = ptr, callback

    def set_queue_capacity(self, n):
        """How many received messages liblcm queues for this subscription (default 30)."""
        if _load().lcm_subscription_set_queue_capacity(self._ptr, int(n)) != 0:
            raise OSError("lcm_subscription_set_queue_capacity failed")


class Lcm:
    """An lcm_t. close() (or the context manager) destroys it; close twice is harmless."""

    def __init__(self, url=DEFAULT_URL):
        self._lib = _load()
        self.url = url
        self._lcm = self._lib.lcm_create(url.encode())
        if not self._lcm:
            raise OSError(f"LCM could not start on {url} (udpm needs a multicast route: "
                          "run inside clients/physarum-netns, README \"Telemetry needs a "
                          "multicast route\")")
        port = guard.url_port(url)
        if port is not None and (self._lib.lcm_get_fileno(self._lcm) < 0
                                 or guard.attach(port) < 1):
            self._lib.lcm_destroy(self._lcm)
            self._lcm = None
            raise OSError(f"could not guard LCM's receive socket on {url} (guard.py)")
        if port is not None:
            time.sleep(0.005)  # one datagram read by liblcm before the filter, in its hands
        self._subs = []
        self.handler_errors = 0  # exceptions handlers raised (they cannot cross liblcm)
        self._interrupt = None   # a Ctrl-C inside a handler, raised when liblcm returns

    def subscribe(self, channel_regex, handler):
        """handler(channel: str, data: bytes, recv_utime: int) for each message on the
        channels matching channel_regex (LCM's anchored regex). Exceptions cannot cross
        liblcm: those the handler raises are counted in handler_errors, but for Ctrl-C
        (KeyboardInterrupt) and SystemExit, which handle() raises once liblcm returns."""
        self._alive()

        def trampoline(rbuf, channel, _user):
            try:
                rb = rbuf.contents
                data = ctypes.string_at(rb.data, rb.data_size) if rb.data_size else b""
                handler(channel.decode("utf-8", "replace"), data, rb.recv_utime)
            except (KeyboardInterrupt, SystemExit) as e:  # raised again by handle()
                self._interrupt = e
            except BaseException:  # noqa: B902 - nothing may unwind through C
                self.handler_errors += 1

        cb = _HANDLER(trampoline)
        ptr = self._lib.lcm_subscribe(self._lcm, channel_regex.encode(), cb, None)
        if not ptr:
            raise OSError(f"lcm_subscribe({channel_regex!r}) failed")
        sub = Subscription(ptr, cb)
        self._subs.append(sub)
        return sub

    def unsubscribe(self, sub):
        self._alive()
        if sub in self._subs:
            self._lib.lcm_unsubscribe(self._lcm, sub._ptr)
            self._subs.remove(sub)

    def handle(self, timeout):
        """Waits up to timeout seconds for one message and dispatches it to the handlers:
        True when one was handled, False on timeout."""
        self._alive()
        ms = max(0, min(int(timeout * 1000), 2**31 - 1))
        r = self._lib.lcm_handle_timeout(self._lcm, ms)
        if self._interrupt is not None:
            e, self._interrupt = self._interrupt, None
            raise e
        if r < 0:
            raise OSError("lcm_handle_timeout failed")
        return r > 0

    def fileno(self):
        """A descriptor that is readable when a message is waiting (for select/poll)."""
        self._alive()
        return self._lib.lcm_get_fileno(self._lcm)

    def publish(self, channel, data):
        self._alive()
        buf = ctypes.create_string_buffer(bytes(data), len(data))
        if self._lib.lcm_publish(self._lcm, channel.encode(), buf, len(data)) != 0:
            raise OSError(f"lcm_publish on {channel} failed")

    def close(self):
        if self._lcm:
            for sub in list(self._subs):
                self._lib.lcm_unsubscribe(self._lcm, sub._ptr)
            self._subs.clear()
            self._lib.lcm_destroy(self._lcm)
            self._lcm = None

    def _alive(self):
        if not self._lcm:
            raise ValueError("this Lcm is closed")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
