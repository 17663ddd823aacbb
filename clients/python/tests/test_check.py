"""test_check.py - datagrams are checked before the generated classes decode them, and the
package refuses exactly what the C clients refuse (phc_lcm_decode, via lcm_verdict)."""
import math
import os
import random
import struct
import subprocess

import pytest

import physarum
from physarum import check
from conftest import SOURCE, TOOLS

TYPES = ("flux_frame_t", "blob_t", "blobs_t", "stimulus_t", "stimuli_t", "status_t", "event_t")


def blob(i, count, cx=50.0, cy=40.0, absorbed=()):
    b = physarum.blob_t()
    b.id, b.parent, b.count, b.area, b.cx, b.cy = i, 0, count, count // 2, cx, cy
    b.x0, b.y0, b.x1, b.y1 = int(cx) - 5, int(cy) - 5, int(cx) + 5, int(cy) + 5
    b.orientation, b.eccentricity, b.major, b.minor, b.circularity = 10.0, 0.3, 4.0, 3.0, 0.9
    b.mean_flux, b.vx, b.vy, b.born, b.lineage_step = 2.5, 0.1, -0.1, 3, 0
    b.absorbed, b.nabsorbed = list(absorbed), len(absorbed)
    return b


def stimulus(i, shape="disc", verts=()):
    s = physarum.stimulus_t()
    s.id, s.kind, s.shape, s.x, s.y, s.r = i, "light", shape, 10.0, 12.0, 5.0
    s.vx, s.vy, s.nverts = [v[0] for v in verts], [v[1] for v in verts], len(verts)
    s.weight, s.placed, s.owner = 0.4, 7, "owner-\u00e9"
    return s


def samples():
    """One valid message of each type, with every array and string non-empty."""
    f = physarum.flux_frame_t()
    f.step, f.kind, f.crop_width, f.crop_height, f.downsample = 5, 0, 6, 4, 2
    f.width, f.height, f.scale, f.auto_scale, f.size, f.data = 3, 2, 9.5, True, 6, bytes(range(6))
    bs = physarum.blobs_t()
    bs.step, bs.blobs = 10, [blob(1, 300, absorbed=(4, 5)), blob(2, 100, 80, 90)]
    bs.nblobs, bs.strays = 2, 7
    bs.particles = 407
    ss = physarum.stimuli_t()
    ss.items = [stimulus(1), stimulus(2, "polygon", [(1, 1), (9, 1), (5, 8)])]
    ss.count = 2
    st = physarum.status_t()
    st.mode, st.particles, st.seed, st.state_hash = "lockstep", 800, 3, -5
    ev = physarum.event_t()
    ev.client, ev.command, ev.args, ev.result, ev.message = "c", "attract", "{}", "ok", "m"
    return {"flux_frame_t": f, "blob_t": blob(1, 10, absorbed=(2,)), "blobs_t": bs,
            "stimulus_t": stimulus(3, "polygon", [(0, 0), (4, 0), (0, 4), (4, 4)]),
            "stimuli_t": ss, "status_t": st, "event_t": ev}


SAMPLES = {t: m.encode() for t, m in samples().items()}


def refused(t, data, reason=None):
    with pytest.raises(check.DecodeError) as e:
        check.decode(t, data)
    if reason:
        assert e.value.reason == reason, str(e.value)
    return e.value


def count_offsets(t, data):
    """Where each count field of data lies: (offset, field) for every one, nested too."""
    out = []

    def walk(t, pos):
        counts = {}
        for field, code in check.LAYOUTS[t]:
            if isinstance(code, tuple):
                kind, elem, cnt = code
                if kind == "array":
                    pos += counts[cnt] * check._SIZE[elem]
                else:
                    for _ in range(counts[cnt]):
                        pos = walk(elem, pos)
            elif code == "str":
                pos += 4 + struct.unpack_from(">i", data, pos)[0]
            else:
                if code == "i32":
                    counts[field] = struct.unpack_from(">i", data, pos)[0]
                    if any(isinstance(c, tuple) and c[2] == field for _, c in check.LAYOUTS[t]):
                        out.append((pos, f"{t}.{field}"))
                pos += check._SIZE[code]
        return pos

    assert walk(t, 8) == len(data)
    return out


