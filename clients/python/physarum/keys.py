"""keys.py - CURVE key files, read as physarum-ctl reads them (clients/lib/phc_keys.c).

A key file is one Z85 key (40 characters) on a line of its own, '#' lines being comments
(physarum-keygen's format). A path may name anything: a FIFO, /dev/zero, another user's
file; so it is opened without blocking, must be a regular file of under 4 KiB, and a
secret key must be readable by its owner only and not be a public key (by keygen's mark,
or by the NAME.pub beside a NAME.key).
"""
import os
import stat

import zmq
from zmq.utils import z85

Z85_LEN = 40
KEY_FILE_MAX = 4096
SECRET_MARK = "# physarum CURVE secret key: keep it private"
PUBLIC_MARK = "# physarum CURVE public key"


class KeyFileError(ValueError):
    """A key or key file that cannot be used; the message names the file and why."""


def parse_key(text):
    """The Z85 key in text (blanks around it allowed), as bytes; None when it is not one."""
    if isinstance(text, bytes):
        try:
            text = text.decode("ascii")
        except UnicodeDecodeError:
            return None
    k = text.strip(" \t\r\n")
    if len(k) != Z85_LEN or any(c in k for c in " \t\r\n"):
        return None
    try:
        z85.decode(k.encode("ascii"))  # checks the alphabet: a typo fails here
    except (KeyError, ValueError, UnicodeEncodeError):
        return None
    return k.encode("ascii")


def _slurp(path):
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
    except OSError as e:
        raise KeyFileError(f'cannot open key file "{path}": {e.strerror}') from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise KeyFileError(f'key file "{path}" is not a regular file')
        if st.st_size >= KEY_FILE_MAX:
            raise KeyFileError(f'key file "{path}" is {st.st_size} bytes, more than a key '
                               "file holds")
        data = os.read(fd, KEY_FILE_MAX - 1)
    except OSError as e:
        raise KeyFileError(f'cannot read key file "{path}": {e.strerror}') from None
    finally:
        os.close(fd)
    return data.decode("latin-1"), st.st_mode


def _only_key(path, text):
    """The one key of a file's text, and whether keygen's public mark precedes it."""
    keys, marked_public = [], False
    for lineno, line in enumerate(text.split("\n"), 1):
        p = line.lstrip(" \t\r")
        if p.startswith(PUBLIC_MARK):
            marked_public = True
        if not p or p.startswith("#"):
            continue
        k = parse_key(p)
        if k is None:
            raise KeyFileError(f"{path}: line {lineno}: not a Z85 CURVE key (40 characters)")
        keys.append(k)
    if len(keys) != 1:
        raise KeyFileError(f"{path}: must hold exactly one key, holds {len(keys)}")
    return keys[0], marked_public


def read_key_file(path, secret=False):
    """The key of a key file, as Z85 bytes. secret: the file must be private to its owner,
    not marked public, and not the public key of the NAME.pub beside it."""
    text, mode = _slurp(path)
    key, marked_public = _only_key(path, text)
    if not secret:
        return key
    if marked_public:
        raise KeyFileError(f'"{path}" holds a public key (its comment says so); key= takes '
                           "the secret .key file of physarum-keygen")
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise KeyFileError(f'"{path}" has mode {mode & 0o7777:04o}: the secret key is readable '
                           "or writable by group/others, so anyone who reads it can act as "
                           "this client; chmod 600 it")
    _not_its_pair(path, key)
    return key


def _not_its_pair(path, secret):
    if not path.endswith(".key"):
        return
    pub_path = path[:-4] + ".pub"
    try:
        pub = read_key_file(pub_path)
    except KeyFileError:
        return  # no pair beside it to judge by
    if pub == secret:
        raise KeyFileError(f'"{path}" holds a public key (the one in {pub_path})')
    if zmq.curve_public(secret) != pub:
        raise KeyFileError(f'"{path}" is not the secret key of {pub_path} beside it')


def key_arg(arg):
    """A public key given as the key itself or as its file (physarum-ctl --server-key)."""
    k = parse_key(arg)
    return k if k is not None else read_key_file(os.fspath(arg))


def curve_keys(server_key, key):
    """(server public, client public, client secret) as Z85 bytes, for a CURVE client."""
    if not key:
        raise KeyFileError("CURVE needs both server_key and key (this client's secret key "
                           "file, from physarum-keygen)")
    server = key_arg(server_key)
    secret = read_key_file(os.fspath(key), secret=True)
    try:
        public = zmq.curve_public(secret)
    except zmq.ZMQError:
        raise KeyFileError(f"{key}: not a CURVE secret key") from None
    return server, public, secret
