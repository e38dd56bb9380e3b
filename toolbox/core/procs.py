"""Child processes that end with their parent (the sweep's workers, the compilers they start).

A SIGKILLed parent runs no cleanup, so its children cannot be told to stop: on Linux each child asks the kernel
for a signal when its parent dies (``prctl(PR_SET_PDEATHSIG)``), which is the one mechanism that survives
SIGKILL.  Elsewhere :func:`die_with_parent` starts a daemon thread that polls the parent's pid instead.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

__all__ = ["die_with_parent", "POLL_SECONDS"]

#: Seconds between checks of the parent where the kernel cannot signal its death (not Linux): well inside the
#: 5 s within which no worker may outlive a killed sweep.
POLL_SECONDS = 1.0
_PR_SET_PDEATHSIG = 1


def die_with_parent() -> bool:
    """Make this process end when its parent does: a process pool's ``initializer`` (it runs Python, so it is no
    ``preexec_fn`` for a parent with threads: the compilers use ``toolbox.core._ccguard`` instead).

    Returns True where the kernel signals the death (Linux), False where a polling thread watches instead.
    """
    parent = os.getppid()
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0:
                if os.getppid() != parent:   # the parent died before the request: nobody will signal
                    os._exit(1)
                return True
        except (OSError, AttributeError):   # no prctl here: poll instead
            pass
    threading.Thread(target=_watch, args=(parent,), daemon=True, name="die-with-parent").start()
    return False


def _watch(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(POLL_SECONDS)
    os._exit(1)
