"""frames.py - flux and occupancy frames as numpy arrays, from a `frame` reply or a FLUX
message alike.

    f = physarum.Frame.of(client.frame(downsample=2))
    f.array          # 2-D uint8, shape (height, width), row 0 = y0
    f.flux()         # float64 trail values: pixel * scale / 255 (README "Frames")

numpy (Debian's python3-numpy) is imported only when an array is asked for.
"""


class Frame:
    """One frame: kind ("flux" or "occupancy"), step, width, height, x0, y0 (the crop's
    corner, cells), downsample, scale (the flux shown as 255), auto_scale (None when
    unknown: a reply does not say), data (bytes, row-major)."""

    __slots__ = ("kind", "step", "width", "height", "x0", "y0", "downsample", "scale",
                 "auto_scale", "data")

    def __init__(self, kind, step, width, height, x0, y0, downsample, scale, data,
                 auto_scale=None):
        if width < 0 or height < 0 or len(data) != width * height:
            raise ValueError(f"a {width} x {height} frame needs {width * height} bytes, "
                             f"has {len(data)}")
        self.kind, self.step, self.width, self.height = kind, step, width, height
        self.x0, self.y0, self.downsample, self.scale = x0, y0, downsample, scale
        self.auto_scale, self.data = auto_scale, bytes(data)

    @classmethod
    def of(cls, frame):
        """A Frame from a `frame` reply (a dict) or a decoded FLUX message (a flux_frame_t,
        or a telemetry Message carrying one)."""
        frame = getattr(frame, "msg", frame)
        if isinstance(frame, dict):
            return cls(frame["kind"], frame["step"], frame["width"], frame["height"],
                       frame["x0"], frame["y0"], frame["downsample"], frame["scale"],
                       frame["data"])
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
