"""Output folders that are either complete or absent.

Every command that writes a folder (``run``, ``compare``, ``reproduce``, ``roa``) writes
it through :class:`OutputFolder`:

1. :meth:`OutputFolder.check` finds every path problem before any work starts: a name
   with a NUL byte or longer than the file system allows, a parent that is a file or
   not writable, an existing file in the way, or an existing non-empty folder (refused
   unless ``overwrite``, and even then only if it is an auv-lmpc output folder, i.e. it
   holds a ``manifest.json``: ``--overwrite`` never deletes a folder it did not write).
2. :meth:`OutputFolder.staged` yields a fresh hidden folder beside the target
   (``.NAME.partial-XXXX``); the command writes everything into it.
3. On success the manifest is written last — ``manifest.json`` lists every file with its
   size and SHA-256 — and the staging folder is renamed to the target. When
   overwriting, the old folder is first renamed aside (``.NAME.old-XXXX``) and deleted
   after the swap, so two runs are never mixed.

If the command fails (an exception, including a failure while plotting) the staging
folder is deleted; if the process is killed, only the hidden ``.partial`` / ``.old``
folder is left, never a folder under the target name that looks complete. A folder under
the target name is complete by construction, and :func:`verify_manifest` checks it.

Each staging and ``.old`` folder holds a marker, ``.auv-lmpc-staging.json`` (which process
on which host made it, and when). The next write to the same target removes the folders
a killed run left there (:func:`remove_stale_staging`): only folders with that marker,
made before the current process started by a process of this host that no longer
exists, and it logs each removal. A folder without the marker, from another host or
from a live process is left alone.

Single files (``bench --json``, ``--markdown``) are written with :func:`write_file_atomic`
(a temporary file beside the target, then :func:`os.replace`). A file holds no marker, so
the temporary file's name carries it: ``.NAME.partial-PID-HOST-XXXX`` (the writing
process and a 6-hex-digit tag of its host). The next write to the same file removes the
temporary files a killed run left (:func:`remove_stale_partial_files`) by the same rule
as the folders: named so, last modified before the current process started, by a process
of this host that no longer exists; each removal is logged. Any other file is left alone.

Examples
--------
>>> import tempfile
>>> root = Path(tempfile.mkdtemp())
>>> folder = OutputFolder(root / "out")
>>> folder.check()
>>> with folder.staged() as tmp:
...     _ = (tmp / "a.txt").write_text("hello")
>>> sorted(p.name for p in (root / "out").iterdir())
['a.txt', 'manifest.json']
>>> verify_manifest(root / "out")["a.txt"]["bytes"]
5
"""

from __future__ import annotations

import contextlib
import glob
import hashlib
import json
import logging
import os
import re
import shutil
import socket
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

MANIFEST = "manifest.json"
"""Name of the completion marker: the list of files with their sizes and checksums."""
MANIFEST_FORMAT = "auv-lmpc output folder 1"
STAGING_MARKER = ".auv-lmpc-staging.json"
"""Name of the marker in a staging (or ``.old``) folder: who made it, and when."""
STAGING_FORMAT = "auv-lmpc staging folder 1"
STAGING_KINDS = ("partial", "old")
"""The hidden folders beside a target: ``.NAME.partial-XXXX`` and ``.NAME.old-XXXX``."""
_PROCESS_START = time.time()
"""When this process loaded this module: a staging folder made later is never stale."""

logger = logging.getLogger(__name__)


class OutputFolderError(ValueError):
    """An output path cannot be used (the message names the path and the fix)."""


def _name_max(folder: Path) -> int:
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (OSError, ValueError, AttributeError):  # pragma: no cover - non-POSIX
        return 255


def _path_max(folder: Path) -> int:
    try:
        return int(os.pathconf(folder, "PC_PATH_MAX"))
    except (OSError, ValueError, AttributeError):  # pragma: no cover - non-POSIX
        return 4096


