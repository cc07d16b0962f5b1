"""Command-line argument helpers shared by every CLI: one-line usage errors, the command's name, ``--out``.

Standard library only, so that the independent checker (:mod:`verify.check`) can use them without importing
any of the producer's modules.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

__all__ = ["OneLineParser", "command_name", "writable_dir"]


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr and exit code 2 (no usage block).

    ``--help`` prints the description as written (plain text, line breaks kept) and every option.
    """

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:
        print(f"error: {message}", file=sys.stderr)
        raise SystemExit(2)


def command_name(module: str, script: str) -> str:
    """How the running command was called: the installed script ``script`` or ``python -m module``."""
    return script if Path(sys.argv[0]).name == script else f"python -m {module}"


def writable_dir(text: str) -> Path:
    """argparse ``type`` of ``--out``: a folder that can be created and written, checked before any computation.

    Refused (one line, exit 2 through :class:`OneLineParser`): ``''``, a path that exists and is not a folder, a
    dangling symbolic link, a path below a file, and a folder where a file cannot be created (read-only file
    system, /proc, no permission). The check creates the missing folders and a temporary file and removes them
    again, so that a refusal or a later bad input leaves nothing behind; the real writing creates them anew.
    """
    if not text:
        raise argparse.ArgumentTypeError("'' is an empty path: name a folder")
    path = Path(text)
    missing = []
    cur = path
    while not os.path.lexists(cur):
        missing.append(cur)
        if cur.parent == cur:
            break
        cur = cur.parent
    if os.path.islink(cur) and not cur.exists():
        raise argparse.ArgumentTypeError(f"{text}: {cur} is a dangling symbolic link")
    if os.path.lexists(cur) and not cur.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: {cur} exists and is not a folder")
    created: list[Path] = []
    try:
        for folder in reversed(missing):
            folder.mkdir()
            created.append(folder)
        fd, probe = tempfile.mkstemp(prefix=".smc-write-test-", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"{text}: cannot write there: {exc.strerror or exc}") from None
    finally:
        for folder in reversed(created):
            try:
                folder.rmdir()
            except OSError:
                pass  # someone else wrote into it meanwhile: leave it
    return path
