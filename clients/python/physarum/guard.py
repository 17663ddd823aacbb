"""guard.py - a kernel filter on liblcm's receive socket, as clients/lib/phc_udpm.c puts.

liblcm 1.3.1 trusts three things in a datagram's headers before any code of ours sees it:
a fragment's offset (its bounds check wraps at 2^32, and two 50-byte datagrams make it
copy far outside the message's buffer: SIGSEGV), that a fragment holds its whole 20-byte
header, and that a channel name ends within the datagram. A classic BPF filter attached
to its receive socket drops those datagrams in the kernel, and fragmented messages larger
than check.MAX_BYTES, which liblcm would otherwise hold until they complete.

The program is phc_udpm.c's, instruction for instruction (adversary.spoof sends both
receivers the datagrams it must drop). It goes on before the first subscription; what
the socket queued before it (liblcm's thread starts when the socket joins the group) is
read off and discarded, nobody having subscribed yet, and Lcm waits 5 ms for a datagram
already in liblcm's hands.
"""
import ctypes
import os
import socket
import struct

from . import check

SO_ATTACH_FILTER = getattr(socket, "SO_ATTACH_FILTER", 26)
MAGIC_SHORT, MAGIC_LONG = 0x4C433032, 0x4C433033
SHORT_HDR, LONG_HDR, CHANNEL_MAX = 8, 20, 64
UDP_HDR = 8  # a UDP socket's filter sees the datagram from its UDP header on
ACCEPT = 0xFFFFFFFF

# classic BPF opcodes (linux/filter.h)
LD_W_ABS, LD_H_ABS, LD_B_ABS, LD_W_LEN = 0x20, 0x28, 0x30, 0x80
JEQ_K, JGE_K, JGT_K, JGT_X = 0x15, 0x35, 0x25, 0x2D
RET_K, TAX = 0x06, 0x07


class _Program:
    def __init__(self):
        self.ins = []  # [code, jt, jf, k]

    def emit(self, code, k=0):
        self.ins.append([code, 0, 0, k])
        return len(self.ins) - 1

    def jump(self, at, when_true, to):
        self.ins[at][1 if when_true else 2] = to - at - 1

    def nul_search(self, start):
        """Accept if one of CHANNEL_MAX bytes from start is NUL; a load past the end drops."""
        tests = []
        for i in range(CHANNEL_MAX):
            self.emit(LD_B_ABS, UDP_HDR + start + i)
            tests.append(self.emit(JEQ_K, 0))
        drop, accept = self.emit(RET_K, 0), self.emit(RET_K, ACCEPT)
        for i, t in enumerate(tests):
            self.jump(t, True, accept)
            self.jump(t, False, t + 1 if i + 1 < CHANNEL_MAX else drop)


def program():
    """The filter's instructions, each (code, jt, jf, k)."""
    p = _Program()
    p.emit(LD_W_ABS, UDP_HDR)
    is_short = p.emit(JEQ_K, MAGIC_SHORT)
    is_long = p.emit(JEQ_K, MAGIC_LONG)
    other = p.emit(RET_K, 0)
    p.jump(is_long, False, other)
    p.jump(is_short, True, len(p.ins))
    p.nul_search(SHORT_HDR)
    p.jump(is_long, True, len(p.ins))
    p.emit(LD_W_LEN)
    whole = p.emit(JGE_K, UDP_HDR + LONG_HDR)
    p.emit(LD_W_ABS, UDP_HDR + 8)
    capped = p.emit(JGT_K, check.MAX_BYTES)
    p.emit(TAX)
    p.emit(LD_W_ABS, UDP_HDR + 12)
    within = p.emit(JGT_X)
    p.emit(LD_H_ABS, UDP_HDR + 16)
    first = p.emit(JEQ_K, 0)
    later = p.emit(RET_K, ACCEPT)
    p.emit(LD_W_ABS, UDP_HDR + 12)
    at_zero = p.emit(JEQ_K, 0)
    drop = p.emit(RET_K, 0)
    p.jump(whole, False, drop), p.jump(whole, True, whole + 1)
    p.jump(capped, True, drop), p.jump(capped, False, capped + 1)
    p.jump(within, True, drop), p.jump(within, False, within + 1)
    p.jump(first, False, later), p.jump(first, True, later + 1)
    p.jump(at_zero, False, drop), p.jump(at_zero, True, len(p.ins))
    p.nul_search(LONG_HDR)
    return [tuple(i) for i in p.ins]


def url_port(url):
    """The port of a udpm URL (LCM's 7667 when it names none), or None if not udpm."""
    if not url:
        return 7667
    if not url.startswith("udpm://"):
        return None
    host = url[7:].split("?", 1)[0]
    return int(host.rsplit(":", 1)[1]) if ":" in host else 7667


def _discard_queued(s):
    """Reads off what the socket queued before its filter (unfiltered, and unsubscribed)."""
    while True:
        try:
            s.recv(1, socket.MSG_DONTWAIT)
        except InterruptedError:
            continue
        except OSError:
            return


def attach(port):
    """Attaches the filter to every IPv4 datagram socket of this process bound to port;
    returns how many."""
    ins = program()
    raw = b"".join(struct.pack("=HBBI", *i) for i in ins)
    buf = ctypes.create_string_buffer(raw, len(raw))
    fprog = struct.pack("@HP", len(ins), ctypes.addressof(buf))
    guarded = 0
    for name in os.listdir("/proc/self/fd"):
        fd = int(name)
        try:
            s = socket.socket(fileno=fd)
        except OSError:
            continue  # not a socket, or gone
        try:
            if (s.family == socket.AF_INET and s.type == socket.SOCK_DGRAM
                    and s.getsockname()[1] == port):
                s.setsockopt(socket.SOL_SOCKET, SO_ATTACH_FILTER, fprog)
                _discard_queued(s)
                guarded += 1
        except OSError:
            pass
        finally:
            s.detach()  # the descriptor stays liblcm's
    return guarded