def check_writable_path(path: Path, *, is_file: bool = False) -> None:
    """Raise :class:`OutputFolderError` if ``path`` cannot be created or written.

    Checks the characters and length of every component, that no file stands where a
    folder is needed and that the nearest existing ancestor is a writable folder. For a
    file (``is_file``), an existing file may be replaced but a folder may not.
    """
    if "\0" in str(path):
        raise OutputFolderError("contains a NUL character; choose a plain folder name")
    ancestor = path.parent if is_file else path
    missing: list[str] = []
    while not _exists(ancestor) and ancestor != ancestor.parent:
        missing.append(ancestor.name)
        ancestor = ancestor.parent
    limit = _name_max(ancestor)
    # The staging folder's name is the target's plus a suffix of at most 20 bytes; a
    # file's temporary name (with the writer's pid and host tag) at most 40.
    extra = 40 if is_file else 20
    for part in {*missing, path.name}:
        if len(part.encode()) + extra > limit:
            raise OutputFolderError(
                f"has a name of {len(part.encode())} bytes ({part[:24]!r}...); the file system"
                f" allows {limit} (and {limit - extra} here, for the staging name): use a"
                " shorter one"
            )
    if len(str(path.absolute()).encode()) + 40 > _path_max(ancestor):
        raise OutputFolderError("is too long a path for the file system; use a shorter one")
    if _exists(path) and is_file and path.is_dir():
        raise OutputFolderError("is a folder; give a file name, e.g. bench.json")
    if _exists(path) and not is_file and not path.is_dir():
        raise OutputFolderError("exists and is not a folder; choose a new folder name")
    if not ancestor.is_dir():
        raise OutputFolderError(f"cannot be created: {str(ancestor)!r} is a file, not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise OutputFolderError(f"cannot be created: folder {str(ancestor)!r} is not writable")


def _exists(path: Path) -> bool:
    """``path.exists()``, ``False`` where the operating system refuses to look (a name too
    long, a folder that may not be searched)."""
    try:
        return path.exists()
    except OSError:
        return False


def _digest(path: Path) -> str:
    sha = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            sha.update(block)
    return sha.hexdigest()


def _manifest(folder: Path, command: str) -> dict[str, Any]:
    files = {
        p.relative_to(folder).as_posix(): {"bytes": p.stat().st_size, "sha256": _digest(p)}
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.relative_to(folder).as_posix() not in (MANIFEST, STAGING_MARKER)
    }
    return {"format": MANIFEST_FORMAT, "command": command, "complete": True, "files": files}


def verify_manifest(folder: Path) -> dict[str, Any]:
    """The files listed in ``folder``'s manifest, after checking every size and checksum.

    Raises
    ------
    OutputFolderError
        If the manifest is missing or unreadable, or a file is missing, extra or changed.
    """
    folder = Path(folder)
    try:
        data = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
        listed: dict[str, Any] = data["files"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise OutputFolderError(f"{folder}: no valid {MANIFEST} ({exc})") from None
    present = _manifest(folder, "")["files"]
    if present != listed:
        changed = sorted(set(present) ^ set(listed)) or sorted(
            n for n in listed if listed[n] != present.get(n)
        )
        raise OutputFolderError(f"{folder}: files differ from {MANIFEST}: {', '.join(changed)}")
    return listed


def is_output_folder(folder: Path) -> bool:
    """Whether ``folder`` was written by auv-lmpc (it holds a manifest of this format)."""
    try:
        data = json.loads((Path(folder) / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and data.get("format") == MANIFEST_FORMAT


def _mark(folder: Path) -> None:
    """Write the staging marker into ``folder`` (this process, this host, now)."""
    marker = {
        "format": STAGING_FORMAT,
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "created": time.time(),
    }
    (folder / STAGING_MARKER).write_text(json.dumps(marker) + "\n", encoding="utf-8")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


def _stale_reason(folder: Path) -> str | None:
    """Why ``folder`` is a staging folder a killed run left (``None``: keep it)."""
    try:
        marker = json.loads((folder / STAGING_MARKER).read_text(encoding="utf-8"))
        pid, host, created = int(marker["pid"]), str(marker["host"]), float(marker["created"])
        if marker["format"] != STAGING_FORMAT:
            return None
    except (OSError, ValueError, KeyError, TypeError):
        return None  # not made by auv-lmpc (or unreadable): never touched
    if host != socket.gethostname() or created >= _PROCESS_START:
        return None
    if pid == os.getpid() or _pid_alive(pid):
        return None
    made = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(created))
    return f"made by process {pid} at {made}, which no longer runs"


def remove_stale_staging(target: Path) -> list[Path]:
    """Remove the staging folders a killed run left beside ``target``; return them.

    Only ``.NAME.partial-*`` / ``.NAME.old-*`` folders that hold the auv-lmpc staging
    marker, made before this process started by a process of this host that has ended,
    are removed; each removal is logged (warning).

    Examples
    --------
    >>> import tempfile
    >>> root = Path(tempfile.mkdtemp())
    >>> left = root / ".out.partial-abc"
    >>> left.mkdir()
    >>> _ = (left / STAGING_MARKER).write_text(json.dumps({"format": STAGING_FORMAT,
    ...     "pid": 2**22 + 7, "host": socket.gethostname(), "created": 0.0}))
    >>> other = root / ".out.partial-xyz"  # no marker: not ours, kept
    >>> other.mkdir()
    >>> [p.name for p in remove_stale_staging(root / "out")], other.exists()
    (['.out.partial-abc'], True)
    """
    target = Path(target)
    removed: list[Path] = []
    if not target.parent.is_dir():
        return removed
    for kind in STAGING_KINDS:
        for folder in sorted(target.parent.glob(f".{target.name}.{kind}-*")):
            reason = _stale_reason(folder) if folder.is_dir() else None
            if reason is None:
                continue
            shutil.rmtree(folder, ignore_errors=True)
            if not folder.exists():
                logger.warning(
                    "removed %s: a staging folder of an interrupted auv-lmpc run (%s)",
                    folder,
                    reason,
                )
                removed.append(folder)
    return removed


class OutputFolder:
    """A folder written completely or not at all (see the module docstring).

    Parameters
    ----------
    target
        The folder to write.
    overwrite
        Replace an existing auv-lmpc output folder at ``target`` (else a non-empty folder
        there is refused).
    command
        Recorded in the manifest (e.g. ``"run"``).
    overwrite_hint
        How the caller asks for ``overwrite``, named in the refusal of a non-empty folder
        (``"--overwrite"``; the Python API: ``"overwrite=True"``; ``None``: the caller has no
        such option).
    """

    def __init__(
        self,
        target: Path,
        *,
        overwrite: bool = False,
        command: str = "",
        overwrite_hint: str | None = "--overwrite",
    ) -> None:
        self.target = Path(target)
        self.overwrite = overwrite
        self.command = command
        self.overwrite_hint = overwrite_hint

    def check(self) -> None:
        """Raise :class:`OutputFolderError` if the folder cannot be written as asked."""
        check_writable_path(self.target)
        if not (self.target.is_dir() and any(self.target.iterdir())):
            return
        if not self.overwrite:
            hint = self.overwrite_hint
            raise OutputFolderError(
                "exists and is not empty; choose a new folder"
                + (f", or add {hint} to replace an earlier output folder" if hint else "")
            )
        if not is_output_folder(self.target):
            hint = self.overwrite_hint or "overwrite"
            raise OutputFolderError(
                f"is not an auv-lmpc output folder (no {MANIFEST}); {hint} replaces only folders"
                " auv-lmpc wrote: choose another folder or empty this one yourself"
            )

    @contextlib.contextmanager
    def staged(self) -> Iterator[Path]:
        """Yield a fresh staging folder; on success, move it into place with its manifest.

        Raises
        ------
        OutputFolderError
            From :meth:`check`, or if the target appeared meanwhile (the staged output is
            then kept and the message says where).
        """
        self.check()
        parent = self.target.parent
        parent.mkdir(parents=True, exist_ok=True)
        remove_stale_staging(self.target)
        staging = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.partial-", dir=parent))
        try:
            _mark(staging)
            yield staging
            manifest = _manifest(staging, self.command)
            tmp = staging / f".{MANIFEST}.tmp"
            tmp.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n", "utf-8")
            os.replace(tmp, staging / MANIFEST)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
        self._commit(staging)

    def _commit(self, staging: Path) -> None:
        old: Path | None = None
        if self.target.exists():
            empty = self.target.is_dir() and not any(self.target.iterdir())
            if not empty and not (self.overwrite and is_output_folder(self.target)):
                raise OutputFolderError(
                    f"{self.target} appeared while the outputs were written; they are kept in"
                    f" {staging}"
                )
            if empty:
                self.target.rmdir()
            else:
                old = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.old-", dir=staging.parent))
                _mark(old)
                os.replace(self.target, old / "previous")
        os.replace(staging, self.target)
        with contextlib.suppress(OSError):
            (self.target / STAGING_MARKER).unlink()
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def _host_tag() -> str:
    """Six hex digits naming this host in a temporary file's name."""
    return hashlib.sha256(socket.gethostname().encode()).hexdigest()[:6]


def _partial_prefix(path: Path) -> str:
    """The temporary name of ``path`` while this process writes it (before the random
    part): ``.NAME.partial-PID-HOST-``."""
    return f".{path.name}.partial-{os.getpid()}-{_host_tag()}-"


def remove_stale_partial_files(path: Path) -> list[Path]:
    """Remove the temporary files a killed :func:`write_file_atomic` left beside ``path``;
    return them.

    Only regular files named ``.NAME.partial-PID-HOST-*`` whose ``HOST`` tag is this
    host's, last modified before this process started, whose process ``PID`` has ended,
    are removed; each removal is logged (warning).

    Examples
    --------
    >>> import tempfile
    >>> root = Path(tempfile.mkdtemp())
    >>> left = root / f".bench.json.partial-{2**22 + 7}-{_host_tag()}-abc"
    >>> _ = left.write_text("{")
    >>> os.utime(left, (0.0, 0.0))  # written long before this process started
    >>> other = root / ".bench.json.partial-xyz"  # not named by auv-lmpc: kept
    >>> _ = other.write_text("{")
    >>> [p.name == left.name for p in remove_stale_partial_files(root / "bench.json")]
    [True]
    >>> left.exists(), other.exists()
    (False, True)
    """
    path = Path(path)
    removed: list[Path] = []
    if not path.parent.is_dir():
        return removed
    pattern = re.compile(rf"^\.{re.escape(path.name)}\.partial-(\d+)-([0-9a-f]{{6}})-")
    for leftover in sorted(path.parent.glob(f".{glob.escape(path.name)}.partial-*")):
        match = pattern.match(leftover.name)
        if match is None or match.group(2) != _host_tag() or not leftover.is_file():
            continue
        pid = int(match.group(1))
        try:
            modified = leftover.stat().st_mtime
        except OSError:
            continue
        if modified >= _PROCESS_START or pid == os.getpid() or _pid_alive(pid):
            continue
        with contextlib.suppress(OSError):
            leftover.unlink()
        if not leftover.exists():
            made = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(modified))
            logger.warning(
                "removed %s: a temporary file of an interrupted auv-lmpc write (written by"
                " process %d at %s, which no longer runs)",
                leftover,
                pid,
                made,
            )
            removed.append(leftover)
    return removed


def write_file_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file beside it and a rename, so a
    reader sees the old file or the whole new one, never a part. Temporary files a killed
    earlier write left beside ``path`` are removed first
    (:func:`remove_stale_partial_files`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_partial_files(path)
    fd, tmp = tempfile.mkstemp(prefix=_partial_prefix(path), dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


__all__ = [
    "MANIFEST",
    "OutputFolder",
    "OutputFolderError",
    "STAGING_MARKER",
    "check_writable_path",
    "is_output_folder",
    "remove_stale_partial_files",
    "remove_stale_staging",
    "verify_manifest",
    "write_file_atomic",
]
