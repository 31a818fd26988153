"""The one file writer of flexmpc: atomic, no symlink followed, modes set by what the file holds.

Every file flexmpc writes (models, JSON, traces and run logs, figures, reports, C source,
certificates and private keys) goes through :class:`AtomicFile`:

1. a fresh temporary file is created in the target's own directory with ``O_CREAT | O_EXCL |
   O_NOFOLLOW`` (a planted file or symlink of that name makes the call fail, it is never
   written through), mode 0600 while it is written;
2. the content is written (through the open descriptor, or by a library given the temporary
   path), then ``fsync``-ed;
3. its mode is set: 0600 for a secret (a private key), otherwise 0666 less the umask and never
   writable by others (``o-w``), so a report can be shared but not altered by strangers;
4. it is renamed onto the target (``os.replace``: a symlink at the target is replaced, not
   followed) and the directory is ``fsync``-ed.  On any failure the temporary file is removed and
   the target is left as it was.  An ``exclusive`` file (one the user named that must be new,
   e.g. ``simulate --figure``) is instead hard-linked onto the target, which fails if anything
   lies there: a file that appeared after the checks is never replaced.

Directories flexmpc creates get 0700 when they hold secrets and 0777 less the umask, never
world-writable, otherwise (:func:`ensure_dir`).  :func:`prepare_output_dir` guards a directory
given as an output: one flexmpc did not make (it carries no :data:`MARKER`) and that is not
empty is not written into without ``force``.  A stream written while a run goes on (the run log's
parts) is created by :func:`open_exclusive` with the same flags and modes, and renamed nowhere.

It is also the one reader of input files: :func:`read_bounded` opens a path without blocking
(a FIFO never hangs the command), refuses anything but a regular file and reads at most the cap
of its kind (:data:`MAX_JSON_BYTES`, :data:`MAX_TOML_BYTES`, ...), and :func:`load_npz` reads an
``.npz`` archive from those bytes without pickle, checking each member's inflated size and each
``.npy`` header's shape against the cap before anything of that size is allocated.  Every path
passes :func:`check_path` first (length and name limits of the file system, no NUL).  Every
refusal is an :class:`~flexmpc.errors.InputError` naming the option or parameter, the path and
what is allowed.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import secrets as _secrets
import stat
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from flexmpc.errors import InputError

__all__ = [
    "MARKER",
    "MAX_DATASET_BYTES",
    "MAX_JSON_BYTES",
    "MAX_NPZ_BYTES",
    "MAX_NPZ_MEMBER_BYTES",
    "MAX_PROFILE_BYTES",
    "MAX_RESULTS_BYTES",
    "MAX_TOML_BYTES",
    "MAX_WEB_PROFILE_BYTES",
    "AtomicFile",
    "atomic_open",
    "atomic_path",
    "check_distinct",
    "check_path",
    "check_writable",
    "ensure_dir",
    "file_mode",
    "load_npz",
    "open_exclusive",
    "prepare_output_dir",
    "read_bounded",
    "read_text_bounded",
    "write_bytes",
    "write_json",
    "write_text",
]

#: Written into every output directory flexmpc creates; such a directory may be written again.
MARKER = ".flexmpc-output"

_SECRET_FILE_MODE = 0o600
_SECRET_DIR_MODE = 0o700

# Caps of the input files (module constants: a test lowers them instead of writing gigabytes).
#: Largest JSON input (tare, PID gains, results), bytes: a tare file is a few hundred bytes.
MAX_JSON_BYTES = 1 << 20
#: Largest results file (``reproduce --from-results``), bytes: a full reproduction's is 2 MB.
MAX_RESULTS_BYTES = 64 << 20
#: Largest TOML input (plant parameters, controller settings), bytes.
MAX_TOML_BYTES = 1 << 20
#: Largest model file (``.npz``), bytes; a paper-sized model is a few kB.
MAX_NPZ_BYTES = 64 << 20
#: Largest inflated member of an ``.npz`` archive (and largest array its ``.npy`` header may
#: declare), bytes: a small archive never inflates into more than this.
MAX_NPZ_MEMBER_BYTES = 64 << 20
#: Largest web-profile CSV (``serve-twin --web-profile``), bytes.
MAX_WEB_PROFILE_BYTES = 16 << 20
#: Largest reference-profile CSV (``--reference FILE.csv``), bytes: a million rows of three
#: numbers (the row cap of :data:`flexmpc.sim.references.MAX_PROFILE_ROWS`).
MAX_PROFILE_BYTES = 64 << 20
#: Largest dataset file (``identify --data``, Parquet or CSV), bytes; its rows are capped too
#: (:data:`flexmpc.ident.dataset.MAX_SAMPLES`).
MAX_DATASET_BYTES = 256 << 20
#: Longest path and path component, characters (Linux ``PATH_MAX`` and ``NAME_MAX``; a longer
#: name fails in every system call with ``ENAMETOOLONG``).
MAX_PATH_CHARS = 4096
MAX_NAME_BYTES = 255


def _umask() -> int:
    """The process umask, read without changing it where the system allows."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)  # fallback: read by setting (not thread-safe, rare)
    os.umask(mask)
    return mask


