"""tracks.py - blob tracks without pandas: rows of (step, id, cx, cy, area).

    tracks = physarum.Tracks()
    tracks.add(client.step(100))        # a step or blobs reply
    tele.on("BLOBS", tracks.add)        # or BLOBS messages, as they come
    tracks.of(1)                        # blob 1's rows, in step order
    xs, ys = tracks.xy(1)               # for plotting

A step seen twice (a reply and its BLOBS message) is kept once per blob.
"""
import collections

Row = collections.namedtuple("Row", "step id cx cy area")


def rows(source):
    """The rows of one analysis: a step or blobs reply (dict), a blobs_t, or a telemetry
    Message carrying one."""
    source = getattr(source, "msg", source)
    if isinstance(source, dict):
        step = source.get("blobs_step", source.get("step"))
        return [Row(step, b["id"], b["cx"], b["cy"], b["area"]) for b in source["blobs"]]
    return [Row(source.step, b.id, b.cx, b.cy, b.area) for b in source.blobs]


class Tracks:
    """Rows gathered over a run; max_rows bounds what it holds (the oldest go first)."""

    def __init__(self, max_rows=1_000_000):
        self._rows = collections.deque(maxlen=max_rows)
        self._seen = set()

    def add(self, source):
        """Adds the rows of one analysis (see rows()); returns how many were new."""
        new = 0
        for r in rows(source):
            key = (r.step, r.id)
            if key in self._seen:
                continue
            if len(self._rows) == self._rows.maxlen:
                old = self._rows[0]
                self._seen.discard((old.step, old.id))
            self._rows.append(r)
            self._seen.add(key)
            new += 1
        return new

    @property
    def rows(self):
        """Every row, in step order, then by id."""
        return sorted(self._rows)

    def ids(self):
        return sorted({r.id for r in self._rows})

    def of(self, blob_id):
        return [r for r in self.rows if r.id == blob_id]

    def xy(self, blob_id):
        """Two lists, the centroid's x and y over the steps of blob_id's track."""
        track = self.of(blob_id)
        return [r.cx for r in track], [r.cy for r in track]

    def largest(self):
        """The id whose rows have the largest area in total: the main blob of a run."""
        area = collections.Counter()
        for r in self._rows:
            area[r.id] += r.area
        return area.most_common(1)[0][0] if area else None

    def __len__(self):
        return len(self._rows)
