"""The on-disk cache of compiled loops: a folder of shared libraries that cannot lie.

:mod:`toolbox.core.loop` compiles each loop structure to a C shared library and keeps it here, so that a second
process pays no compile.  A library is machine code this process will run, so the folder is treated as
untrusted input:

* **the folder** is created with mode 0700 and refused (:class:`~toolbox.errors.CacheError`) when it is not
  owned by this user or is writable by group or others (:func:`check_dir`): anyone who can write there could
  put a library there that this process would run.
* **every library has a record** beside it (``NAME.json``: its name, size and SHA-256, written atomically
  when it is built, :func:`store`).  Before a library is loaded its bytes are read once, checked against the
  record and loaded *from those bytes* (:func:`read`, :func:`load`): a cut, foreign, swapped or unrecorded
  file is refused (:class:`RejectedLibrary`; the loop compiles it again), never mapped, so it can neither
  crash the process with SIGBUS nor give other numbers.
* **the size is bounded** (:func:`max_bytes`, :data:`DEFAULT_MAX_MB`): after new libraries are added the
  least recently *loaded* go first (:func:`prune`), by the record's mtime, which every load sets
  (:func:`touch`; atime is unreliable: noatime and relatime mounts).  Hard-linked libraries (one batch
  compile serves several structures) count once.
* **lock files** (:func:`locked`) make a second process that wants the same library wait for the first
  instead of compiling it again; each holder removes its lock file before releasing it, and a waiter that
  gets the lock checks that the path still names the file it locked (else it locks the new one), so the
  folder does not fill with lock files and no two processes ever build one target unlocked.

``python -m toolbox cache info|prune|clear`` reports on, bounds or empties the folder (:func:`info`,
:func:`prune`, :func:`clear`).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import itertools
import json
import math
import os
import shutil
import stat
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from .. import config
from ..errors import CacheError, CacheSettingError, ToolboxError

__all__ = ["cache_dir", "ensure_dir", "check_dir", "dir_problem", "max_bytes", "parse_max_mb", "DEFAULT_MAX_MB",
           "Image", "RejectedLibrary", "read", "image_of", "store", "load", "touch", "locked", "usage", "prune",
           "clear", "info"]

#: The size bound in MB (2**20 bytes) when neither ``toolbox.config.defaults["cache_max_mb"]`` nor
#: ``VPMFF_CACHE_MAX_MB`` says otherwise.  Measured into empty caches (:func:`usage`: hard links once,
#: records included; casadi 3.8.2, gcc 12, x86_64): the main job ``study paper`` adds 0.69 MB (37 libraries,
#: 14 files); all twelve studies of ``python -m toolbox list`` run one after another into one cache 6.35 MB
#: (119 libraries, 89 files; the largest, ``multi_vpm``, 4.2 MB alone); a 40-point sweep over
#: ``estimator.seek.n_max`` (a new structure per point) 2.6 MB (issue 26).  200 MB holds every study some 30
#: times over, or a 3,000-point sweep of new structures, before the least recently loaded go; a pruned
#: library costs its compile again (about a second), so a generous bound is cheap.
DEFAULT_MAX_MB = 200.0
#: Seconds after which a leftover of a compile or a load (a ``*.tmp``, a ``batch_*`` unit, a ``.load.*``
#: link) is taken as abandoned by a killed process: no compile takes an hour.
STALE_SECONDS = 3600.0
#: The record's layout (a record of another format is no record).  Part of every library's name
#: (:mod:`toolbox.core.loop`), so the libraries of a cache written before records existed are not looked up (each
#: would be rebuilt with a warning) but left to :func:`prune`, as the least recently used.
RECORD_FORMAT = 1
_MB = 2**20
_COUNTER = itertools.count()
_T = TypeVar("_T")


class RejectedLibrary(ToolboxError, ValueError):
    """A library in the cache whose bytes do not match its record (or that has none): never loaded."""

    def __init__(self, path: Path, reason: str) -> None:
        super().__init__(f"{path}: {reason}")
        self.path, self.reason = path, reason


@dataclass(frozen=True)
class Image:
    """The bytes of one cached library, checked against its record (what :func:`load` maps)."""

    path: Path
    data: bytes
    sha256: str


# -- the folder --
def cache_dir() -> Path:
    """Where compiled loops are kept: ``$VPMFF_CACHE_DIR`` or ``~/.cache/vpmff``."""
    return Path(os.environ.get("VPMFF_CACHE_DIR") or Path.home() / ".cache" / "vpmff")


def _euid() -> int:
    return os.geteuid()


def dir_problem(directory: Path) -> str | None:
    """Why ``directory`` may not serve as the cache (not a folder, not this user's, writable by group or
    others), as a sentence that names it and says how to fix it; None if it may (or does not exist yet)."""
    try:
        st = os.stat(directory)
    except FileNotFoundError:
        return None
    if not stat.S_ISDIR(st.st_mode):
        return (f"the cache folder {directory} is not a folder (mode {oct(stat.S_IFMT(st.st_mode))}); point "
                "VPMFF_CACHE_DIR at a folder of your own")
    if os.name != "posix":   # no uid or group/other bits to check (Windows: the folder's ACL rules)
        return None
    uid = _euid()
    if st.st_uid != uid:
        return (f"the cache folder {directory} is owned by uid {st.st_uid}, not by this user (uid {uid}): its owner "
                "could put a library there that this process would run; point VPMFF_CACHE_DIR at a folder of your "
                f"own (or, if it is yours, chown {uid} {directory})")
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o022:
        who = " and ".join(w for w, bit in (("group", 0o020), ("others", 0o002)) if mode & bit)
        return (f"the cache folder {directory} has mode {mode:#o}, writable by {who}, who could put a library "
                f"there that this process would run; fix with chmod 700 {directory}, or point VPMFF_CACHE_DIR "
                "elsewhere")
    return None


def check_dir(directory: Path | None = None) -> Path:
    """``directory`` (default :func:`cache_dir`) if it may serve as the cache, else :class:`CacheError`."""
    directory = cache_dir() if directory is None else Path(directory)
    problem = dir_problem(directory)
    if problem:
        raise CacheError(problem)
    return directory


def ensure_dir(directory: Path | None = None) -> Path:
    """The cache folder, created with mode 0700 if missing (its parents as the umask says), and checked
    (:func:`check_dir`)."""
    directory = cache_dir() if directory is None else Path(directory)
    try:
        directory.mkdir(mode=0o700, parents=True, exist_ok=True)
    except FileExistsError:   # a file of that name: check_dir says so
        pass
    return check_dir(directory)


def parse_max_mb(value: Any, where: str) -> float:
    """``value`` as a size bound in MB (a finite number >= 0), else :class:`CacheSettingError` naming ``where``."""
    try:
        mb = float(value)
    except (TypeError, ValueError):
        mb = math.nan
    if isinstance(value, bool) or not math.isfinite(mb) or mb < 0:
        raise CacheSettingError(f"{where} = {value!r}: expected the cache's size bound in MB, a number >= 0 "
                                f"(default {DEFAULT_MAX_MB:g})")
    return mb


def _bound() -> tuple[int, str]:
    value = config.defaults["cache_max_mb"]
    if value is not None:
        where = 'toolbox.config.defaults["cache_max_mb"]'
        return int(parse_max_mb(value, where) * _MB), where
    env = os.environ.get("VPMFF_CACHE_MAX_MB", "").strip()
    if env:
        return int(parse_max_mb(env, "VPMFF_CACHE_MAX_MB") * _MB), "VPMFF_CACHE_MAX_MB"
    return int(DEFAULT_MAX_MB * _MB), "the default, toolbox.core.cache.DEFAULT_MAX_MB"


def max_bytes() -> int:
    """The size bound in bytes: ``toolbox.config.defaults["cache_max_mb"]``, or where that is None
    ``$VPMFF_CACHE_MAX_MB``, or :data:`DEFAULT_MAX_MB` (read at each call, so workers follow the parent).
    A value that is not a number >= 0 is a :class:`~toolbox.errors.CacheSettingError` naming its source."""
    return _bound()[0]


# -- names --
def _record(library: Path) -> Path:
    return library.with_suffix(".json")


def _lockfile(library: Path) -> Path:
    return library.with_suffix(".lock")


def _is_name(name: str, suffix: str) -> bool:
    """A library (``.so``) or record (``.json``) name: one dot, no leading dot; temporaries and the
    ``.load.*`` links have more."""
    return name.endswith(suffix) and name.count(".") == 1 and not name.startswith((".", "batch_"))


# -- records and checked bytes --
def read(path: Path) -> Image:
    """The bytes of the library ``path``, read once and checked against its record.

    Raises FileNotFoundError if there is no library, :class:`RejectedLibrary` (with the reason) if there is
    no record, a record of another library, or bytes of another size or hash than recorded.  The size is
    compared before anything is read, so a large foreign file costs nothing."""
    path = Path(path)
    with open(path, "rb") as f:
        try:
            rec = json.loads(_record(path).read_text())
        except FileNotFoundError:
            raise RejectedLibrary(path, "no record of its build beside it") from None
        except (OSError, ValueError) as exc:
            raise RejectedLibrary(path, f"its record is unreadable ({exc})") from None
        if not isinstance(rec, dict) or rec.get("format") != RECORD_FORMAT or not isinstance(rec.get("sha256"), str):
            raise RejectedLibrary(path, "its record is not one this version writes")
        if rec.get("library") != path.name:
            raise RejectedLibrary(path, f"its record is that of {rec.get('library')!r} (a copied or swapped file)")
        size = os.fstat(f.fileno()).st_size
        if size != rec.get("bytes"):
            raise RejectedLibrary(path, f"{size} bytes where {rec.get('bytes')} were written (cut or replaced)")
        data = f.read()
    digest = hashlib.sha256(data).hexdigest()
    if len(data) != size or digest != rec["sha256"]:
        raise RejectedLibrary(path, "its SHA-256 is not the one recorded at its build (another library, or changed "
                                    "on disk)")
    return Image(path, data, digest)


def image_of(path: Path) -> Image:
    """The bytes of a library the caller has just built itself, outside the cache (a benchmark's, a test's):
    read once and hashed, with no record to check them against.  Never for a file of the cache (:func:`read`)."""
    data = Path(path).read_bytes()
    return Image(Path(path), data, hashlib.sha256(data).hexdigest())


def _fsync_dir(directory: Path) -> None:
    """Make the renames in ``directory`` durable (a no-op where folders cannot be opened: Windows)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:   # some file systems refuse fsync on a folder; the rename is still atomic
        pass
    finally:
        os.close(fd)


