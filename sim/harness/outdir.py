"""An ``--out`` folder that one harness owns at a time and that remembers its command.

Two harnesses writing one folder mix their results, and ``run`` writing into a campaign's
folder would replace the campaign's ``results.json`` with its own rows. So every command
that writes results first *claims* its folder: an exclusive ``flock`` on ``.owner.lock``
for as long as it runs (the kernel lets go when the process dies, so a crash or a kill -9
leaves no stale lock), and the lock file records which command made the folder.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path

from swarm_agent.errors import ConfigError, OutputError

LOCK_FILE = ".owner.lock"


@contextlib.contextmanager
def claim(out: Path, command: str, *, field: str = "--out") -> Iterator[Path]:
    """Create ``out`` if needed and hold it for ``command`` until the block ends.

    One-line ``ConfigError`` naming ``field`` when ``out`` is a file, cannot be made or
    written, is held by another harness, or was made by another command.
    """
    _make_folder(out, field)
    lock = out / LOCK_FILE
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as error:
        raise ConfigError(field, f"cannot write in {out}: {_why(error)}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _owner(lock)
            raise ConfigError(
                field,
                f"{out} is in use by swarm-mission {holder.get('command', '?')} "
                f"(pid {holder.get('pid', '?')} on {holder.get('host', '?')}); "
                "wait for it to end or choose another folder",
            ) from None
        made_by = _owner(lock).get("command") or _legacy_command(out)
        if made_by is not None and made_by != command:
            raise ConfigError(
                field,
                f"{out} holds the results of swarm-mission {made_by}; {command} would mix "
                "its own into them: choose another folder",
            )
        _write_owner(fd, command, field, out)
        yield out
    finally:
        os.close(fd)  # releases the lock; the file stays and names the command


def _make_folder(out: Path, field: str) -> None:
    if out.exists() and not out.is_dir():
        raise ConfigError(field, f"{out} is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ConfigError(field, f"cannot create {out}: {_why(error)}") from None


def _owner(lock: Path) -> dict[str, object]:
    try:
        data = json.loads(lock.read_text() or "{}")
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _legacy_command(out: Path) -> str | None:
    """Which command wrote a folder made before lock files, from the files it left (a
    fault study's scenario folders are the study's)."""
    parent = out.resolve().parent
    if (parent / "faults.json").exists() or _owner(parent / LOCK_FILE).get("command") == "faults":
        return "faults" if (out / "results.json").exists() else None
    if (out / "campaign.json").exists():
        return "campaign"
    if (out / "faults.json").exists():
        return "faults"
    if (out / "results.json").exists():
        return "run"
    return None


def _write_owner(fd: int, command: str, field: str, out: Path) -> None:
    owner = {
        "command": command,
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "since": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(owner) + "\n").encode(), 0)
    except OSError as error:
        raise ConfigError(field, f"cannot write in {out}: {_why(error)}") from None


def _why(error: OSError) -> str:
    if error.errno == errno.ENOSPC:
        return "the disk is full"
    return error.strerror or str(error)


def write_text(path: Path, text: str) -> None:
    """Write ``path`` atomically: a full disk or a read-only folder is one ``OutputError``
    naming the file, and never leaves half a file or a ``.tmp`` behind."""
    tmp = path.with_name(f"{path.name}.tmp")
    try:
        tmp.write_text(text)
        tmp.replace(path)
    except OSError as error:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"cannot write {path}: {_why(error)}") from None
