"""Files crowdmap writes: atomic writes and safe .npz reads (internal)."""

from __future__ import annotations

import os
import tempfile
import zipfile
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from crowdmap.errors import InputError, file_error

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def read_npz(
    p: Path,
    names: Sequence[str] | Mapping[int, Sequence[str]],
    version: int,
    what: str,
) -> dict[str, NDArray[Any]]:
    """All arrays `names` of a version-`version` ``.npz`` file; never unpickles.

    `names` may instead map each readable version to its arrays (every one of them
    naming ``format_version``); the file's ``format_version`` must then be one of its keys
    and `version` is only the newest, for the error message.

    Raises
    ------
    InputError
        Naming `p` and `what` (e.g. "crowdmap flow map"), for a missing, truncated,
        corrupted or non-npz file, a missing array or another ``format_version``.
    """
    by_version = dict(names) if isinstance(names, Mapping) else {version: names}
    if p.is_dir():
        raise file_error(p, None, f"is a folder (expected a {what})")
    if not p.is_file():
        raise file_error(p, None, f"no such file (expected a {what})")
    try:
        with np.load(p, allow_pickle=False) as npz:
            if not isinstance(npz, np.lib.npyio.NpzFile):
                raise file_error(p, None, f"not a {what}: expected an .npz archive")
            if "format_version" in npz.files:
                found = npz["format_version"]
                if found.shape != () or int(found) not in by_version:
                    readable = " and ".join(str(v) for v in sorted(by_version))
                    raise file_error(
                        p, None, f"format_version {found}; this crowdmap reads {readable}"
                    )
                names = by_version[int(found)]
            else:
                names = by_version[max(by_version)]
            missing = [name for name in names if name not in npz.files]
            if missing:
                raise file_error(p, None, f"not a {what}: missing {', '.join(missing)}")
            return {name: npz[name] for name in names}
    except InputError:
        raise
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, TypeError) as exc:
        if "pickle" in str(exc):  # numpy's guess for bytes that are no .npz or .npy
            raise file_error(p, None, f"not a {what}: not an .npz archive") from None
        raise file_error(p, None, f"not a readable .npz {what} ({exc})") from None


def npz_path(path: Path) -> Path:
    """`path` with ``.npz`` appended if it has another suffix: the file our ``.npz`` writers
    write for it (and the CLI checks before any work)."""
    p = Path(path)
    return p if p.suffix == ".npz" else p.with_name(p.name + ".npz")


def saved_npz(path: Path) -> Path:
    """The file a loader should read for `path`: `path` itself, or the ``.npz`` our writers
    write for it (`npz_path`) when `path` does not exist but that file does."""
    p = Path(path)
    return npz_path(p) if not p.exists() and npz_path(p).is_file() else p


def check_distinct(outputs: dict[str, list[Path]]) -> None:
    """Refuse two outputs of one command that would write the same file.

    Parameters
    ----------
    outputs
        Option name -> the files it writes (after any suffix it appends).

    Raises
    ------
    InputError
        Naming both options and the file.
    """
    seen: dict[Path, str] = {}
    for option, paths in outputs.items():
        for path in paths:
            key = Path(os.path.abspath(path))
            if key in seen and seen[key] != option:
                raise InputError(
                    f"{option} {path}: {seen[key]} writes this file too; give them different names"
                )
            seen.setdefault(key, option)


def check_writable(path: Path, option: str, folder: bool = False) -> Path:
    """`path` if a command may write it there, checked before any work starts.

    Nothing is created. The path must not be a folder (or, with `folder`, a file), its
    nearest existing ancestor must be a folder this process may write into.

    Raises
    ------
    InputError
        Naming `option` and `path`, with what is wrong.
    """
    p = Path(path)
    if p.exists():
        if folder and not p.is_dir():
            raise InputError(f"{option} {p}: is a file; expected a folder")
        if not folder and p.is_dir():
            raise InputError(f"{option} {p}: is a folder; expected a file name")
    ancestor = p if folder and p.is_dir() else p.absolute().parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise InputError(f"{option} {p}: cannot write here, {ancestor} is a file")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise InputError(f"{option} {p}: cannot write here, no permission in {ancestor}")
    return p


def atomic_write(path: Path, write: Callable[[IO[bytes]], Any]) -> None:
    """Call ``write(binary_file)`` on a temp file beside `path`, then rename it over `path`.

    Raises
    ------
    InputError
        Naming `path`, if it cannot be written (missing permission, no such folder...).
    """
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise file_error(path, None, f"cannot write here ({exc.strerror})") from None
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        _plain_permissions(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_figure(figure: Figure, path: Path, dpi: int) -> None:
    """Save a matplotlib `figure` to `path` atomically (its format from the suffix)."""
    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    atomic_write(Path(path), lambda f: figure.savefig(f, format=fmt, dpi=dpi))


def write_text(path: Path, text: str) -> None:
    """Write `text` (UTF-8) to `path` atomically."""
    atomic_write(Path(path), lambda f: f.write(text.encode("utf-8")))


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary path beside `path`, with its suffix, for writers that need a file
    name (an animation's); renamed over `path` when the block succeeds, removed when
    it fails."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        _plain_permissions(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _plain_permissions(path: str) -> None:
    """Give a file made by mkstemp (0600) the permissions a plain open() would."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)
