"""The one reader of the package's input files (vehicle, scenario, path, uncertainty TOML).

Every loader reads through :func:`read_input`, so that what is not a small
regular file is refused before a byte is read, in one line naming the file:
a FIFO would block the open or the read forever, ``/dev/zero`` would be read
until the memory runs out, a directory or a device is not an input file. The
cap :data:`MAX_INPUT_BYTES` is far above any real input (the package's largest
file is a few kB) and far below what strains the TOML parser.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

__all__ = ["MAX_INPUT_BYTES", "read_input", "show"]

#: Largest input file read [bytes]: 1 MiB (a path of the largest allowed size is ~100 kB).
MAX_INPUT_BYTES = 1 << 20

#: Longest text of a value or path quoted in a message [characters].
SHOW_CHARS = 200


def show(value, n: int = SHOW_CHARS) -> str:
    """``repr(value)`` cut to about ``n`` characters: a path or value quoted in a message, on one line
    (repr escapes newlines and control characters)."""
    s = repr(str(value)) if isinstance(value, Path) else repr(value)
    return s if len(s) <= n else s[: n - 15] + f"...' ({len(s)} chars)"


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def read_input(path, what: str, max_bytes: int = MAX_INPUT_BYTES) -> bytes:
    """The bytes of the input file ``path``; ValueError in one line naming ``what`` and the file.

    The file is opened non-blocking (a FIFO with no writer does not hang the open), checked on
    the open descriptor (no race between the check and the read) to be a regular file of at most
    ``max_bytes``, then read.
    """
    name = show(os.fspath(path) if isinstance(path, (str, Path)) else path)
    try:
        fd = os.open(os.fspath(path), os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except (OSError, ValueError, TypeError) as exc:  # ValueError: an embedded NUL byte
        why = (exc.strerror or str(exc)) if isinstance(exc, OSError) else "not a valid file name"
        if isinstance(exc, OSError) and exc.errno == errno.ENAMETOOLONG:
            why = "file name too long"
        raise ValueError(f"{what} {name}: cannot read it ({why})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"{what} {name}: is {_kind(st.st_mode)}, not a regular file")
        if st.st_size > max_bytes:
            raise ValueError(f"{what} {name}: {st.st_size} bytes, more than the {max_bytes} bytes an input "
                             "file may have")
        chunks, total = [], 0
        while True:
            try:
                b = os.read(fd, 65536)
            except OSError as exc:
                raise ValueError(f"{what} {name}: cannot read it ({exc.strerror or exc})") from None
            if not b:
                break
            total += len(b)
            if total > max_bytes:  # grew while read
                raise ValueError(f"{what} {name}: more than the {max_bytes} bytes an input file may have")
            chunks.append(b)
        return b"".join(chunks)
    finally:
        os.close(fd)
