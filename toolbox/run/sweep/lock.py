"""The lock of a sweep's output folder, ``OUT/.sweep.lock``: one sweep writes a folder at a time."""

from __future__ import annotations

import json
import os
import socket
import warnings
from pathlib import Path

from ...errors import ScenarioError

__all__ = ["SweepLock"]


class SweepLock:
    """``OUT/.sweep.lock`` (pid and host) while a sweep writes OUT: a second sweep on the same folder is refused
    with a clear error; a stale lock from this host (its pid is gone) is taken over with a warning; a lock from
    another host is refused, naming the host (its process cannot be checked from here)."""

    def __init__(self, out: Path) -> None:
        self.path = out / ".sweep.lock"

    def __enter__(self):
        me = {"pid": os.getpid(), "host": socket.gethostname()}
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                try:
                    held = json.loads(self.path.read_text())
                except (OSError, ValueError):
                    held = {}
                if held.get("host") not in (None, me["host"]):
                    raise ScenarioError(f"{self.path.parent}: a sweep on host {held['host']!r} (pid {held.get('pid')}) "
                                        f"holds {self.path.name}; expected no other sweep on this folder (remove the "
                                        "lock if that sweep is gone)") from None
                pid = held.get("pid")
                if isinstance(pid, int) and pid != me["pid"] and _alive(pid):
                    raise ScenarioError(f"{self.path.parent}: another sweep (pid {pid}) is writing this folder; "
                                        "expected one sweep per output folder (wait for it, or choose another --out)"
                                        ) from None
                warnings.warn(f"{self.path}: a stale lock (pid {pid} is gone) taken over", RuntimeWarning,
                              stacklevel=3)
                self.path.unlink(missing_ok=True)
                continue
            with os.fdopen(fd, "w") as fh:
                json.dump(me, fh, allow_nan=False)
            return self
        raise ScenarioError(f"{self.path}: could not take the lock")

    def __exit__(self, *exc) -> None:
        self.path.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:   # another user's live process
        return True
    return True
