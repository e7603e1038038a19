"""Open a file only when it is a regular file, never through a symbolic link.

A path a program writes (or reads) may be a symbolic link someone planted, so a
write through it overwrites whatever it points at; a FIFO, whose open waits for a
peer that never comes; a device (``/dev/zero`` reads forever). :func:`open_regular`
opens the path itself (``O_NOFOLLOW``: a link is refused, dangling or not), without
waiting (``O_NONBLOCK``, taken back off once the file is known to be regular), and
checks what it opened (``fstat``) before a byte is read, written or truncated. Both
the host (pulled logs and their manifests) and the target (its log directory) use it.
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import io
import os
import stat
from pathlib import Path
from typing import BinaryIO, TextIO

from .errors import AuvrigError

#: open(2) flags of each mode; truncation happens after the check, never by O_TRUNC
_FLAGS = {"rb": os.O_RDONLY, "wb": os.O_WRONLY | os.O_CREAT,
          "ab": os.O_WRONLY | os.O_CREAT | os.O_APPEND,
          "a+b": os.O_RDWR | os.O_CREAT | os.O_APPEND}
_VERB = {"rb": "read"}


class NotRegularFile(AuvrigError):
    """A path is a symbolic link, a folder, a FIFO, a device or a socket (one line)."""


def kind_of(mode: int) -> str:
    """What a file of ``st_mode`` is, in words ("a folder", "a FIFO", ...)."""
    for test, words in ((stat.S_ISLNK, "a symbolic link"), (stat.S_ISDIR, "a folder"),
                        (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
                        (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device")):
        if test(mode):
            return words
    return "a regular file" if stat.S_ISREG(mode) else "not a regular file"


def refusal(path: str | Path, mode: int, verb: str = "write") -> NotRegularFile:
    """The one-line refusal for ``path`` whose ``st_mode`` is ``mode`` (not a regular file)."""
    if stat.S_ISLNK(mode):
        return NotRegularFile(f"{path} is a symbolic link; refusing to {verb} through it")
    return NotRegularFile(f"{path} is {kind_of(mode)}, not a regular file; refusing to "
                          f"{verb} it")


def check_regular_or_absent(path: str | Path, verb: str = "write") -> bool:
    """Before a long job writes ``path``: refuse it now if it is there and not a regular
    file (a link included); whether it is there. :func:`open_regular` checks again."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return False
    except OSError as exc:
        raise NotRegularFile(f"cannot {verb} {path}: {exc.strerror}") from None
    if not stat.S_ISREG(mode):
        raise refusal(path, mode, verb)
    return True


def open_regular(path: str | Path, mode: str = "rb", perms: int = 0o644,
                 truncate: bool | None = None) -> BinaryIO:
    """``path`` opened in ``mode`` (``rb``, ``wb``, ``ab`` or ``a+b``; the write modes
    create it) if it is a regular file, never following a link at its last component.

    ``wb`` truncates (``truncate`` says otherwise) only once the file is known to be
    regular. Raises :class:`NotRegularFile` (a link, folder, FIFO, device: nothing was
    read or changed) or :class:`AuvrigError` (the OS refused: its reason), one line each.
    """
    verb = _VERB.get(mode, "write")
    flags = _FLAGS[mode] | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC
    try:
        fd = os.open(path, flags, perms)
    except OSError as exc:
        # ELOOP: a link; EISDIR: a folder; ENXIO: a FIFO with no reader (O_NONBLOCK)
        if exc.errno in (errno.ELOOP, errno.EISDIR, errno.ENXIO, errno.EWOULDBLOCK):
            try:
                raise refusal(path, os.lstat(path).st_mode, verb) from None
            except OSError:
                pass
        raise AuvrigError(f"cannot {verb} {path}: {exc.strerror}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise refusal(path, st.st_mode, verb)
        fcntl.fcntl(fd, fcntl.F_SETFL, fcntl.fcntl(fd, fcntl.F_GETFL) & ~os.O_NONBLOCK)
        if truncate if truncate is not None else mode == "wb":
            os.ftruncate(fd, 0)
        return os.fdopen(fd, mode)
    except BaseException:
        os.close(fd)
        raise


def read_regular(path: str | Path, max_bytes: int) -> bytes:
    """The bytes of regular file ``path`` (never through a link); a file larger than
    ``max_bytes`` is refused (AuvrigError) rather than read."""
    with open_regular(path, "rb") as fh:
        data = fh.read(max_bytes + 1)  # not st_size: the file may grow meanwhile
    if len(data) > max_bytes:
        raise AuvrigError(f"{path} is larger than {max_bytes} bytes")
    return data


def sha256_of(fh: BinaryIO) -> str:
    """The SHA-256 of an open file's whole content (from offset 0, read in 1 MiB blocks
    with pread: the file's own position is left as it was)."""
    h = hashlib.sha256()
    fd, offset = fh.fileno(), 0
    while block := os.pread(fd, 1 << 20, offset):
        h.update(block)
        offset += len(block)
    return h.hexdigest()


def make_folder(path: str | Path, verb: str) -> Path:
    """``path`` made a folder if it is not one (with the folders above it); AuvrigError,
    one line beginning "cannot ``verb``", when a file or a device is in the way or the
    OS refuses."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a file where the folder (or one above it) should be
        try:
            why = f"it is {kind_of(os.stat(path).st_mode)}, not a folder"
        except OSError:
            why = exc.strerror
        raise AuvrigError(f"cannot {verb} {path}: {why}") from None
    return path


def open_text_regular(path: str | Path, newline: str | None = None) -> TextIO:
    """``path`` opened to write text (UTF-8), as :func:`open_regular` opens it ``wb``."""
    return io.TextIOWrapper(open_regular(path, "wb"), encoding="utf-8", newline=newline)


def write_regular(path: str | Path, data: bytes) -> None:
    """Replace the content of ``path`` (created if absent) with ``data``, refusing a link
    or anything but a regular file."""
    with open_regular(path, "wb") as fh:
        fh.write(data)
