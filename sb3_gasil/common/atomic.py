"""Files that are either whole or absent: write to a temp file beside the target, fsync, ``os.replace``.

A crash, a SIGKILL or a full disk in the middle of a write leaves the previous file (or none)
under the final name, never a truncated one. :class:`AtomicSaveMixin` gives an SB3 algorithm's
``save`` that property (SB3 writes its zip in place).
"""

from __future__ import annotations

import contextlib
import io
import os
import pathlib
from collections.abc import Iterable, Iterator
from typing import IO, Any, Optional, Union

PathLike = Union[str, os.PathLike]


def fsync_dir(directory: PathLike) -> None:
    """Make a rename inside ``directory`` durable (a no-op where directories cannot be opened)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems refuse fsync on a directory; the rename itself is still atomic
    finally:
        os.close(fd)


def temp_name(path: pathlib.Path) -> pathlib.Path:
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


@contextlib.contextmanager
def atomic_write(path: PathLike, mode: str = "wb") -> Iterator[IO[Any]]:
    """Open a temp file beside ``path`` for writing; on a clean exit it replaces ``path``.

    On any error (``OSError`` from a full disk included) the temp file is removed and the error
    re-raised, so nothing partial is left under either name.
    """
    target = pathlib.Path(path)
    tmp = temp_name(target)
    try:
        with open(tmp, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    fsync_dir(target.parent)


def atomic_write_text(path: PathLike, text: str) -> None:
    with atomic_write(path, "w") as f:
        f.write(text)


def zip_path(path: PathLike) -> pathlib.Path:
    """SB3's naming: a path without a suffix gets ``.zip``."""
    p = pathlib.Path(path)
    return p if p.suffix else p.with_suffix(".zip")


class AtomicSaveMixin:
    """Put before an SB3 algorithm in the bases: ``save(path)`` writes the zip atomically."""

    def save(self, path: Union[PathLike, io.BufferedIOBase], exclude: Optional[Iterable[str]] = None,
             include: Optional[Iterable[str]] = None) -> None:
        if isinstance(path, io.BufferedIOBase):
            super().save(path, exclude, include)  # type: ignore[misc]
            return
        target = zip_path(path)
        target.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(target) as f:
            super().save(f, exclude, include)  # type: ignore[misc]
