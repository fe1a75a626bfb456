"""Writing a whole output folder atomically, and checking it can be written before any work.

A run writes several files that belong together (an encoder's weights and config, its
metrics, report and plots). :func:`atomic_folder` stages them in a temporary sibling of
the destination and swaps it into place in one step, so a reader (or a run interrupted
at any moment, even by ``SIGKILL``) sees the previous folder or the new one, never a
mix. The previous version stays in place until the swap.

On Linux the swap is one ``renameat2(RENAME_EXCHANGE)`` system call: the destination
always exists. Elsewhere (or on file systems without it) the old folder is first renamed
aside and the new one renamed into place; between these two renames, for microseconds,
the destination is absent, and after a crash there the old folder is restored from its
sibling by the next write or :func:`recover`.

:func:`check_writable` is the pre-flight check jobs run before collecting or training:
the destination must be a folder (or not exist yet) that this process can write, and
must hold nothing but what the job itself writes (a rerun replaces the whole folder).

Example:
    >>> import tempfile
    >>> from pathlib import Path
    >>> out = Path(tempfile.mkdtemp()) / "run"
    >>> with atomic_folder(out, owned=("a.txt",)) as staged:
    ...     _ = (staged / "a.txt").write_text("new")
    >>> (out / "a.txt").read_text()
    'new'
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import fnmatch
import functools
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

RUN_OUTPUTS = ("encoder", "*.json", "*.md", "*.png")
"""What the jobs (``acstate discover``, ``acstate explore``) write into a run folder."""
STAGING_TAG = ".acstate-staging-"
OLD_TAG = ".acstate-old-"
_RENAME_EXCHANGE = 2


def _staging_prefix(target: Path) -> str:
    return f".{target.name}{STAGING_TAG}{os.getpid()}-"


def _libc_renameat2():
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        function = libc.renameat2
    except (OSError, AttributeError):
        return None
    function.argtypes = [
        ctypes.c_int,
        ctypes.c_char_p,
        ctypes.c_int,
        ctypes.c_char_p,
        ctypes.c_uint,
    ]
    return function


_RENAMEAT2 = _libc_renameat2()
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two existing paths in one system call; False where that is not supported."""
    if _RENAMEAT2 is None:
        return False
    result = _RENAMEAT2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if result == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(code, f"cannot swap {a} and {b}: {os.strerror(code)}")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def recover(target: str | os.PathLike[str]) -> None:
    """Restore ``target`` after a write killed between the fallback's two renames, and
    remove the staging folders of writers that are no longer running."""
    target = Path(target)
    parent = target.parent
    if not parent.is_dir():
        return
    for entry in parent.iterdir():
        name = entry.name
        if name.startswith(f".{target.name}{OLD_TAG}") and entry.is_dir():
            if not target.exists():
                os.replace(entry, target)  # the swap never finished: the old version is back
            else:
                shutil.rmtree(entry, ignore_errors=True)
        elif name.startswith(f".{target.name}{STAGING_TAG}") and entry.is_dir():
            pid = name[len(f".{target.name}{STAGING_TAG}") :].split("-", 1)[0]
            if pid.isdigit() and not _pid_alive(int(pid)):
                shutil.rmtree(entry, ignore_errors=True)


def replace_folder(staged: Path, target: Path) -> None:
    """Put the folder ``staged`` at ``target`` in one step (see the module docstring)."""
    if target.is_dir():
        if _exchange(staged, target):
            shutil.rmtree(staged, ignore_errors=True)  # now holds the previous version
            return
        old = Path(tempfile.mkdtemp(prefix=f".{target.name}{OLD_TAG}", dir=target.parent))
        os.replace(target, old)  # target absent from here ...
        os.replace(staged, target)  # ... to here
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(staged, target)


