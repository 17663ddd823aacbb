"""text.py - strings from the network made safe for a terminal (as phc_escape does).

Telemetry strings (a status's mode, a stimulus's owner, events) are anyone's bytes:
print escape(s), not s, so that a spoofer's escape sequences stay text.
"""


def escape(s):
    """s with every character outside printable ASCII as \\xHH (or \\uHHHH), and '\\' as
    '\\\\'."""
    out = []
    for ch in s:
        o = ord(ch)
        if ch == "\\":
            out.append("\\\\")
        elif 0x20 <= o < 0x7f:
            out.append(ch)
        elif o < 0x100:
            out.append(f"\\x{o:02x}")
        else:
            out.append(f"\\u{o:04x}" if o < 0x10000 else f"\\U{o:08x}")
    return "".join(out)
