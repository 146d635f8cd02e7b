"""Input files from outside: what a path is before it is opened, and reading it with a bound.

A drive cycle or a preset path may name a directory, a FIFO (opening one blocks until a writer
appears), a socket or a device; :func:`read_input_bytes` says which, without opening it, and
refuses a file above its size bound before reading it.  Errors come back as ``exc_type`` (the
caller's CycleError / PresetError) with the path first, one line.
"""

from __future__ import annotations

import os
from pathlib import Path
import stat
from typing import Type

__all__ = ['kind_of', 'read_input_bytes']

_KINDS = (
    (stat.S_ISDIR, 'a directory'),
    (stat.S_ISFIFO, 'a FIFO (named pipe)'),
    (stat.S_ISSOCK, 'a socket'),
    (stat.S_ISCHR, 'a character device'),
    (stat.S_ISBLK, 'a block device'),
)


def kind_of(mode: int) -> str:
    """What a non-regular file is (from ``os.stat().st_mode``), in words."""
    for test, name in _KINDS:
        if test(mode):
            return name
    return 'not a regular file'


def read_input_bytes(path: Path, what: str, max_bytes: int, exc_type: Type[Exception]) -> bytes:
    """The bytes of the regular file ``path`` (``what``: 'drive cycle file', 'vehicle preset
    file'), or ``exc_type`` naming the path: not found, not a regular file (a directory, a FIFO:
    never opened), larger than ``max_bytes``, unreadable."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise exc_type(f'{path}: {what} not found') from None
    except OSError as exc:
        raise exc_type(f'{path}: cannot read: {exc.strerror or exc}') from None
    if not stat.S_ISREG(st.st_mode):
        raise exc_type(f'{path}: is {kind_of(st.st_mode)}, not a {what}') from None
    if st.st_size > max_bytes:
        raise exc_type(
            f'{path}: {st.st_size:,} bytes, more than the {max_bytes:,} bytes a {what} may have'
        )
    try:
        # O_NONBLOCK: should the path have been swapped for a FIFO since the stat, open does not
        # wait for a writer (and the read below finds nothing)
        fd = os.open(path, os.O_RDONLY | getattr(os, 'O_NONBLOCK', 0))
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise exc_type(f'{path}: is {kind_of(os.fstat(fd).st_mode)}, not a {what}')
            with os.fdopen(fd, 'rb', closefd=False) as fh:
                # at most the size seen (+1 to notice growth); read(n) allocates n bytes first
                data = fh.read(min(max_bytes, st.st_size) + 1)
        finally:
            os.close(fd)
    except OSError as exc:
        raise exc_type(f'{path}: cannot read: {exc.strerror or exc}') from None
    if len(data) > max_bytes:
        raise exc_type(f'{path}: more than the {max_bytes:,} bytes a {what} may have')
    if len(data) > st.st_size:
        raise exc_type(f'{path}: grew while it was read')
    return data