def check_writable(target: str | os.PathLike[str], owned: Sequence[str] = ("*",)) -> Path:
    """Raise unless a job can write its output folder ``target``; return it as a Path.

    Args:
        target: the output folder (it need not exist yet).
        owned: glob patterns of the entries the job writes there; anything else already in
            ``target`` is refused, because a rerun replaces the whole folder.

    Raises:
        ValueError: ``target`` is a file, or holds entries the job does not write.
        PermissionError: ``target`` (or the nearest existing parent) is not writable.

    Example:
        >>> import tempfile
        >>> from pathlib import Path
        >>> check_writable(Path(tempfile.mkdtemp()) / "new" / "run").name
        'run'
    """
    target = Path(target)
    if target.exists() and not target.is_dir():
        raise ValueError(f"output folder {target} is an existing file; pass a folder path")
    if target.is_dir():
        foreign = sorted(
            entry.name
            for entry in target.iterdir()
            if not any(fnmatch.fnmatch(entry.name, pattern) for pattern in owned)
        )
        if foreign:
            raise ValueError(
                f"output folder {target} holds entries this command does not write "
                f"({', '.join(foreign[:5])}); a rerun replaces the whole folder, so pass a new "
                "or empty folder, or one written by the same command"
            )
    existing = target if target.is_dir() else target.parent
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise ValueError(f"cannot create output folder {target}: {existing} is a file")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise PermissionError(f"output folder {target}: {existing} is not writable")
    if target.is_dir() and not os.access(target.parent, os.W_OK | os.X_OK):
        raise PermissionError(
            f"output folder {target}: its parent {target.parent} is not writable (a rerun "
            "stages the new folder beside the old one)"
        )
    return target


@contextlib.contextmanager
def atomic_folder(target: str | os.PathLike[str], owned: Sequence[str] = ("*",)) -> Iterator[Path]:
    """Stage a folder's contents in a temporary sibling; swap it into ``target`` on success.

    On an exception the staged folder is removed and ``target`` is left as it was.

    Args:
        target: the destination folder.
        owned: glob patterns of what the writer puts there (see :func:`check_writable`).

    Yields:
        The empty staging folder to write into.
    """
    target = Path(target)
    check_writable(target, owned)
    target.parent.mkdir(parents=True, exist_ok=True)
    recover(target)
    staged = Path(tempfile.mkdtemp(prefix=_staging_prefix(target), dir=target.parent))
    os.chmod(staged, 0o777 & ~_umask())  # mkdtemp makes it private; a folder is not
    try:
        yield staged
        _fsync_tree(staged)
        replace_folder(staged, target)
    finally:
        if staged.exists():
            shutil.rmtree(staged, ignore_errors=True)


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write one file so that a reader sees the old text or the new, never a part: the
    text goes to a temporary sibling, flushed, then renamed over ``path``."""
    path = Path(path)
    handle, staged = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as stream:
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())
        os.chmod(staged, 0o666 & ~_umask())
        os.replace(staged, path)
    finally:
        if os.path.exists(staged):
            os.unlink(staged)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _fsync_tree(folder: Path) -> None:
    """Flush the staged files to disk before the swap (so a power cut cannot swap in
    empty files)."""
    for root, _, files in os.walk(folder):
        for name in files:
            with open(os.path.join(root, name), "rb") as handle:
                os.fsync(handle.fileno())


Writer = Callable[..., None]


def writes_folder(owned: Sequence[str] = ("*",)) -> Callable[[Writer], Writer]:
    """Decorate a writer ``write(out, ...)`` so that it writes ``out`` atomically.

    The decorated function receives the staging folder as ``out``; when it returns, the
    folder is swapped into place (see :func:`atomic_folder`); when it raises, the
    previous ``out`` is left as it was.

    Example:
        >>> import tempfile
        >>> from pathlib import Path
        >>> @writes_folder(owned=("*.txt",))
        ... def write(out: Path, text: str) -> None:
        ...     _ = (out / "a.txt").write_text(text)
        >>> target = Path(tempfile.mkdtemp()) / "run"
        >>> write(target, "hello")
        >>> (target / "a.txt").read_text()
        'hello'
    """

    def decorate(write: Writer) -> Writer:
        @functools.wraps(write)
        def atomic_write(out: str | os.PathLike[str], *args, **kwargs) -> None:
            with atomic_folder(out, owned) as staged:
                write(staged, *args, **kwargs)

        return atomic_write

    return decorate