def test_valid_messages_decode_as_encoded():
    for t, m in samples().items():
        d = check.decode(t, SAMPLES[t])
        for name in m.__slots__:
            if name not in ("blobs", "items"):
                assert list(getattr(d, name)) == list(getattr(m, name)) if isinstance(
                    getattr(m, name), (list, tuple)) else getattr(d, name) == getattr(m, name)


def test_the_c_encoders_samples_decode():
    # tests/fuzz/corpus/lcm_<type>/sample: encoded by the generated C code
    for t in TYPES:
        with open(os.path.join(SOURCE, "tests", "fuzz", "corpus", f"lcm_{t}", "sample"), "rb") as f:
            check.decode(t, f.read())


def test_every_truncation_is_refused():
    for t, data in SAMPLES.items():
        for n in range(len(data)):
            refused(t, data[:n])


def test_a_byte_after_the_message_is_refused():
    for t, data in SAMPLES.items():
        refused(t, data + b"\0", "trailing")


def test_another_types_message_is_refused():
    for t, data in SAMPLES.items():
        for other in TYPES:
            if other != t:
                refused(other, data, "fingerprint")


def test_each_count_that_lies_is_refused_before_decoding():
    for t, data in SAMPLES.items():
        offsets = count_offsets(t, data)
        assert offsets or t in ("status_t", "event_t")
        for off, field in offsets:
            n = struct.unpack_from(">i", data, off)[0]
            for lie in (n + 1, 2**31 - 1, -1, -2**31):
                bad = bytearray(data)
                struct.pack_into(">i", bad, off, lie)
                e = refused(t, bytes(bad))
                if lie in (2**31 - 1, -1, -2**31):
                    assert e.reason == "count", (field, lie, str(e))


def test_huge_count_allocates_nothing():
    # 168 bytes that claim 2^31 - 1 blobs, as lcm_spoof's huge-blobs: refused by arithmetic
    data = bytearray(physarum.blobs_t().encode())
    bs = samples()["blobs_t"]
    bs.blobs, bs.nblobs, bs.particles, bs.strays = [blob(1, 150)], 1, 150, 0
    data = bytearray(bs.encode())
    struct.pack_into(">i", data, 32, 2**31 - 1)
    assert "count larger than the bytes left" in str(refused("blobs_t", bytes(data), "count"))


def test_strings_must_end_in_their_only_nul():
    ev = samples()["event_t"]
    data = ev.encode()
    off = 8 + 16  # the length of event_t.client ("c": 2 bytes, with its NUL)
    assert struct.unpack_from(">i", data, off)[0] == 2
    for patch, why in ((b"\0\0\0\0", "below 1"), (b"\x7f\xff\xff\xff", "longer than")):
        bad = data[:off] + patch + data[off + 4:]
        assert why in str(refused("event_t", bad, "string"))
    no_nul = data[:off + 4] + b"cc" + data[off + 6:]
    refused("event_t", no_nul, "string")
    inner_nul = bytearray(samples()["status_t"].encode())
    i = inner_nul.index(b"lockstep")
    inner_nul[i + 3] = 0
    refused("status_t", bytes(inner_nul), "string")


def invariant(t, change):
    m = samples()[t]
    change(m)
    return refused(t, m.encode(), "invariant")


def test_values_the_daemon_never_sends_are_refused():
    def nan_centroid(bs):
        bs.blobs[0].cx = math.nan

    def off_lattice(bs):
        bs.blobs[1].cy = 5000.0

    def counts_disagree(bs):
        bs.particles += 1

    def zero_id(bs):
        bs.blobs[0].id = 0

    def nine_absorbed(bs):  # the daemon lists 8 at most
        bs.blobs[0].absorbed = list(range(1, 10))
        bs.blobs[0].nabsorbed = 9

    def crop_off_lattice(f):
        f.crop_x0 = -1

    def blobs_257(bs):  # the daemon lists the 256 largest at most
        bs.blobs = [blob(i + 1, 30, 50.0 + i % 100, 40.0) for i in range(257)]
        bs.nblobs, bs.particles, bs.strays = 257, 257 * 30, 0

    for change in (nan_centroid, off_lattice, counts_disagree, zero_id, nine_absorbed,
                   blobs_257):
        invariant("blobs_t", change)

    def too_many_vertices(ss):
        ss.items[1].vx = ss.items[1].vy = [1.0] * 65
        ss.items[1].nverts = 65

    def unknown_shape(ss):
        ss.items[0].shape = "hexagon"

    def infinite_x(ss):
        ss.items[0].x = math.inf

    for change in (too_many_vertices, unknown_shape, infinite_x):
        invariant("stimuli_t", change)

    def size_is_not_width_by_height(f):
        f.width = 2

    def downsample_zero(f):
        f.downsample = 0

    def kind_two(f):
        f.kind = 2

    for change in (size_is_not_width_by_height, downsample_zero, kind_two, crop_off_lattice):
        invariant("flux_frame_t", change)


