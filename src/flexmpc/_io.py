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
   the target is left as it was.

Directories flexmpc creates get 0700 when they hold secrets and 0777 less the umask, never
world-writable, otherwise (:func:`ensure_dir`).  :func:`prepare_output_dir` guards a directory
given as an output: one flexmpc did not make (it carries no :data:`MARKER`) and that is not
empty is not written into without ``force``.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets as _secrets
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from flexmpc.errors import InputError

__all__ = [
    "MARKER",
    "AtomicFile",
    "atomic_open",
    "atomic_path",
    "check_distinct",
    "check_writable",
    "ensure_dir",
    "file_mode",
    "prepare_output_dir",
    "write_bytes",
    "write_json",
    "write_text",
]

#: Written into every output directory flexmpc creates; such a directory may be written again.
MARKER = ".flexmpc-output"

_SECRET_FILE_MODE = 0o600
_SECRET_DIR_MODE = 0o700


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
    p = Path(path)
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

    Attributes
    ----------
    path : Path
        The target.
    tmp : Path
        The temporary file, created empty with O_EXCL and O_NOFOLLOW.
    fd : int
        Its open descriptor (writable); closed by :meth:`commit` or :meth:`discard`.
    """

    def __init__(self, path: str | Path, *, secret: bool = False, suffix: str | None = None) -> None:
        self.path = Path(path)
        self.secret = bool(secret)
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
            os.replace(self.tmp, self.path)
        except BaseException:
            self.discard()
            raise
        _fsync_dir(self.path.parent)
        return self.path

    def discard(self) -> None:
        """Remove the temporary file; the target is left as it was."""
        if not self._done:
            self._done = True
            with contextlib.suppress(OSError):
                os.close(self.fd)
        with contextlib.suppress(FileNotFoundError, OSError):
            os.unlink(self.tmp)


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None, *, secret: bool = False) -> Iterator[Path]:
    """Yield a fresh temporary path beside ``path`` for a library to write; commit on success.

    On an exception the temporary file is removed and ``path`` is left as it was.
    """
    af = AtomicFile(path, secret=secret, suffix=suffix)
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
    p = Path(path)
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
        return [(k, Path(v)) for k, v in d.items() if isinstance(v, (str, Path)) and str(v)]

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
    p = Path(path)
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