def file_mode(*, secret: bool = False) -> int:
    """Mode of a new file: 0600 for a secret, else 0666 less the umask, never world-writable."""
    if secret:
        return _SECRET_FILE_MODE
    return 0o666 & ~_umask() & ~stat.S_IWOTH


def _dir_mode(*, secret: bool = False) -> int:
    if secret:
        return _SECRET_DIR_MODE
    return 0o777 & ~_umask() & ~stat.S_IWOTH


def ensure_dir(path: str | Path, *, secret: bool = False) -> bool:
    """Create ``path`` (and missing parents) if needed; return whether it was created.

    Directories created get 0700 for secrets, else 0777 less the umask and never world-writable.
    An existing directory is left as it is, except that a secret directory writable or readable
    by others is refused.

    Raises
    ------
    InputError
        If ``path`` exists and is not a directory, or a secret directory is open to others.
    """
    p = check_path(path, "directory")
    if p.is_dir():
        if secret and p.stat().st_mode & (stat.S_IWGRP | stat.S_IWOTH):
            raise InputError(
                f"directory {str(p)!r} is writable by others; private keys are not written there"
            )
        return False
    if p.exists() or p.is_symlink():
        raise InputError(f"{str(p)!r} exists and is not a directory")
    missing = []
    q = p
    while not q.exists() and not q.is_symlink():
        missing.append(q)
        if q.parent == q:
            break
        q = q.parent
    if not q.is_dir():
        raise InputError(f"{str(p)!r} cannot be made: {str(q)!r} is not a directory")
    mode = _dir_mode(secret=secret)
    for d in reversed(missing):
        try:
            os.mkdir(d, mode)
        except FileExistsError:
            if not d.is_dir():
                raise InputError(f"{str(d)!r} exists and is not a directory") from None
            continue
        except OSError as exc:
            raise InputError(f"{str(d)!r} cannot be made: {exc.strerror or exc}") from None
        os.chmod(d, mode)  # mkdir's mode is masked by the umask; set it exactly
    return True


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class AtomicFile:
    """A temporary file beside ``path`` that becomes ``path`` on :meth:`commit`.

    Parameters
    ----------
    path : str or Path
        The target.
    secret : bool
        Mode 0600 (and a directory created for it 0700).
    suffix : str, optional
        Suffix of the temporary name (default: the target's, so libraries that look at the
        suffix write the right format).
    exclusive : bool
        Never replace the target: :meth:`commit` hard-links the temporary file onto it and
        raises :class:`~flexmpc.errors.InputError` if something (a file, a link) lies there.

    Attributes
    ----------
    path : Path
        The target.
    tmp : Path
        The temporary file, created empty with O_EXCL and O_NOFOLLOW.
    fd : int
        Its open descriptor (writable); closed by :meth:`commit` or :meth:`discard`.
    """

    def __init__(self, path: str | Path, *, secret: bool = False, suffix: str | None = None,
                 exclusive: bool = False) -> None:
        self.path = check_path(path, "output")
        self.secret = bool(secret)
        self.exclusive = bool(exclusive)
        if self.path.is_dir():
            raise InputError(f"{str(self.path)!r} is a directory, not a file")
        ensure_dir(self.path.parent, secret=secret)
        sfx = self.path.suffix if suffix is None else suffix
        flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
        flags |= getattr(os, "O_CLOEXEC", 0)
        for _ in range(100):
            tmp = self.path.with_name(f".{self.path.name}.{_secrets.token_hex(6)}{sfx}")
            try:
                self.fd = os.open(tmp, flags, _SECRET_FILE_MODE)
            except FileExistsError:
                continue
            break
        else:  # pragma: no cover - 100 collisions of 48 random bits
            raise OSError(f"no temporary name free beside {str(self.path)!r}")
        self.tmp = tmp
        self._done = False

    def open(self, mode: str = "w", **kwargs: Any) -> IO[Any]:
        """A file object on the temporary file's descriptor (closing it leaves the fd open)."""
        return os.fdopen(os.dup(self.fd), mode, **kwargs)

    def commit(self) -> Path:
        """fsync, set the mode, rename onto the target, fsync the directory; return the target."""
        if self._done:
            raise RuntimeError("AtomicFile committed or discarded already")
        try:
            # a library may have replaced the file at ``tmp`` (written a new one): check that
            # what is there is a regular file, not a link, and make it the one we commit
            st = os.lstat(self.tmp)
            if not stat.S_ISREG(st.st_mode):
                raise OSError(f"temporary file {str(self.tmp)!r} is no longer a regular file")
            fd = os.open(self.tmp, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
            try:
                os.fsync(fd)
                os.fchmod(fd, file_mode(secret=self.secret))
            finally:
                os.close(fd)
            os.close(self.fd)
            self._done = True
            if self.exclusive:
                self._link_new()
            else:
                os.replace(self.tmp, self.path)
        except BaseException:
            self.discard()
            raise
        _fsync_dir(self.path.parent)
        return self.path

    def _link_new(self) -> None:
        """Make the temporary file the target without replacing anything that lies there."""
        try:
            os.link(self.tmp, self.path, follow_symlinks=False)
        except FileExistsError:
            raise InputError(f"{str(self.path)!r} exists; it is not overwritten") from None
        except OSError:
            # a file system without hard links: the target is checked, then renamed onto
            if os.path.lexists(self.path):
                raise InputError(f"{str(self.path)!r} exists; it is not overwritten") from None
            os.replace(self.tmp, self.path)
            return
        os.unlink(self.tmp)

    def discard(self) -> None:
        """Remove the temporary file; the target is left as it was."""
        if not self._done:
            self._done = True
            with contextlib.suppress(OSError):
                os.close(self.fd)
        with contextlib.suppress(FileNotFoundError, OSError):
            os.unlink(self.tmp)


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None, *, secret: bool = False,
                exclusive: bool = False) -> Iterator[Path]:
    """Yield a fresh temporary path beside ``path`` for a library to write; commit on success.

    On an exception the temporary file is removed and ``path`` is left as it was.  With
    ``exclusive`` an existing ``path`` is never replaced (:class:`AtomicFile`).
    """
    af = AtomicFile(path, secret=secret, suffix=suffix, exclusive=exclusive)
    try:
        yield af.tmp
    except BaseException:
        af.discard()
        raise
    af.commit()


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w", *, secret: bool = False, **kwargs: Any) -> Iterator[IO[Any]]:
    """A file object on a temporary file beside ``path``; renamed onto ``path`` on success."""
    af = AtomicFile(path, secret=secret)
    try:
        with af.open(mode, **kwargs) as fh:
            yield fh
    except BaseException:
        af.discard()
        raise
    af.commit()


