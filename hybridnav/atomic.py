"""The one way this project writes an output file: whole or not at all.

Every writer goes through a temporary file in the destination's folder (so the final rename stays
on one file system), flushed and fsynced before :func:`os.replace` puts it in place.  A reader
never sees half a file, a crash leaves the old file as it was, and on any error the temporary file
is removed.  The destination's folder is created when missing.  Files get the usual permissions
(0666 less the umask), not mkstemp's 0600, because reports and checkpoints are meant to be read.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any


def _umask_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (same suffix, so tools that infer a format from the
    name still do); when the block ends without an error the file there replaces ``path``."""
    dest = Path(path)
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=dest.parent, prefix=f".{dest.name}.", suffix=f"{dest.suffix}.tmp")
    os.close(fd)
    # The suffix ends in ".tmp" so that a leftover is recognisable; tools that choose a format from
    # the name get the destination's own suffix just before it.
    tmp = Path(name)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, _umask_mode())
        os.replace(tmp, dest)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextmanager
def open_atomic(path: str | Path, mode: str = "wb", encoding: str | None = None) -> Iterator[IO[Any]]:
    """An open file (``"wb"`` or ``"w"``) that becomes ``path`` when the block ends cleanly."""
    if mode not in ("w", "wb"):
        raise ValueError(f"open_atomic mode must be 'w' or 'wb', got {mode!r}")
    with replacing(path) as tmp:
        with open(tmp, mode, encoding=(encoding or "utf-8") if mode == "w" else None) as f:
            yield f
            f.flush()


def write_bytes(path: str | Path, data: bytes) -> Path:
    with open_atomic(path, "wb") as f:
        f.write(data)
    return Path(path)


def write_text(path: str | Path, text: str) -> Path:
    with open_atomic(path, "w") as f:
        f.write(text)
    return Path(path)


def write_json(path: str | Path, obj: Any, *, indent: int | None = None) -> Path:
    """JSON with a final newline; compact unless ``indent`` is given."""
    separators = (",", ":") if indent is None else None
    return write_text(path, json.dumps(obj, indent=indent, separators=separators) + "\n")


def write_with(path: str | Path, write: Callable[[IO[bytes]], Any]) -> Path:
    """Let ``write`` fill a binary file (``torch.save``, ``np.savez``) that then becomes ``path``."""
    with open_atomic(path, "wb") as f:
        write(f)
    return Path(path)