def _write_atomic(path: Path, data: bytes, tag: str) -> None:
    tmp = path.with_name(f"{path.stem}.{tag}.rec.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _tag() -> str:
    return f"{os.getpid()}.{threading.get_ident()}"


def store(built: Path, targets: Sequence[Path], how: str) -> dict[Path, Image]:
    """Put the freshly built library ``built`` under each of ``targets`` (hard links where the file system has
    them, else copies), each with its record; ``built`` itself stays (the caller removes it).

    Durable and atomic: the library is fsynced, each name is renamed into place, each record written to a
    temporary file, fsynced and renamed, and the folder fsynced after the renames.  A process that dies in
    between leaves at worst a library without a matching record, which the next load refuses and rebuilds.
    ``how`` (the compiler and flags) goes into the records.  Returns the checked bytes of each target (those
    the caller then loads: the bytes just written, not a re-read of the names)."""
    with open(built, "rb+") as f:
        data = f.read()
        os.fsync(f.fileno())
    digest = hashlib.sha256(data).hexdigest()
    tag = _tag()
    out = {}
    for target in targets:
        tmp = target.with_name(f"{target.stem}.{tag}.new.tmp")
        tmp.unlink(missing_ok=True)   # left by a killed process whose pid and thread id this one has again
        try:
            os.link(built, tmp)
        except OSError:   # no hard links here: a copy, made durable itself
            shutil.copyfile(built, tmp)
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
        os.replace(tmp, target)   # atomic: no process ever reads a half-written library under the name
        rec = {"format": RECORD_FORMAT, "library": target.name, "bytes": len(data), "sha256": digest, "built": how}
        _write_atomic(_record(target), (json.dumps(rec, indent=1) + "\n").encode(), tag)
        out[target] = Image(target, data, digest)
    if targets:
        _fsync_dir(targets[0].parent)
    return out


def touch(path: Path) -> None:
    """Note a load of the library ``path``: its record's mtime is the cache's access record (LRU)."""
    with contextlib.suppress(OSError):   # a read-only cache still runs; it just cannot order its pruning
        os.utime(_record(Path(path)))


# -- loading exactly the checked bytes --
_MFD_EXEC = 0x0010   # MFD_EXEC (Linux 6.3): executable even where vm.memfd_noexec makes memfds noexec by default


def _memfd(data: bytes, name: str) -> int | None:
    """A sealed memfd holding ``data`` (no write, grow, shrink or further seals), or None where there is none."""
    if not hasattr(os, "memfd_create"):
        return None
    flags = os.MFD_CLOEXEC | os.MFD_ALLOW_SEALING
    try:
        fd = os.memfd_create(name, flags | _MFD_EXEC)
    except OSError as exc:
        if exc.errno != errno.EINVAL:   # EINVAL: a kernel before MFD_EXEC; anything else: no memfd here
            return None
        try:
            fd = os.memfd_create(name, flags)
        except OSError:
            return None
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
    except OSError:   # out of memory for it: a private copy instead, never a part of the bytes
        os.close(fd)
        return None
    try:
        import fcntl
        seals = fcntl.F_SEAL_SEAL | fcntl.F_SEAL_SHRINK | fcntl.F_SEAL_GROW | fcntl.F_SEAL_WRITE
        fcntl.fcntl(fd, fcntl.F_ADD_SEALS, seals)
    except (OSError, AttributeError, ImportError):   # unsealed bytes would still be ours alone; sealing is a bonus
        pass
    return fd


def load(image: Image, loader: Callable[[str], _T]) -> _T:
    """``loader(path)`` (``ctypes.CDLL`` or ``casadi.external``) on a file that holds exactly ``image.data``.

    The check and the load see the same bytes, with no window in which the cached file could change between
    them: the bytes checked in memory are what is mapped.  On Linux they go into a sealed ``memfd`` (nothing,
    not even this process, can change them after that), reached through a symbolic link
    ``.load.<pid>.<n>.<name>`` in the cache folder (a path ending in the library's suffix, which
    ``casadi.external`` needs, and unique, because the dynamic loader returns an already-loaded library for a
    name it has seen before); elsewhere, or where the kernel refuses to execute a memfd, a private copy
    under that name.  The link or copy is removed once loaded (the mapping stays)."""
    link = image.path.with_name(f".load.{os.getpid()}.{next(_COUNTER)}.{image.path.name}")
    fd = _memfd(image.data, image.path.name)
    if fd is not None:
        try:
            link.unlink(missing_ok=True)   # this pid's name: left by a dead process that had the pid before
            os.symlink(f"/proc/{os.getpid()}/fd/{fd}", link)
            try:
                return loader(str(link))
            finally:
                link.unlink(missing_ok=True)
        except (OSError, RuntimeError):   # no /proc, or memfds not executable here: a private copy instead
            pass
        finally:
            os.close(fd)
        link = link.with_name(f".load.{os.getpid()}.{next(_COUNTER)}.{image.path.name}")
    link.unlink(missing_ok=True)
    with open(os.open(link, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o700), "wb") as f:
        f.write(image.data)
    try:
        return loader(str(link))
    finally:
        link.unlink(missing_ok=True)


# -- locks --
def _acquire(path: Path, blocking: bool = True) -> int | None:
    """An exclusive ``flock`` on the lock file ``path`` that still names the file locked; None if ``blocking`` is
    False and another process holds it.  A lock got on a file its holder has meanwhile unlinked (see
    :func:`_release`) is no lock: then the path is opened again (a new file, or the next holder's)."""
    import fcntl

    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            os.close(fd)
            return None
        except BaseException:
            os.close(fd)
            raise
        try:
            now = os.stat(path)
        except FileNotFoundError:
            now = None
        mine = os.fstat(fd)
        if now is not None and (now.st_dev, now.st_ino) == (mine.st_dev, mine.st_ino):
            return fd
        os.close(fd)


def _release(path: Path, fd: int) -> None:
    """Unlink the lock file, then release it: a waiter that gets the old file sees it unlinked and retries."""
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass
    finally:
        os.close(fd)


def _has_flock() -> bool:
    try:
        import fcntl  # noqa: F401
    except ImportError:   # Windows: two processes may build one library; the rename keeps it whole
        return False
    return True


@contextlib.contextmanager
def locked(libraries: Sequence[Path]) -> Iterator[None]:
    """Hold the locks of ``libraries`` (``NAME.lock`` beside each), taken in sorted order (no deadlock between
    processes that want overlapping sets), released and removed at the end."""
    held: list[tuple[Path, int]] = []
    try:
        if _has_flock():
            for lib in sorted({Path(p) for p in libraries}):
                path = _lockfile(lib)
                fd = _acquire(path)
                assert fd is not None
                held.append((path, fd))
        yield
    finally:
        for path, fd in reversed(held):
            _release(path, fd)


@contextlib.contextmanager
def _try_locked(library: Path) -> Iterator[bool]:
    """The library's lock if nobody holds it (True), else False at once (someone is building or removing it)."""
    if not _has_flock():
        yield True
        return
    path = _lockfile(library)
    fd = _acquire(path, blocking=False)
    try:
        yield fd is not None
    finally:
        if fd is not None:
            _release(path, fd)


# -- size, pruning, clearing --
@dataclass
class _Entry:
    path: Path
    inode: tuple[int, int]
    size: int
    used: int            # ns: the record's mtime (the last load), else the library's


def _scan(directory: Path) -> tuple[list[_Entry], dict[tuple[int, int], int], int]:
    """The libraries (regular files), the number of their names per inode, and the bytes: each inode once,
    plus the records."""
    libs, links, total, seen = [], {}, 0, set()
    try:
        names = os.listdir(directory)
    except (FileNotFoundError, NotADirectoryError):
        return [], {}, 0
    for name in names:
        if not _is_name(name, ".so"):
            continue
        path = directory / name
        try:
            st = os.lstat(path)
        except FileNotFoundError:
            continue
        if not stat.S_ISREG(st.st_mode):
            continue
        inode = (st.st_dev, st.st_ino)
        used = st.st_mtime_ns
        try:
            rst = os.stat(_record(path))
            used, total = rst.st_mtime_ns, total + rst.st_size
        except FileNotFoundError:
            pass
        libs.append(_Entry(path, inode, st.st_size, used))
        links[inode] = links.get(inode, 0) + 1
        if inode not in seen:
            seen.add(inode)
            total += st.st_size
    return libs, links, total


def usage(directory: Path | None = None) -> dict[str, int]:
    """``{"libraries": names, "files": distinct library files, "bytes": ...}``: hard links counted once; the
    bytes are the libraries' and their records'."""
    libs, links, total = _scan(cache_dir() if directory is None else Path(directory))
    return {"libraries": len(libs), "files": len(links), "bytes": total}


def _remove(lib: Path) -> None:
    _record(lib).unlink(missing_ok=True)
    lib.unlink(missing_ok=True)


def _sweep_leftovers(directory: Path) -> int:
    """Remove what killed processes left: lock files nobody holds, records without a library, and ``*.tmp``
    files, ``batch_*`` units and ``.load.*`` links older than :data:`STALE_SECONDS` (younger ones may be a live
    compile's or load's, here or on another host sharing the folder).  Returns how many went."""
    removed = 0
    now = time.time()
    try:
        names = os.listdir(directory)
    except (FileNotFoundError, NotADirectoryError):
        return 0
    for name in names:
        path = directory / name
        if _is_name(name, ".lock"):
            with _try_locked(path.with_suffix(".so")) as mine:
                removed += bool(mine)   # got it: nobody was waiting on it, and it is unlinked as it is released
        elif _is_name(name, ".json"):
            if not path.with_suffix(".so").exists():
                with _try_locked(path.with_suffix(".so")) as mine:   # not while a build of it is under way
                    if mine and not path.with_suffix(".so").exists():
                        path.unlink(missing_ok=True)
                        removed += 1
        elif name.endswith(".tmp") or name.startswith(("batch_", ".load.")):
            with contextlib.suppress(FileNotFoundError):
                if now - os.lstat(path).st_mtime > STALE_SECONDS:
                    os.unlink(path)
                    removed += 1
    return removed


def prune(max_mb: float | None = None, directory: Path | None = None) -> dict[str, int]:
    """Bound the cache: remove the least recently loaded libraries (with their records) until the bytes are
    within ``max_mb`` (default :func:`max_bytes`), and what killed processes left behind.

    A hard-linked library frees its bytes only with its last name.  A library whose lock another process
    holds (it is being built or checked) is left.  Returns ``{"removed": libraries, "bytes": after,
    "max_bytes": bound, "leftovers": files}``."""
    directory = check_dir(directory)
    bound = max_bytes() if max_mb is None else int(parse_max_mb(max_mb, "max_mb") * _MB)
    libs, links, total = _scan(directory)
    removed = 0
    if total > bound:
        for e in sorted(libs, key=lambda e: e.used):
            if total <= bound:
                break
            with _try_locked(e.path) as mine:
                if not mine:
                    continue
                try:
                    st = os.lstat(e.path)
                except FileNotFoundError:
                    continue
                if (st.st_dev, st.st_ino) != e.inode:   # rebuilt since the scan: it is new, not least recent
                    continue
                rec = _record(e.path)
                with contextlib.suppress(FileNotFoundError):
                    total -= os.stat(rec).st_size
                _remove(e.path)
                removed += 1
                links[e.inode] -= 1
                if links[e.inode] == 0:
                    total -= e.size
    leftovers = _sweep_leftovers(directory)
    return {"removed": removed, "bytes": max(total, 0), "max_bytes": bound, "leftovers": leftovers}


def clear(directory: Path | None = None) -> dict[str, int]:
    """Remove every library and record (and what killed processes left, as :func:`prune` does); a library that
    another process is building at that moment is left (``"busy"``).  Returns ``{"removed": libraries,
    "busy": ..., "leftovers": ...}``."""
    directory = check_dir(directory)
    libs, _, _ = _scan(directory)
    removed = busy = 0
    for e in libs:
        with _try_locked(e.path) as mine:
            if mine:
                _remove(e.path)
                removed += 1
            else:
                busy += 1
    leftovers = _sweep_leftovers(directory)
    return {"removed": removed, "busy": busy, "leftovers": leftovers}


def info(directory: Path | None = None) -> dict[str, Any]:
    """The folder, its libraries and bytes (:func:`usage`), the bound and where it comes from (``max_bytes``,
    ``max_from``), the folder's ``owner_uid`` and ``mode`` and the check (``problem``: None, or why the folder
    is refused)."""
    directory = cache_dir() if directory is None else Path(directory)
    bound, source = _bound()
    out: dict[str, Any] = {"folder": str(directory), "exists": directory.is_dir(), **usage(directory),
                           "max_bytes": bound, "max_from": source, "problem": dir_problem(directory)}
    with contextlib.suppress(OSError):
        st = os.stat(directory)
        out.update(owner_uid=st.st_uid, mode=stat.S_IMODE(st.st_mode))
    return out

