"""What a command prints: under ``--json`` exactly one JSON document on stdout and every human line on stderr;
progress bars (tqdm) on stderr for long work, off with ``--quiet`` or when stdout is not a terminal.

The CLI calls :func:`begin` before a command and :func:`finish` after it. While a ``--json`` command runs,
``sys.stdout`` *is* stderr, so a human ``print`` anywhere below lands there; :func:`emit` writes the one
document to the real stdout. A command that ends without emitting (an error) gets ``{"error": ..., "status": N}``.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterable, Iterator
from typing import IO, Any, TypeVar

T = TypeVar("T")


class _State:
    json = False
    quiet = False
    stdout: IO[str] | None = None  # the real stdout while a --json command runs
    emitted = False


_S = _State()


def begin(json_mode: bool, quiet: bool = False) -> None:
    """Start a command's output: ``--json`` (one document on stdout) and ``--quiet`` (no progress bars)."""
    _S.json, _S.quiet, _S.emitted = json_mode, quiet, False
    _S.stdout = sys.stdout
    if json_mode:
        sys.stdout = sys.stderr


def json_mode() -> bool:
    """Whether this command prints one JSON document."""
    return _S.json


def emit(doc: Any) -> None:
    """The command's one JSON document (under ``--json``; otherwise nothing)."""
    if not _S.json:
        return
    if _S.emitted:
        raise RuntimeError("a command emits one JSON document")
    out = _S.stdout or sys.stdout
    out.write(json.dumps(doc, indent=2) + "\n")
    out.flush()
    _S.emitted = True


def error(message: str, status: int) -> None:
    """Emit ``{"error": message, "status": status}`` unless the command has emitted its document already."""
    if _S.json and not _S.emitted:
        emit({"error": message, "status": status})


def finish(status: int) -> None:
    """After the command: a --json command that emitted nothing gets a document saying how it ended."""
    if _S.json and not _S.emitted:
        emit({"error": f"ended with exit status {status} and no result", "status": status} if status else {"status": 0})
    if _S.stdout is not None:
        sys.stdout = _S.stdout
    _S.json, _S.stdout = False, None


def bars_enabled() -> bool:
    """Progress bars only for a person watching: not with --quiet, and only when stdout and stderr are terminals."""
    real = _S.stdout or sys.stdout
    return not _S.quiet and real.isatty() and sys.stderr.isatty()


def progress(iterable: Iterable[T] | None = None, total: float | None = None, desc: str = "", unit: str = "it") -> Any:
    """A tqdm bar on stderr (disabled when :func:`bars_enabled` says so); use it as tqdm."""
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit=unit, file=sys.stderr, disable=not bars_enabled(), leave=False,
                dynamic_ncols=True)


def iterate(items: Iterable[T], desc: str, total: int | None = None) -> Iterator[T]:
    """``items`` with a bar."""
    yield from progress(items, total=total, desc=desc)
