"""Files written whole: a reader sees the old content or the new, never half of it."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any


def replace_text(path: Path, text: str) -> Path:
    """
    Write ``text`` to ``path`` at once: into a file beside it, then renamed over it.

    The temporary file's name carries the process id, so processes writing one path at the
    same time (the design cache) do not share it; it is removed if the write fails.  Raises
    OSError.
    """
    path = Path(path)
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise
    return path


def replace_json(path: Path, data: Any, indent: int = 1) -> Path:
    """Write ``data`` as JSON to ``path`` at once (:func:`replace_text`)."""
    return replace_text(path, json.dumps(data, indent=indent))
