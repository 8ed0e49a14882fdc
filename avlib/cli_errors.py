"""How the command line turns a user's mistake into one line (docs/method.md M9.1): `error: <what> (<what to do>)`
on stderr, exit code 2; Ctrl-C is exit code 130. Also the checks of output paths made before any work starts, and
the argv fix that lets `--views -10,30` mean `--views=-10,30`.
"""
from __future__ import annotations

import errno
import os
import re
import sys
import uuid
from pathlib import Path
from typing import Sequence

EXIT_USAGE, EXIT_INTERRUPTED = 2, 130
DEBUG_ENV = "AVLIB_DEBUG"
_NEG_VALUE = re.compile(r"^-\.?\d[\d.,;\s\-]*$")  # "-10,30", "-10,30;20,40", "-.5"


class UsageError(ValueError):
    """A bad argument found by the command line itself; the message says what to do."""


def fix_negative_values(argv: Sequence[str]) -> list[str]:
    """`--views -10,30` -> `--views=-10,30` (argparse would read "-10,30" as an unknown option)."""
    out: list[str] = []
    it = iter(range(len(argv)))
    for i in it:
        a = argv[i]
        if a.startswith("--") and "=" not in a and i + 1 < len(argv) and _NEG_VALUE.match(argv[i + 1]):
            out.append(f"{a}={argv[i + 1]}")
            next(it, None)
        else:
            out.append(a)
    return out


TMP_EXTRA = 14  # avlib.files.atomic_write writes ".<name>.<8 hex>.tmp" beside the file first


def _name_max(folder: Path) -> int:
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def _existing_ancestor(path: Path) -> Path:
    p = path
    while True:
        try:
            if p.exists() or p == p.parent:
                return p
        except OSError:  # e.g. a name too long to stat
            pass
        p = p.parent


def _check_path(path: Path, flag: str) -> Path:
    """Names the system accepts, not under a file, and a folder that can be written (a probe file is created and
    removed: permission bits say nothing for root or on a read-only file system). Returns the nearest existing
    folder."""
    anc = _existing_ancestor(path)
    limit = _name_max(anc if anc.is_dir() else anc.parent) - TMP_EXTRA
    for part in path.parts:
        if len(os.fsencode(part)) > limit:
            raise UsageError(f"{flag} {path}: the name {part[:24]}... is {len(os.fsencode(part))} bytes long, more "
                             f"than this file system allows here ({limit}) (choose a shorter name)")
    if anc == path:
        anc = path if path.is_dir() else path.parent
    if anc.exists() and not anc.is_dir():
        raise UsageError(f"{flag} {path}: {anc} is a file, not a folder (choose a path that is not under a file)")
    probe = anc / f".avlib-probe-{os.getpid()}-{uuid.uuid4().hex[:6]}"
    try:
        os.close(os.open(probe, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
        os.unlink(probe)
    except OSError as exc:
        raise UsageError(f"{flag} {path}: cannot write in {anc} ({exc.strerror or exc}; choose a writable "
                         "location)") from None
    return anc


def check_out_file(path: str | Path, flag: str = "--out") -> Path:
    """An output file that can be written: not a folder, not under a file, a name the system accepts, a writable
    folder; else UsageError. Checked before the work starts, so that nothing is computed and then lost."""
    path = Path(path)
    _check_path(path, flag)
    if path.is_dir():
        raise UsageError(f"{flag} {path} is a folder (give a file name, e.g. {path / 'out'}{path.suffix or ''})")
    return path


def check_out_dir(path: str | Path, flag: str = "--out") -> Path:
    """An output folder that exists or can be made and written; else UsageError."""
    path = Path(path)
    _check_path(path, flag)
    if path.exists() and not path.is_dir():
        raise UsageError(f"{flag} {path} is a file, not a folder (give a folder name, e.g. {path}_results)")
    return path


def os_error_line(exc: OSError) -> str:
    """One line for an OSError: which file, what is wrong, what to do."""
    what = exc.strerror or str(exc)
    todo = {errno.EACCES: "permission denied; choose a writable location",
            errno.EROFS: "read-only file system; choose a writable location",
            errno.ENAMETOOLONG: "choose a shorter name",
            errno.ENOSPC: "free some disk space and rerun the same command",
            errno.EISDIR: "give a file name, not a folder",
            errno.ENOTDIR: "a part of the path is a file; choose another path",
            errno.ENOENT: "check the path"}.get(exc.errno or 0, "check the path and rerun")
    return f"cannot use {exc.filename}: {what} ({todo})" if exc.filename is not None else f"{what} ({todo})"


def error_line(exc: BaseException) -> str:
    """The `error: ...` text of an exception raised by a command (without the `error: ` prefix)."""
    if isinstance(exc, OSError) and not type(exc).__module__.startswith("avlib"):
        return os_error_line(exc)
    msg = str(exc).strip().replace("\n", " ") or type(exc).__name__
    if type(exc).__module__.startswith("avlib") or isinstance(exc, (ValueError, UsageError)):
        return msg
    return (f"unexpected {type(exc).__name__}: {msg} (this may be a bug: rerun with {DEBUG_ENV}=1 for the traceback "
            "and report it)")


def print_error(exc: BaseException) -> int:
    """Print the one line for `exc` on stderr and return exit code 2; AVLIB_DEBUG=1 re-raises instead."""
    if os.environ.get(DEBUG_ENV):
        raise exc
    print(f"error: {error_line(exc)}", file=sys.stderr)
    return EXIT_USAGE


def print_interrupted(exc: BaseException) -> int:
    """The line of a Ctrl-C; a bench interruption says how many episodes are saved. Exit code 130."""
    saved, total = getattr(exc, "saved", None), getattr(exc, "total", None)
    if saved is not None and total is not None:
        print(f"interrupted: {saved} of {total} episodes saved, rerun the same command to resume", file=sys.stderr)
    else:
        print("interrupted", file=sys.stderr)
    return EXIT_INTERRUPTED
