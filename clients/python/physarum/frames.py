"""frames.py - flux and occupancy frames as numpy arrays, from a `frame` reply or a FLUX
message alike.

    f = physarum.Frame.of(client.frame(downsample=2))
    f.array          # 2-D uint8, shape (height, width), row 0 = y0
    f.flux()         # float64 trail values: pixel * scale / 255 (README "Frames")

numpy (Debian's python3-numpy) is imported only when an array is asked for. What is not
a frame the daemon could send (a field missing or of the wrong type, a side beyond the
largest lattice, data that is not width x height bytes) raises ValueError.
"""
from .check import LATTICE_MAX

# The fields of a `frame` reply (PROTOCOL.md "Queries"), as Frame's arguments.
_REPLY_FIELDS = ("kind", "step", "width", "height", "x0", "y0", "downsample", "scale", "data")


class Frame:
    """One frame: kind ("flux" or "occupancy"), step, width, height, x0, y0 (the crop's
    corner, cells), downsample, scale (the flux shown as 255), auto_scale (None when
    unknown: a reply does not say), data (bytes, row-major)."""

    __slots__ = ("kind", "step", "width", "height", "x0", "y0", "downsample", "scale",
                 "auto_scale", "data")

    def __init__(self, kind, step, width, height, x0, y0, downsample, scale, data,
                 auto_scale=None):
        _check_size(width, height, data)
        self.kind, self.step, self.width, self.height = kind, step, width, height
        self.x0, self.y0, self.downsample, self.scale = x0, y0, downsample, scale
        self.auto_scale, self.data = auto_scale, bytes(data)

    @classmethod
    def of(cls, frame):
        """A Frame from a `frame` reply (a dict) or a decoded FLUX message (a flux_frame_t,
        or a telemetry Message carrying one)."""
        frame = getattr(frame, "msg", frame)
        if isinstance(frame, dict):
            missing = [f for f in _REPLY_FIELDS if f not in frame]
            if missing:
                raise ValueError(f"not a frame reply: no {', '.join(missing)}")
            return cls(*(frame[f] for f in _REPLY_FIELDS))
        return cls("flux" if frame.kind == 0 else "occupancy", frame.step, frame.width,
                   frame.height, frame.crop_x0, frame.crop_y0, frame.downsample, frame.scale,
                   frame.data, bool(frame.auto_scale))

    @property
    def array(self):
        """The pixels as a read-only 2-D numpy uint8 array of shape (height, width)."""
        import numpy as np
        return np.frombuffer(self.data, dtype=np.uint8).reshape(self.height, self.width)

    def flux(self):
        """The trail values a flux frame stands for (float64), pixel * scale / 255."""
        if self.kind != "flux":
            raise ValueError(f"a {self.kind} frame holds no flux values")
        return self.array.astype("float64") * (self.scale / 255.0)

    def cell(self, px, py):
        """The lattice cell at the centre of pixel (px, py)."""
        d = self.downsample
        return self.x0 + px * d + (d - 1) / 2.0, self.y0 + py * d + (d - 1) / 2.0

    def __repr__(self):
        return (f"Frame({self.kind}, step {self.step}, {self.width}x{self.height} at "
                f"({self.x0}, {self.y0}), downsample {self.downsample}, scale {self.scale:g})")


def _is_int(v):
    return isinstance(v, int) and not isinstance(v, bool)


def _check_size(width, height, data):
    """Readers index data by width and height: both must be sides a lattice can have
    (0 to LATTICE_MAX, as check.py's for FLUX) and data exactly their pixels. A width of
    2^40 by a height of 0 "fits" 0 bytes, and -4 x -1 fits 4."""
    if not (_is_int(width) and _is_int(height)):
        raise ValueError(f"a frame's width and height must be integers, not "
                         f"{type(width).__name__} and {type(height).__name__}")
    if not (0 <= width <= LATTICE_MAX and 0 <= height <= LATTICE_MAX):
        raise ValueError(f"a {width} x {height} frame: width and height must be in "
                         f"[0, {LATTICE_MAX}]")
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ValueError(f"a frame's data must be bytes, not {type(data).__name__}")
    if len(data) != width * height:
        raise ValueError(f"a {width} x {height} frame needs {width * height} bytes, "
                         f"has {len(data)}")
