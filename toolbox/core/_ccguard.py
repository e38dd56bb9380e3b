"""Run one command (a C compiler) so that it, and every process it starts, ends when our starter does.

Started by :func:`toolbox.core.compiled._run_compiler` as ``python -I -S _ccguard.py PARENT_PID CMD...`` in a new
session (its own process group), it runs ``CMD`` in that group and exits with its status.  When the process that started
it dies, even by SIGKILL, the kernel sends this one SIGTERM (``prctl(PR_SET_PDEATHSIG)`` on Linux; elsewhere a
thread polls the parent's pid every second), and it kills the whole group: the compiler driver and the
``cc1``/``as``/``ld`` it started, which a death signal on the driver alone would leave running.

It is a script of the standard library only, not a module of the package (importing ``toolbox`` would load
CasADi and cost a second per compile), and it spawns with ``os.posix_spawnp`` rather than :mod:`subprocess`
(whose import alone costs 16 ms): it starts and spawns in about 30 ms.
"""

import os
import signal
import sys
import time

_PR_SET_PDEATHSIG = 1


def _kill_group(*_):
    os.killpg(os.getpgid(0), signal.SIGKILL)   # this process too: it has nothing left to do


def _watch(parent):
    while os.getppid() == parent:
        time.sleep(1.0)
    _kill_group()


def main(argv):
    parent, cmd = int(argv[1]), argv[2:]
    signal.signal(signal.SIGTERM, _kill_group)
    asked = False
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            asked = ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) == 0
        except (OSError, AttributeError):
            asked = False
    if not asked:
        import threading

        threading.Thread(target=_watch, args=(parent,), daemon=True).start()
    if os.getppid() != parent:   # the parent died before the request took effect: nobody would signal
        _kill_group()
    try:
        pid = os.posix_spawnp(cmd[0], cmd, os.environ)   # in this process group: what _kill_group kills
    except OSError as exc:   # no such compiler: said as a shell would, not as a traceback
        print(f"{cmd[0]}: {exc.strerror}", file=sys.stderr)
        return 127
    code = os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])
    return code if code >= 0 else 128 - code   # killed by signal n: 128 + n, as a shell says


if __name__ == "__main__":
    sys.exit(main(sys.argv))
