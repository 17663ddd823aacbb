"""commands.py - every command of the protocol (msgs/PROTOCOL.md "Commands"), one row each:
its fields with their types and whether they are required, the order of its positional
arguments, and a line of documentation. Client builds one method from each row
(client.py); tests/test_commands.py compares the rows with the daemon's own table
(server/daemon/cmd.c, printed by build/tests/daemon/cmd_table) and with PROTOCOL.md, so
that a command or a field added to the daemon cannot be missed here.

Types are the daemon's: num, int, str, bool, points ([[x, y], ...]), map, any, list.
The daemon validates every value; this table only names what may be sent.
"""
from collections import namedtuple

Field = namedtuple("Field", "name type required")
Command = namedtuple("Command", "name fields positional doc")


def _f(spec):
    """'x:num!' is a required number field; 'radius:num' an optional one."""
    name, _, t = spec.partition(":")
    return Field(name, t.rstrip("!"), t.endswith("!"))


def _cmd(name, fields, positional=(), doc=""):
    return Command(name, tuple(_f(s) for s in fields.split()), tuple(positional), doc)


SHAPE = "shape:str x:num y:num w:num h:num r:num points:points"
SHAPES = {"point": ("x", "y"), "disc": ("x", "y", "r"), "rect": ("x", "y", "w", "h"),
          "polygon": ("points",)}
SHAPE_FIELDS = ("shape", "x", "y", "w", "h", "r", "points")
# Commands that take a region (PROTOCOL.md "Coordinates and shapes") and the shapes they
# accept: each also gets one method per shape, e.g. irradiate_rect(x, y, w, h, weight=0.4).
REGION_COMMANDS = {"irradiate": ("rect", "disc", "polygon"),
                   "remove_particles": tuple(SHAPES), "add_walls": tuple(SHAPES),
                   "clear_walls": tuple(SHAPES)}

COMMANDS = (
    _cmd("attract", "x:num! y:num! radius:num value:num covered:num capacity:num expires:int",
         ("x", "y"), "Place an attractant (a nutrient source) at (x, y). Reply: stimulus."),
    _cmd("irradiate", SHAPE + " weight:num expires:int", (),
         "Place a light region (shape rect, disc or polygon; weight in (0, 1), lower is "
         "stronger). Reply: stimulus."),
    _cmd("move", "stimulus:int! x:num! y:num!", ("stimulus", "x", "y"),
         "Move a stimulus rigidly so that its reference point is at (x, y). Reply: stimulus."),
    _cmd("change", "stimulus:int! value:num covered:num capacity:num weight:num w:num h:num "
         "r:num radius:num expires:int", ("stimulus",),
         "Change a stimulus in place (at least one field that applies to it). Reply: stimulus."),
    _cmd("remove", "stimulus:int!", ("stimulus",), "Remove a stimulus. Reply: stimulus."),
    _cmd("clear", "owner:str", ("owner",),
         "Remove all stimuli, or only those of owner. Reply: removed."),
    _cmd("list", "", (), "Every active stimulus. Reply: stimuli."),
    _cmd("place", "n:int! where:str " + SHAPE, ("n",),
         "Place n particles on random free cells of where (all, start or shape). "
         "Reply: placed, particles."),
    _cmd("add_blob", "n:int! x:num! y:num!", ("x", "y", "n"),
         "Add n particles in a loose disc around (x, y), as physarum-ctl add-blob X Y N. "
         "Reply: added, particles."),
    _cmd("remove_particles", SHAPE, (), "Remove the particles of a region. "
         "Reply: removed, particles."),
    _cmd("add_walls", SHAPE, (), "Make the cells of a region walls. Reply: removed, particles."),
    _cmd("clear_walls", SHAPE, (), "Make the cells of a region free. "
         "Reply: removed, particles."),
    _cmd("set", "name:str value:any params:map", (),
         "Set parameters: set(pID=0.01, SO=9), or set(name='pID', value=0.01), or "
         "set(params={...}); all or nothing."),
    _cmd("get", "name:str describe:bool", ("name",),
         "One parameter (reply name, value), or without name every one (reply params); "
         "describe=True adds info: each one's type, unit, help and range."),
    _cmd("pause", "", (), "Stop free-running; step advances the model. Reply: mode."),
    _cmd("resume", "", (), "Run free at the set rate. Reply: mode."),
    _cmd("lockstep", "", (), "Lockstep mode: the model advances only by step. Reply: mode."),
    _cmd("rate", "steps_per_s:num!", ("steps_per_s",),
         "The free-running rate in steps a second (0: as fast as possible). Reply: rate."),
    _cmd("barrier_join", "quorum:int", ("quorum",),
         "Join the shared lockstep barrier; the first round waits for quorum members. "
         "Reply: members, quorum, started, timeout_s."),
    _cmd("barrier_leave", "", (), "Leave the barrier. Reply: members."),
    _cmd("barrier_step", "n:int commands:list", ("n",),
         "Ask for n barrier steps, with commands (request maps) applied, by member name, "
         "before the first; the reply comes when every member's steps ran. Reply: as step, "
         "with results."),
    _cmd("step", "n:int", ("n",),
         "Run n steps (paused or lockstep). Reply after them: blobs, strays, blobs_step, "
         "state_hash."),
    _cmd("reset", "seed:int", ("seed",),
         "Rebuild the world from the configuration at step 0. Reply: seed."),
    _cmd("save", "name:str", ("name",),
         "Write a snapshot of the world into the data directory (a name of letters, digits, "
         "'-', '_' and '.'; default the step). Reply: name, snapshot_step, state_hash, bytes."),
    _cmd("load", "name:str! ignore_config_hash:bool", ("name",),
         "Replace the world by a saved snapshot (ignore_config_hash=True for one of "
         "another config). Reply: name, snapshot_step, state_hash, bytes."),
    _cmd("snapshots", "", (), "The snapshots of the data directory. Reply: snapshots, total."),
    _cmd("status", "hash:bool", (),
         "The daemon's status (with hash=True also state_hash)."),
    _cmd("blobs", "", (), "The blobs now. Reply: blobs, strays, blobs_step."),
    _cmd("telemetry", "blobs_every:int blobs_hz:num frame_hz:num frame_every:int "
         "frame_max_bytes:int frame_downsample:int", (),
         "Change what is published on LCM. Reply: the six current values."),
    _cmd("frame", "kind:str x0:int y0:int w:int h:int downsample:int scale:num", (),
         "One frame in the reply (kind flux, occupancy or walls; data: width x height "
         "bytes; Frame.of(reply) for numpy)."),
)

BY_NAME = {c.name: c for c in COMMANDS}
