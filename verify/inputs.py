"""Reading an input file given on the command line: a regular file of bounded size, UTF-8 text.

A path such as ``/dev/zero``, a FIFO or a folder would otherwise make a reader block or fill the memory; a
refusal is :class:`InputFileError`, one line naming the file and why.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

__all__ = ["InputFileError", "read_text", "SPEC_MAX_BYTES", "JSON_MAX_BYTES"]

SPEC_MAX_BYTES = 1 << 20  # 1 MiB: a spec is about 1 kB
JSON_MAX_BYTES = 64 << 20  # 64 MiB: a certificate is about 100 kB, metrics.json of a large sweep a few MB


class InputFileError(ValueError):
    """An input file that cannot be read as text; the message is one line: the file and why."""


def read_text(path: str | Path, max_bytes: int) -> str:
    """The UTF-8 text of the regular file ``path``, at most ``max_bytes`` long."""
    try:
        # stat before open: opening a FIFO for reading would block until someone writes to it
        if not stat.S_ISREG(os.stat(path).st_mode):
            raise InputFileError(f"{path}: not a regular file")
        with open(path, "rb") as fh:
            data = fh.read(max_bytes + 1)  # +1: a file that grew after the stat is still caught
    except InputFileError:
        raise
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if len(data) > max_bytes:
        raise InputFileError(f"{path}: larger than {max_bytes} bytes")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputFileError(f"{path}: not UTF-8 text: {exc.reason} at byte {exc.start}") from None
