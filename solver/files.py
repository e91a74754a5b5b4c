"""The files the commands read and write: JSON in, the files shipped in the package, and output
paths made ready before the work.

Every failure is a :class:`solver.errors.ScenarioError` naming the file or the option, so the
command line prints it as one line and exits 2.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from importlib.resources import files
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

from solver.errors import ScenarioError


def asset(*parts: str) -> Traversable:
    """``solver/assets/<parts>``: a file shipped in the package, found where the package is installed."""
    return files("solver").joinpath("assets", *parts)


def file_or_shipped(source: str | Path, folder: str) -> Path | Traversable:
    """The file ``source`` if there is one, else the shipped ``assets/<folder>/<source>.json`` if that exists.

    Otherwise ``source`` itself, so that reading it fails with its name.
    """
    path, shipped = Path(source), asset(folder, f"{source}.json")
    return shipped if not path.exists() and shipped.is_file() else path


def read_text(path: Path | Traversable, what: str) -> str:
    """The text of ``path``, or ScenarioError saying which ``what`` could not be read."""
    try:
        return path.read_text()
    except OSError as error:
        raise ScenarioError("", f"cannot read {what} {str(path)!r}: {error.strerror}") from None


def parse_json(text: str) -> Any:
    """``text`` as JSON, or ScenarioError."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as error:
        raise ScenarioError("", f"not valid JSON: {error}") from None


def output(path: Path, option: str, suffixes: Iterable[str] = ()) -> Path:
    """``path`` ready to be written once the work is done: its missing folders made, the rest checked now.

    Checks that the file can be created or overwritten (by creating it, and removing it again
    if it was not there), so that a run of minutes does not end in a write that fails.

    Args:
        path: the file the command will write.
        option: the option that named it (``--out``), for the message.
        suffixes: the endings allowed (``.json``, …); empty: any.

    Raises:
        ScenarioError: (field ``option``) another ending, a folder in the way, or a folder that
            cannot be made or written to.
    """
    suffixes = tuple(suffixes)
    if suffixes and path.suffix not in suffixes:
        allowed = ", ".join(suffixes[:-1]) + f" or {suffixes[-1]}" if len(suffixes) > 1 else suffixes[0]
        raise ScenarioError(option, f"expected a {allowed} file, got {str(path)!r}")
    folder = path.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise ScenarioError(
            option, f"cannot make the folder {str(folder)!r}: a file of that name is in the way"
        ) from None
    except OSError as error:
        raise ScenarioError(option, f"cannot make the folder {str(folder)!r}: {error.strerror}") from None
    if path.is_dir():
        raise ScenarioError(option, f"{str(path)!r} is a folder, not a file")
    existed = path.exists()
    try:
        with path.open("a"):
            pass
    except OSError as error:
        raise ScenarioError(option, f"cannot write {str(path)!r}: {error.strerror}") from None
    if not existed:
        path.unlink()
    return path
