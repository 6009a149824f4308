"""Result files written so that nothing is ever half-written: :func:`atomic_write`.

A file is written to a temporary file in its own folder, flushed and fsync'ed, then renamed
over the target (``os.replace``, atomic on POSIX).  A failure at any point (a full disk, a
kill) leaves the previous file as it was; a failure is a :class:`WriteError` whose message is
one line naming the file.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any


class WriteError(OSError):
    """A file could not be written; the previous one, if any, is unchanged."""

    def __str__(self) -> str:
        return (f"could not write {self.filename}: {self.strerror} (nothing was replaced; the "
                f"previous file, if any, is unchanged)")


def one_line_errors(main: Callable[[], Any], prog: str,
                    errors: tuple[type[BaseException], ...] = ()) -> Any:
    """Run ``main()``; a :class:`WriteError` (or one of ``errors``) becomes ``<prog>: error:
    <message>`` on one line of stderr and exit status 2 (argparse's convention)."""
    try:
        return main()
    except (WriteError, *errors) as err:
        print(f"{prog}: error: {' '.join(str(err).split())}", file=sys.stderr)
        raise SystemExit(2) from None


def atomic_write(path: str | Path, write: Callable[[IO[bytes]], Any]) -> Path:
    """Write ``path`` through ``write(fileobj)`` atomically (see the module docstring); returns
    ``path``.  If ``write`` raises, ``path`` is untouched and the temporary file removed; an
    ``OSError`` (full disk, no permission) becomes a :class:`WriteError` naming ``path``."""
    path = Path(path)
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp creates 0600 files
        os.replace(tmp, path)
    except WriteError:
        raise
    except OSError as err:
        raise WriteError(err.errno, err.strerror or str(err), str(path)) from None
    finally:
        if tmp is not None and Path(tmp).exists():
            Path(tmp).unlink(missing_ok=True)
    return path


def write_text(path: str | Path, text: str) -> Path:
    """:func:`atomic_write` of ``text`` (UTF-8)."""
    return atomic_write(path, lambda f: f.write(text.encode()))


@contextlib.contextmanager
def text_file(path: str | Path) -> Iterator[io.StringIO]:
    """A text buffer (``newline=""``, for :mod:`csv`) written to ``path`` atomically when the
    block ends without an error; nothing is written otherwise."""
    buf = io.StringIO(newline="")
    yield buf
    write_text(path, buf.getvalue())


def write_json(path: str | Path, obj: Any, indent: int | None = 1) -> Path:
    """:func:`atomic_write` of ``obj`` as JSON (serialised first: a value that is not JSON
    fails before anything is written)."""
    return write_text(path, json.dumps(obj, indent=indent) + ("\n" if indent else ""))


def save_figure(fig: Any, path: str | Path, **kwargs: Any) -> Path:
    """:func:`atomic_write` of a matplotlib figure (format from the suffix of ``path``)."""
    fmt = kwargs.pop("format", Path(path).suffix.lstrip(".") or "png")
    return atomic_write(path, lambda f: fig.savefig(f, format=fmt, **kwargs))