def write_bytes(path: str | Path, data: bytes, *, secret: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically."""
    with atomic_open(path, "wb", secret=secret) as fh:
        fh.write(data)
    return Path(path)


def write_text(path: str | Path, text: str, *, secret: bool = False) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return write_bytes(path, text.encode("utf-8"), secret=secret)


def write_json(path: str | Path, data: Any) -> None:
    """Write ``data`` as indented JSON, atomically."""
    with atomic_open(path, "w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=2, sort_keys=False, allow_nan=False)
        fh.write("\n")


# ------------------------------------------------------------------------ checks before a run
def check_writable(path: str | Path | None, option: str) -> None:
    """Refuse, before any work, an output file whose directory cannot be created or written.

    Walks up to the nearest existing ancestor: it must be a directory this process may write
    into (and every missing directory below it is then creatable).
    """
    if path is None:
        return
    p = check_path(path, option)
    if p.is_dir():
        raise InputError(f"{option} {str(p)!r} is a directory, not a file")
    d = p.parent
    while not d.exists():
        if d.is_symlink():
            raise InputError(f"{option} {str(p)!r}: {str(d)!r} is a dangling symbolic link")
        d = d.parent
    if not d.is_dir():
        raise InputError(f"{option} {str(p)!r}: {str(d)!r} is not a directory")
    if not os.access(d, os.W_OK | os.X_OK):
        raise InputError(f"{option} {str(p)!r}: the directory {str(d)!r} is not writable")


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return os.path.abspath(a) == os.path.abspath(b)


def check_distinct(inputs: dict[str, Any], outputs: dict[str, Any]) -> None:
    """Refuse an output path that names an input file (or another output).

    Parameters
    ----------
    inputs, outputs : dict
        Option name -> path (``None`` and non-path values are skipped).
    """
    def paths(d: dict[str, Any]) -> list[tuple[str, Path]]:
        return [(k, check_path(v, k)) for k, v in d.items()
                if isinstance(v, (str, Path)) and str(v)]

    outs = paths(outputs)
    for o_name, o in outs:
        for i_name, i in paths(inputs):
            if _same_file(o, i):
                raise InputError(
                    f"{o_name} {str(o)!r} is the file given as {i_name}; an output never "
                    "replaces an input"
                )
    for j, (a_name, a) in enumerate(outs):
        for b_name, b in outs[j + 1 :]:
            if _same_file(a, b):
                raise InputError(f"{a_name} and {b_name} name the same file {str(a)!r}")


def prepare_output_dir(path: str | Path, option: str, *, force: bool = False,
                       secret: bool = False) -> Path:
    """Make ``path`` ready as an output directory of a command, before any work.

    A missing directory is created (with :data:`MARKER` in it); an empty one, or one carrying
    the marker (made by flexmpc), is used; any other existing directory is refused unless
    ``force``.

    Raises
    ------
    InputError
        ``path`` exists and is not a directory, is not writable, or holds files flexmpc did
        not write and ``force`` is not given.
    """
    p = check_path(path, option)
    if p.exists() and not p.is_dir():
        raise InputError(f"{option} {str(p)!r} exists and is not a directory")
    if p.is_dir():
        if not os.access(p, os.W_OK | os.X_OK):
            raise InputError(f"{option} {str(p)!r} is not writable")
        entries = [e for e in os.listdir(p) if e != MARKER]
        if entries and not (p / MARKER).is_file() and not force:
            raise InputError(
                f"{option} {str(p)!r} is a directory flexmpc did not make and it holds files "
                f"({', '.join(sorted(entries)[:3])}{', ...' if len(entries) > 3 else ''}); "
                "pass --force to write into it, or name a new directory"
            )
        if not (p / MARKER).exists():
            write_text(p / MARKER, "made by flexmpc; its files may be replaced by flexmpc\n")
        if secret:
            ensure_dir(p, secret=True)
        return p
    check_writable(p / MARKER, option)
    ensure_dir(p, secret=secret)
    write_text(p / MARKER, "made by flexmpc; its files may be replaced by flexmpc\n")
    return p


# ------------------------------------------------------------------------ streams written live
def open_exclusive(path: str | Path, *, what: str = "output", secret: bool = False,
                   readable: bool = False) -> IO[bytes]:
    """Create ``path`` for a stream written while a run goes on (a run log's part).

    The file is created with ``O_CREAT | O_EXCL | O_NOFOLLOW`` (a planted file or symbolic link
    of that name makes the call fail; it is never written through) and gets the mode of every
    other output from the start (:func:`file_mode`: 0666 less the umask, never world-writable;
    0600 for a secret).

    Parameters
    ----------
    path : str or Path
        The new file; its directory must exist.
    what : str
        Names the file in messages (an option or a parameter).
    secret : bool
        Mode 0600.
    readable : bool
        Open for reading too (``w+b``): what was written is read back through the same
        descriptor, never by the name (which another process may have replaced meanwhile).

    Returns
    -------
    binary file object
        Buffered, open for writing; ``flush`` hands what was written to the OS.

    Raises
    ------
    InputError
        ``path`` is too long (:func:`check_path`).
    FileExistsError
        Something (a file, a link, a directory) lies at ``path``.
    OSError
        The file cannot be created.
    """
    p = check_path(path, what)
    flags = (os.O_RDWR if readable else os.O_WRONLY) | os.O_CREAT | os.O_EXCL
    flags |= getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    mode = file_mode(secret=secret)
    fd = os.open(p, flags, mode)
    try:
        os.fchmod(fd, mode)  # the umask masked the mode of open; set it exactly
        return os.fdopen(fd, "w+b" if readable else "wb")
    except BaseException:
        os.close(fd)
        raise


# ------------------------------------------------------------------------------ reading inputs
def _size_text(n: int) -> str:
    for unit, shift in (("GiB", 30), ("MiB", 20), ("KiB", 10)):
        if n >= 1 << shift and n % (1 << shift) == 0:
            return f"{n >> shift} {unit}"
    return f"{n} bytes"


def check_path(path: str | Path, what: str) -> Path:
    """``path`` as a :class:`~pathlib.Path` if the file system can take its name.

    Refused: an empty path, a NUL character, a path longer than :data:`MAX_PATH_CHARS` bytes or
    a component longer than :data:`MAX_NAME_BYTES` bytes (in the file system's encoding), which
    every system call would refuse with ``ENAMETOOLONG``.

    Raises
    ------
    InputError
        Naming ``what``, the path (shortened) and the limit.
    """
    text = os.fspath(path)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    shown = repr(text if len(text) <= 80 else text[:40] + "..." + text[-20:])
    if not text:
        raise InputError(f"{what} is an empty path", param=what)
    if "\x00" in text:
        raise InputError(f"{what} {shown} contains a NUL character; no file name can",
                         param=what)
    raw = os.fsencode(text)
    if len(raw) > MAX_PATH_CHARS:
        raise InputError(f"{what} {shown} is {len(raw)} bytes long; a path may have at most "
                         f"{MAX_PATH_CHARS}", param=what)
    for part in raw.split(b"/"):
        if len(part) > MAX_NAME_BYTES:
            raise InputError(f"{what} {shown} has a name of {len(part)} bytes; a file or "
                             f"directory name may have at most {MAX_NAME_BYTES}", param=what)
    return Path(text)


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def read_bounded(path: str | Path, *, max_bytes: int, what: str) -> bytes:
    """The bytes of the regular file ``path``, at most ``max_bytes`` of them.

    The path is opened without blocking (``O_NONBLOCK``: a FIFO with no writer never hangs the
    call) and checked on the open descriptor: a directory, FIFO, device or socket is refused, and
    so is a file larger than ``max_bytes`` (its size first, then what is actually read, so a file
    that grows while it is read is refused too).

    Parameters
    ----------
    path : str or Path
    max_bytes : int
        The cap of this kind of file (a module constant such as :data:`MAX_JSON_BYTES`).
    what : str
        The option or parameter that names the file (``"--tare"``, ``"plant"``), for messages.

    Raises
    ------
    InputError
        The path is missing, too long, not a regular file, larger than the cap or unreadable;
        the message names ``what``, the path and what is allowed.
    """
    p = check_path(path, what)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    flags |= getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(p, flags)
    except FileNotFoundError:
        raise InputError(f"{what} {str(p)!r} does not exist", param=what) from None
    except OSError as exc:
        raise InputError(f"{what} {str(p)!r} cannot be read: {exc.strerror or exc}",
                         param=what) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise InputError(f"{what} {str(p)!r} is {_kind(st.st_mode)}; only a regular file "
                             "is read", param=what)
        too_big = (f"{what} {str(p)!r} is larger than {_size_text(max_bytes)}, the most "
                   "read for it")
        if st.st_size > max_bytes:
            raise InputError(f"{what} {str(p)!r} is {st.st_size} bytes; at most "
                             f"{_size_text(max_bytes)} are read for it", param=what)
        chunks: list[bytes] = []
        n = 0
        while n <= max_bytes:
            try:
                chunk = os.read(fd, min(1 << 20, max_bytes + 1 - n))
            except OSError as exc:
                raise InputError(f"{what} {str(p)!r} cannot be read: {exc.strerror or exc}",
                                 param=what) from None
            if not chunk:
                break
            chunks.append(chunk)
            n += len(chunk)
        if n > max_bytes:
            raise InputError(too_big, param=what)
        return b"".join(chunks)
    finally:
        os.close(fd)


def read_text_bounded(path: str | Path, *, max_bytes: int, what: str, kind: str = "text"
                      ) -> str:
    """:func:`read_bounded` decoded as UTF-8 (``kind`` names the format in the message)."""
    raw = read_bounded(path, max_bytes=max_bytes, what=what)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{what} {str(path)!r} is not UTF-8 text (a {kind} file is)",
                         param=what) from None


def _npy_header(fh: IO[bytes]) -> tuple[int, tuple[int, ...], bool, Any]:
    """Size in bytes, shape, order and dtype an ``.npy`` stream's header declares (the stream is
    left at the start of the data; nothing of that size is allocated)."""
    # lazy: numpy only where an .npz file is read (the writer and the CLI's start need none)
    import numpy as np
    from numpy.lib import format as npformat

    version = npformat.read_magic(fh)
    if version == (1, 0):
        shape, fortran, dtype = npformat.read_array_header_1_0(fh)
    else:  # read_magic refuses unknown versions; (2, 0) and (3, 0) share the header layout
        shape, fortran, dtype = npformat.read_array_header_2_0(fh)
    count = 1
    for d in shape:
        count *= int(d)
    return count * int(np.dtype(dtype).itemsize), tuple(shape), bool(fortran), dtype


def load_npz(path: str | Path, *, what: str, max_bytes: int | None = None,
             max_member_bytes: int | None = None) -> dict[str, Any]:
    """Every array of the ``.npz`` archive ``path``, read without pickle and within caps.

    The file is read by :func:`read_bounded` (at most ``max_bytes``, default
    :data:`MAX_NPZ_BYTES`); then, before a member is inflated, its declared size in the zip
    directory must be at most ``max_member_bytes`` (default :data:`MAX_NPZ_MEMBER_BYTES`), and
    before its array is allocated, the shape times the item size its ``.npy`` header declares
    must be at most that cap and equal to what the member holds.  Object arrays (pickles) are
    never loaded.

    Returns
    -------
    dict of str to ndarray
        Member name (without ``.npy``) to array, in the archive's order.

    Raises
    ------
    InputError
        Naming ``what``, the path, the member and the cap; ``ValueError`` messages of numpy
        (a pickle, a malformed header) are turned into it.
    """
    # lazy: numpy only where an .npz file is read
    import numpy as np

    max_bytes = MAX_NPZ_BYTES if max_bytes is None else max_bytes
    cap = MAX_NPZ_MEMBER_BYTES if max_member_bytes is None else max_member_bytes
    data = read_bounded(path, max_bytes=max_bytes, what=what)
    name = f"{what} {str(path)!r}"
    out: dict[str, Any] = {}
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            for info in zf.infolist():
                member = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
                if info.file_size > cap:
                    raise InputError(
                        f"{name}: member {member!r} inflates to {info.file_size} bytes; at most "
                        f"{_size_text(cap)} are read for a member", param=what)
                with zf.open(info) as fh:
                    nbytes, shape, fortran, dtype = _npy_header(fh)
                    header_end = fh.tell()
                    if nbytes > cap:
                        raise InputError(
                            f"{name}: member {member!r} declares an array of {nbytes} bytes; at "
                            f"most {_size_text(cap)} are read for a member", param=what)
                    if dtype.hasobject:
                        raise InputError(
                            f"{name}: member {member!r} holds Python objects (a pickle); they "
                            "are never loaded", param=what)
                    if info.file_size - header_end != nbytes:
                        raise InputError(
                            f"{name}: member {member!r} holds {info.file_size - header_end} bytes "
                            f"of data, its header declares {nbytes}", param=what)
                    buf = bytearray(nbytes)
                    if fh.readinto(buf) != nbytes or fh.read(1):
                        raise InputError(f"{name}: member {member!r} is truncated", param=what)
                    arr = (np.frombuffer(buf, dtype=dtype) if nbytes else np.empty(0, dtype))
                    out[member] = arr.reshape(shape, order="F" if fortran else "C")
    except InputError:
        raise
    except ValueError as exc:
        if "pickle" in str(exc).lower():
            raise InputError(f"{name} holds pickled objects, which are never loaded",
                             param=what) from None
        raise InputError(f"{name} is truncated or corrupt: not a readable .npz archive: {exc}",
                         param=what) from None
    except Exception as exc:  # zipfile.BadZipFile, EOFError, CRC errors, ...
        raise InputError(f"{name} is truncated or corrupt: not a readable .npz archive "
                         f"({type(exc).__name__}: "
                         f"{exc})", param=what) from None
    return out
