"""Output folders of the ``idmpc`` command: checked up front, locked while in use, tidy.

:class:`RunFolder` is a context manager around one command's writes:

* the path is checked before any work (a file where a folder is wanted, a folder that
  cannot be created or written → :class:`~idmpc.errors.OutputPathError`, exit 2);
* a lock file ``.idmpc.lock`` (pid, host, command, start) is created exclusively: a
  second run into the same folder is refused naming the holder
  (:class:`~idmpc.errors.RunLockedError`); a lock left by a dead process on this host is
  taken over;
* :meth:`RunFolder.finish` records the files the run wrote in ``.idmpc-files.json`` and
  removes those of the previous run that this run did not rewrite (figures of an earlier
  run beside a new result.json would be silently wrong). Checkpoint logs are kept: they
  are what ``--resume`` reads.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import tempfile
import time
from pathlib import Path

from idmpc.errors import OutputPathError, RunLockedError
from idmpc.io import atomic_write_text

__all__ = ["CHECKPOINTS", "RunFolder", "check_output_file", "check_output_folder"]

LOCK = ".idmpc.lock"
MANIFEST = ".idmpc-files.json"
#: Logs that --resume reads: never removed as stale.
CHECKPOINTS = ("validation.jsonl", "hessian.jsonl", "points.jsonl")


def check_output_folder(path, option: str = "--out") -> Path:
    """Create ``path`` (and parents) as a writable folder, or raise naming ``option``."""
    path = Path(path)
    for p in [path, *path.parents]:
        if p.exists() and not p.is_dir():
            raise OutputPathError(f"{option} {path}: {p} is a file, not a folder; choose another "
                                  f"{option}", field=option)
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path, prefix=".idmpc-write-test.")
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise OutputPathError(f"{option} {path}: cannot write there ({exc.strerror or exc}); choose a "
                              f"writable {option}", field=option) from None
    return path


def check_output_file(path, option: str = "--out") -> Path:
    """Check that the file ``path`` can be written (its folder created), or raise naming ``option``."""
    path = Path(path)
    if path.is_dir():
        raise OutputPathError(f"{option} {path}: is a folder; give a file name", field=option)
    check_output_folder(path.parent if str(path.parent) else Path("."), option)
    return path


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class RunFolder:
    """The output folder of one run (see the module docstring).

    Parameters
    ----------
    path : path
        The folder (created).
    command : str
        What runs (recorded in the lock, shown to a second run).
    option : str
        The option that named the folder, for messages.
    """

    def __init__(self, path, command: str = "", option: str = "--out"):
        self.path = Path(path)
        self.command = command or " ".join(sys.argv)
        self.option = option
        self._locked = False

    # -- lock
    def __enter__(self) -> RunFolder:
        check_output_folder(self.path, self.option)
        lock = self.path / LOCK
        info = {"pid": os.getpid(), "host": socket.gethostname(), "command": self.command,
                "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        for _ in range(2):
            try:
                fd = os.open(lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                holder = self._holder(lock)
                if holder is None:      # stale: its process is gone; take it over
                    lock.unlink(missing_ok=True)
                    continue
                raise RunLockedError(
                    f"{self.option} {self.path} is in use by pid {holder.get('pid')} on "
                    f"{holder.get('host')} since {holder.get('started')} ({holder.get('command')}); "
                    f"wait for it, or choose another {self.option}", field=self.option) from None
            with os.fdopen(fd, "w") as fh:
                json.dump(info, fh)
            self._locked = True
            return self
        raise RunLockedError(f"{self.option} {self.path}: could not take the lock {lock}",
                             field=self.option)

    @staticmethod
    def _holder(lock: Path) -> dict | None:
        """The lock's holder, or None when the lock is stale (dead process on this host)."""
        try:
            info = json.loads(lock.read_text() or "{}")
        except (OSError, json.JSONDecodeError):
            # being written this instant, or garbage: stale only if old
            try:
                return None if time.time() - lock.stat().st_mtime > 60 else {"pid": "?"}
            except OSError:
                return None
        pid = info.get("pid")
        if info.get("host") == socket.gethostname() and isinstance(pid, int) and not _alive(pid):
            return None
        return info

    def __exit__(self, *exc) -> None:
        if self._locked:
            (self.path / LOCK).unlink(missing_ok=True)
            self._locked = False

    # -- files
    def finish(self, written) -> list[str]:
        """Record ``written`` (paths) as this run's files; remove the previous run's others.

        Returns the names removed.
        """
        names = sorted({Path(p).resolve().relative_to(self.path.resolve()).as_posix() for p in written})
        manifest = self.path / MANIFEST
        try:
            old = json.loads(manifest.read_text()).get("files", [])
        except (OSError, json.JSONDecodeError, AttributeError):
            old = []
        removed = []
        for name in old:
            if name in names or Path(name).name in CHECKPOINTS or ".." in Path(name).parts:
                continue
            target = self.path / name
            if target.is_file():
                target.unlink()
                removed.append(name)
        atomic_write_text(manifest, json.dumps({"files": names}, indent=1) + "\n")
        return removed