def test_64_vertices_pass():
    m = samples()["stimuli_t"]
    m.items[1].vx = m.items[1].vy = [1.0] * 64
    m.items[1].nverts = 64
    check.decode("stimuli_t", m.encode())


def test_oversized_datagram_is_refused_by_its_length():
    refused("flux_frame_t", bytes(check.MAX_BYTES + 1), "too_large")


def mutations(data, rng, n):
    """Random corruptions: bytes changed, ints overwritten, cut, inserted, deleted."""
    for _ in range(n):
        d = bytearray(data)
        for _ in range(rng.randint(1, 3)):
            op = rng.randrange(6)
            i = rng.randrange(len(d)) if d else 0
            if op == 0 and d:
                d[i] = rng.randrange(256)
            elif op == 1 and len(d) >= 4:
                i = min(i, len(d) - 4)
                d[i:i + 4] = struct.pack(">i", rng.choice((0, 1, -1, 2**31 - 1, -2**31,
                                                           rng.randrange(-300, 300))))
            elif op == 2:
                del d[i:]
            elif op == 3:
                d[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 9)))
            elif op == 4 and d:
                del d[i:i + rng.randint(1, 9)]
            elif op == 5 and len(d) > 8:
                d[i] = 0
        yield bytes(d)


def verdicts(records):
    """lcm_verdict's verdict (phc_lcm_decode) on each (type, data): True when accepted."""
    stdin = b"".join(t.encode() + b"\n" + struct.pack(">I", len(d)) + d for t, d in records)
    out = subprocess.run([TOOLS["lcm_verdict"]], input=stdin, capture_output=True,
                         check=True).stdout.decode().splitlines()
    assert len(out) == len(records)
    return [line == "ok" for line in out]


def test_the_package_refuses_exactly_what_the_c_clients_refuse():
    rng = random.Random(14)
    records = []
    for t, data in SAMPLES.items():
        records.append((t, data))
        records += [(t, d) for d in mutations(data, rng, 1500)]
    c = verdicts(records)
    accepted = 0
    for (t, d), c_ok in zip(records, c):
        try:
            check.decode(t, d)
            ok = True
        except check.DecodeError:
            ok = False
        assert ok == c_ok, (t, d.hex(), "C accepts" if c_ok else "C refuses")
        accepted += ok
    # both sides of the comparison are exercised
    print("accepted", accepted, "of", len(records))
    assert 100 < accepted < len(records) - 1000, accepted


def test_random_bytes_raise_only_decode_error():
    rng = random.Random(7)
    for t in TYPES:
        fp = SAMPLES[t][:8]
        for _ in range(300):
            data = fp + bytes(rng.randrange(256) for _ in range(rng.randrange(0, 200)))
            try:
                check.decode(t, data)
            except check.DecodeError:
                pass


def test_protocol_fingerprint_table_is_the_generated_classes():
    """msgs/PROTOCOL.md tells decoders without lcm-gen which 8 bytes begin each channel's
    messages: its table must be what the types hash to (status_t's row was left behind
    when fields were added, and a decoder written from it refused every STATUS)."""
    import re
    text = open(os.path.join(SOURCE, "msgs", "PROTOCOL.md"), encoding="utf-8").read()
    rows = dict(re.findall(r"^\| `(\w+_t)` \| `([0-9a-f]{16})` \|$", text, re.M))
    assert set(rows) == {"flux_frame_t", "blobs_t", "stimuli_t", "status_t", "event_t"}, rows
    for name, hexed in rows.items():
        got = getattr(physarum, name)._get_packed_fingerprint().hex()
        assert got == hexed, f"PROTOCOL.md says {name} begins {hexed}; the type gives {got}"
