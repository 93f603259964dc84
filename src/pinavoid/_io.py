"""Every file pinavoid writes goes through here: safe names, one writer, all-or-nothing output.

* :func:`safe_name` is the only way a name from an input (scenario, variant) becomes part
  of a file name: it accepts ``[A-Za-z0-9._+-]`` (not starting with ``.`` or ``-``, at
  most :data:`MAX_NAME` characters) and refuses anything else with a clear error.
* :func:`path_under` joins safe names under an output folder and proves the result stays
  inside it (after resolving every symlink).
* :func:`write_file` is the one writer: a temporary file in the target folder, written,
  flushed and ``fsync``-ed, given the permissions the umask asks for (``0o666 & ~umask``),
  then renamed over the target, and the folder ``fsync``-ed. It refuses to replace
  anything that is not a regular file (a device, a FIFO, a socket, a folder, a symlink),
  and with ``root`` it refuses a target whose folder resolves outside ``root``.
* :class:`OutputSet` stages the files of a multi-file run in a hidden folder inside the
  output folder and moves them into place only when every one is complete
  (:meth:`OutputSet.commit`); on any failure, including Ctrl-C, SIGTERM and a full disk,
  :meth:`OutputSet.abort` removes what was staged and the output folder if it created it.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
import signal
import stat
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import BinaryIO

from .errors import InvalidInput, OutputError, ResourceLimitError

__all__ = [
    "MAX_NAME",
    "MAX_XML_DEPTH",
    "OutputSet",
    "check_target",
    "parse_xml",
    "path_under",
    "read_input",
    "safe_name",
    "write_bytes",
    "write_file",
    "write_text",
]

#: Longest name accepted by :func:`safe_name` (file systems allow 255 bytes per component;
#: the rest is left for suffixes such as ``_joint_velocity.png``).
MAX_NAME = 120

_SAFE = re.compile(r"[A-Za-z0-9_+][A-Za-z0-9._+-]*")
_STAGE_PREFIX = ".pinavoid-staging-"
_umask_lock = threading.Lock()


def safe_name(name: object, what: str = "name") -> str:
    """Check that ``name`` can be used as (part of) a file name, unchanged.

    Accepted: 1 to :data:`MAX_NAME` characters from ``A-Z a-z 0-9 . _ + -``, not starting
    with ``.`` or ``-`` (no hidden files, no option look-alikes, no ``..``), so the name can
    contain no path separator, NUL byte or other control character.

    Args:
        name: the name (a scenario or variant name, ...).
        what: what it names, for the message, e.g. ``"scenario name"``.

    Returns:
        ``name`` itself.

    Raises:
        InvalidInput: the name is not a string or is not in that set.
    """
    if not isinstance(name, str):
        raise InvalidInput(what, f"expected a string, got {type(name).__name__}")
    if not name or len(name) > MAX_NAME or not _SAFE.fullmatch(name):
        shown = name if len(name) <= 60 else name[:57] + "..."
        raise InvalidInput(
            what,
            f"{shown!r} cannot be used in a file name: use 1-{MAX_NAME} characters from "
            "A-Z a-z 0-9 . _ + - (not starting with '.' or '-')",
        )
    return name


def _inside(path: Path, root: Path) -> bool:
    try:
        path.relative_to(root)
    except ValueError:
        return False
    return True


def path_under(root: str | os.PathLike, *names: str, what: str = "file name") -> Path:
    """``root / n1 / n2 ...`` for safe names, proved to stay inside ``root``.

    Every name must pass :func:`safe_name`; the joined path, with every existing symlink
    resolved, must lie inside ``root`` resolved the same way.

    Raises:
        InvalidInput: a name is not safe.
        OutputError: the path leaves ``root`` (a symlink inside it points out).
    """
    root_path = Path(root)
    for n in names:
        safe_name(n, what)
    path = root_path.joinpath(*names)
    real_root = Path(os.path.realpath(root_path))
    real = Path(os.path.realpath(path))
    if not _inside(real, real_root):
        raise OutputError(str(path), f"resolves to {real}, outside the output folder {root_path}")
    return path


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISLNK, "a symbolic link"),
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def check_target(path: str | os.PathLike, root: str | os.PathLike | None = None) -> Path:
    """Check, without writing, that :func:`write_file` may write ``path``.

    Used before long work (``bench --json``, ``play --html``, a scenario run) so that a bad
    output path fails first, not after the results were computed.

    Checks: the target is absent or a regular file (never a symlink, device, FIFO,
    socket or folder); the nearest existing ancestor folder is a writable folder; with
    ``root``, that folder resolves inside ``root``.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        OutputError: one of those does not hold.
    """
    path = Path(path)
    if not path.name or path.name in (".", ".."):
        raise OutputError(str(path), "not a file name")
    if "\x00" in str(path):
        raise OutputError(repr(str(path)), "contains a NUL byte")
    try:
        st = os.lstat(path)
    except (FileNotFoundError, NotADirectoryError):  # the folder check below says which
        st = None
    except OSError as exc:
        raise OutputError(str(path), exc.strerror or str(exc)) from exc
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise OutputError(str(path), f"is {_kind(st.st_mode)}; refusing to replace it")
    parent = path.parent
    while True:
        try:
            pst = os.stat(parent)
        except (FileNotFoundError, NotADirectoryError):
            if parent == parent.parent:
                raise OutputError(str(path), "no existing folder above it") from None
            parent = parent.parent
            continue
        except OSError as exc:
            raise OutputError(str(path), exc.strerror or str(exc)) from exc
        break
    if not stat.S_ISDIR(pst.st_mode):
        raise OutputError(str(path), f"{parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(str(path), f"folder {parent} is not writable")
    if root is not None:
        real_root = Path(os.path.realpath(root))
        if not _inside(Path(os.path.realpath(parent)), real_root):
            raise OutputError(str(path), f"its folder resolves outside {root}")
    return path


def _umask() -> int:
    with _umask_lock:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _os_error(path: Path, exc: OSError) -> OutputError:
    reason = exc.strerror or str(exc)
    if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
        reason += " (the file system is full or the file too large)"
    return OutputError(str(path), reason)


def _mkdirs(folder: Path, root: Path | None, created: list[Path] | None = None) -> None:
    """Create ``folder`` and missing parents, never through a symlink out of ``root``."""
    missing = []
    p = folder
    while not os.path.lexists(p):
        missing.append(p)
        if p == p.parent:
            break
        p = p.parent
    if root is not None:
        real_root = Path(os.path.realpath(root))
        if not _inside(Path(os.path.realpath(p)), real_root):
            raise OutputError(str(folder), f"resolves outside the output folder {root}")
    for d in reversed(missing):
        try:
            os.mkdir(d)
        except FileExistsError:
            pass
        except OSError as exc:
            raise _os_error(d, exc) from exc
        if created is not None:
            created.append(d)
    if not os.path.isdir(folder):
        raise OutputError(str(folder), "is not a folder")


def write_file(
    path: str | os.PathLike,
    write: Callable[[BinaryIO], object],
    root: str | os.PathLike | None = None,
) -> Path:
    """Write a file atomically with ``write(fh)``: the complete file or none.

    Args:
        path: the target.
        write: called with a binary file object open on the temporary file.
        root: when given, the target's folder must resolve inside this folder.

    Returns:
        ``path``.

    Raises:
        OutputError: the target is not a regular file (or is a symlink), its folder
            leaves ``root``, or the OS refused (full disk, permissions, ...); no
            temporary file is left behind.
    """
    path = Path(path)
    _mkdirs(path.parent, Path(root) if root is not None else None)
    check_target(path, root)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name[:60]}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise _os_error(path, exc) from exc
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        check_target(path, root)  # again, just before the rename: nothing special appeared
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise _os_error(path, exc) from exc
        raise
    _fsync_dir(path.parent)
    return path


def write_bytes(
    path: str | os.PathLike, data: bytes, root: str | os.PathLike | None = None
) -> Path:
    """:func:`write_file` of ``data``."""
    return write_file(path, lambda fh: fh.write(data), root)


def write_text(path: str | os.PathLike, text: str, root: str | os.PathLike | None = None) -> Path:
    """:func:`write_file` of ``text`` in UTF-8."""
    return write_bytes(path, text.encode("utf-8"), root)


class _SignalsBlocked:
    """Block SIGINT/SIGTERM while moving or removing files, so cleanup is not cut short."""

    def __enter__(self):
        self._old = None
        if (
            hasattr(signal, "pthread_sigmask")
            and threading.current_thread() is threading.main_thread()
        ):
            self._old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        return self

    def __exit__(self, *exc):
        if self._old is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, self._old)
        return False


class OutputSet:
    """The files of one command, written all together or not at all.

    Usage::

        outs = OutputSet(out_dir)
        outs.reserve(names)            # every name, checked before anything runs
        with outs:                     # creates out_dir and a hidden staging folder
            write_bytes(outs.stage("a.npz"), data, root=outs.stage_dir)
            ...
        # leaving the block normally commits; an exception (any) aborts

    A name is reserved once (case-insensitively: two names that differ only in case
    would overwrite each other on macOS or Windows); a second reservation is an error.

    Args:
        out_dir: the output folder; created when missing (and removed again on abort).
    """

    def __init__(self, out_dir: str | os.PathLike):
        self.out = Path(out_dir)
        self._names: dict[str, str] = {}
        self._created: list[Path] = []
        self.stage_dir: Path | None = None
        self.committed: list[Path] = []
        self._check_out()

    def _check_out(self) -> None:
        out = self.out
        if "\x00" in str(out):
            raise OutputError(repr(str(out)), "contains a NUL byte")
        if os.path.lexists(out):
            if not out.is_dir():
                raise OutputError(str(out), "exists and is not a folder")
            if not os.access(out, os.W_OK | os.X_OK):
                raise OutputError(str(out), "folder is not writable")
        else:
            check_target(out / "x")  # the nearest existing ancestor must be a writable folder

    def reserve(self, names: Iterable[str], what: str = "output file") -> None:
        """Reserve output file names (each passes :func:`safe_name`); duplicates are errors.

        Also checks that what is at each target in the output folder may be replaced.

        Raises:
            InvalidInput: a name is unsafe or reserved twice.
            OutputError: a target exists and is not a regular file.
        """
        for name in names:
            safe_name(name, what)
            key = name.casefold()
            if key in self._names:
                raise InvalidInput(
                    what,
                    f"{name!r} would be written twice (also produced as {self._names[key]!r}); "
                    "scenario and variant names must give distinct file names",
                )
            self._names[key] = name
            if os.path.lexists(self.out):
                check_target(self.out / name, self.out)  # no symlink, device, FIFO, folder
                path_under(self.out, name)

    @property
    def names(self) -> list[str]:
        """The reserved names, in order."""
        return list(self._names.values())

    def stage(self, name: str) -> Path:
        """Path in the staging folder to write the reserved ``name`` to."""
        if name.casefold() not in self._names or self._names[name.casefold()] != name:
            raise OutputError(name, "was not reserved before the run (programming error)")
        if self.stage_dir is None:
            raise OutputError(name, "the output set is not open")
        return path_under(self.stage_dir, name)

    def __enter__(self) -> OutputSet:
        _mkdirs(self.out, None, self._created)
        try:
            self.stage_dir = Path(tempfile.mkdtemp(prefix=_STAGE_PREFIX, dir=self.out))
        except OSError as exc:
            self._remove_created()
            raise _os_error(self.out, exc) from exc
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            try:
                self.commit()
            except BaseException:
                # a signal held back during the renames arrives once they are done: the
                # files are then all in place, and stay
                if self.stage_dir is not None:
                    self.abort()
                raise
        else:
            self.abort()
        return False

    def commit(self) -> list[Path]:
        """Move every staged file into the output folder (each by an atomic rename).

        Files it replaces are kept (hard links in the staging folder) until every rename
        succeeded, and put back if one fails, so the folder ends with all the new files
        or with what it held before.

        Raises:
            OutputError: a reserved file was not written, or a target became special.
        """
        if self.stage_dir is None:
            raise OutputError(str(self.out), "the output set is not open")
        stage = self.stage_dir
        with _SignalsBlocked():
            missing = [n for n in self.names if not (stage / n).is_file()]
            if missing:
                raise OutputError(str(self.out), f"files were not produced: {missing}")
            backup = stage / ".replaced"
            backup.mkdir()
            for n in self.names:
                target = check_target(self.out / n, self.out)
                path_under(self.out, n)
                if os.path.lexists(target):
                    try:
                        os.link(target, backup / n)
                    except OSError as exc:
                        raise _os_error(target, exc) from exc
            try:
                for n in self.names:
                    target = self.out / n
                    try:
                        os.replace(stage / n, target)
                    except OSError as exc:
                        raise _os_error(target, exc) from exc
                    self.committed.append(target)
            except BaseException:
                for target in self.committed:
                    old = backup / target.name
                    try:
                        os.replace(old, target) if old.exists() else os.unlink(target)
                    except OSError:
                        pass
                self.committed = []
                raise
            shutil.rmtree(stage, ignore_errors=True)
            self.stage_dir = None
            _fsync_dir(self.out)
        return list(self.committed)

    def _remove_created(self) -> None:
        for d in reversed(self._created):
            try:
                os.rmdir(d)  # only when empty
            except OSError:
                break
        self._created = []

    def abort(self) -> None:
        """Remove everything staged, and the output folder (and parents) when it created them."""
        with _SignalsBlocked():
            if self.stage_dir is not None:
                shutil.rmtree(self.stage_dir, ignore_errors=True)
                self.stage_dir = None
            self._remove_created()


# ---------------------------------------------------------------------------- inputs

#: Deepest XML nesting accepted in a URDF or SRDF (real files nest fewer than 10 levels;
#: Boost's SRDF parser in Pinocchio crashes the process on ~100 000 levels).
MAX_XML_DEPTH = 64


def read_input(path: str | os.PathLike, what: str = "file") -> bytes:
    """Read an input file, refusing special files and files over ``max_file_bytes``.

    Opened with ``O_NONBLOCK`` so that a FIFO fails instead of waiting for a writer.

    Raises:
        OSError: cannot be opened or read (the caller turns it into its error class);
            ``EINVAL`` for a special file.
        ResourceLimitError: larger than :attr:`pinavoid.bounds.Limits.max_file_bytes`.
    """
    from . import bounds

    limit = bounds.current().max_file_bytes
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    with open(fd, "rb") as fh:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise OSError(errno.EINVAL, f"is {_kind(st.st_mode)}, not a regular file")
        if st.st_size > limit:
            raise ResourceLimitError(f"{what} {path}", st.st_size, limit, "max_file_bytes", "bytes")
        data = fh.read(limit + 1)
    if len(data) > limit:
        raise ResourceLimitError(f"{what} {path}", len(data), limit, "max_file_bytes", "bytes")
    return data


def parse_xml(data: bytes, max_depth: int = MAX_XML_DEPTH):
    """Parse XML with the standard library's expat, refusing nesting deeper than ``max_depth``.

    expat expands no external entity and stops entity-expansion bombs; the depth check
    protects the recursive C++ parsers the file is handed to next.

    Returns:
        The root :class:`xml.etree.ElementTree.Element`.

    Raises:
        xml.etree.ElementTree.ParseError: malformed, or nested deeper than ``max_depth``
            (``position`` gives the line and column).
    """
    import xml.etree.ElementTree as ET

    parser = ET.XMLPullParser(events=("start", "end"))
    depth = 0
    root = None
    step = 1 << 16
    for i in range(0, max(len(data), 1), step):
        parser.feed(data[i : i + step])
        for event, elem in parser.read_events():
            if event == "start":
                depth += 1
                if root is None:
                    root = elem
                if depth > max_depth:
                    err = ET.ParseError(f"elements nested deeper than {max_depth} levels")
                    err.position = (-1, -1)
                    raise err
            else:
                depth -= 1
    parser.close()
    for _ in parser.read_events():
        pass
    if root is None:  # pragma: no cover - close() raised already
        raise ET.ParseError("no element found")
    return root


class StatusLine:
    r"""A status line on ``stream``: redrawn in place (``\r``) on a terminal, plain lines in a log.

    The base of :class:`Progress` and of the sweep's progress: where to write, whether it is
    a terminal (``tty=None``: ``stream.isatty()``), the bar width, and :meth:`close`.
    """

    def __init__(self, stream=None, tty: bool | None = None, width: int = 30):
        self.stream = sys.stderr if stream is None else stream
        if tty is None:
            isatty = getattr(self.stream, "isatty", None)
            tty = bool(isatty()) if callable(isatty) else False
        self.tty = tty
        self.width = width
        self._t0 = time.perf_counter()
        self._drawn = False

    def close(self) -> None:
        """End the bar's line (terminal only)."""
        if self.tty and self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False
