"""test_commands.py - the package's command table (physarum/commands.py) is the daemon's
(server/daemon/cmd.c, printed by cmd_table) and PROTOCOL.md's: a command or a field added
to any of them and not to the others fails here."""
import inspect
import json
import os
import re
import subprocess

import physarum
from physarum import commands
from conftest import SOURCE, TOOLS


def daemon_table():
    out = subprocess.run([TOOLS["cmd_table"]], capture_output=True, text=True, check=True).stdout
    return {c["name"]: c["fields"] for c in map(json.loads, out.splitlines())}


def documented_commands():
    """The commands PROTOCOL.md documents: its **`name`** entries under "## Commands"."""
    with open(os.path.join(SOURCE, "msgs", "PROTOCOL.md")) as f:
        text = f.read()
    section = text.split("\n## Commands\n", 1)[1].split("\n## ", 1)[0]
    return set(re.findall(r"\*\*`([a-z_]+)`\*\*", section))


def test_every_daemon_command_and_field_is_in_the_package():
    table = daemon_table()
    assert set(table) == set(commands.BY_NAME), (
        "commands only in the daemon: %s; only in the package: %s"
        % (set(table) - set(commands.BY_NAME), set(commands.BY_NAME) - set(table)))
    for name, fields in table.items():
        ours = [(f.name, f.type, f.required) for f in commands.BY_NAME[name].fields]
        theirs = [(f["name"], f["type"], f["required"]) for f in fields]
        assert ours == theirs, f"{name}: package {ours} != daemon {theirs}"


def test_every_command_is_documented():
    assert documented_commands() == set(commands.BY_NAME)


def test_every_command_is_a_method_taking_exactly_its_fields():
    for cmd in commands.COMMANDS:
        method = getattr(physarum.Client, cmd.name)
        params = inspect.signature(method).parameters
        names = {p for p in params if params[p].kind != inspect.Parameter.VAR_KEYWORD}
        assert names == {f.name for f in cmd.fields} | {"self", "timeout"}, cmd.name
        for f in cmd.fields:  # a required field has no default
            assert (params[f.name].default is inspect.Parameter.empty) == f.required, \
                (cmd.name, f.name)
        assert method.__doc__, cmd.name
    # set(pID=0.01): any other keyword is a parameter
    assert any(p.kind == inspect.Parameter.VAR_KEYWORD
               for p in inspect.signature(physarum.Client.set).parameters.values())


def test_shape_methods_take_their_shape_fields_first():
    for name, shapes in commands.REGION_COMMANDS.items():
        for shape in shapes:
            sig = inspect.signature(getattr(physarum.Client, f"{name}_{shape}"))
            positional = [p for p, v in sig.parameters.items()
                          if v.kind == inspect.Parameter.POSITIONAL_OR_KEYWORD]
            assert positional == list(commands.SHAPES[shape]), (name, shape)
            assert not set(sig.parameters) & (set(commands.SHAPE_FIELDS)
                                              - set(commands.SHAPES[shape]))


def test_no_field_collides_with_the_methods_own_keywords():
    for name, fields in daemon_table().items():
        for f in fields:
            assert f["name"] not in ("self", "timeout", "parameters", "cmd", "id"), (name, f)


def test_unknown_keyword_is_refused_before_sending():
    c = physarum.Client("tcp://127.0.0.1:1", timeout=0.1)
    try:
        try:
            c.attract(1, 2, radious=3)
        except TypeError as e:
            assert "radious" in str(e)
        else:
            raise AssertionError("a misspelt field passed")
        try:
            c.move(1, 2)
        except TypeError as e:
            assert "y" in str(e)
        else:
            raise AssertionError("a missing required field passed")
    finally:
        c.close()
