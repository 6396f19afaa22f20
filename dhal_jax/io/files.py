"""Output files: atomic writes (a file appears whole or not at all), checking that an output
path can be written before the work that fills it, and reading back an appended JSON-lines
log that a kill may have cut."""

import contextlib
import json
import os
import uuid
from pathlib import Path

from dhal_jax.config_utils import ConfigError


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path`` (same suffix); rename it to ``path`` on success.

    On an exception the temporary file is removed and ``path`` is left untouched; an OSError
    (a full disk, a folder that cannot be written) is raised again naming ``path``.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp{path.suffix}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        yield tmp
        os.replace(tmp, path)
    except OSError as err:
        raise OSError(err.errno, f"cannot write {path}: {err.strerror or err}") from None
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text_atomic(path, text: str) -> None:
    """Write ``text`` to ``path`` through ``atomic_path``."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def check_writable(path, folder: bool = False) -> None:
    """ConfigError unless ``path`` (a file, or a ``folder``) can be written: where it exists
    it must be of that kind, and the folder it goes in (its nearest existing ancestor) one
    this process may write in. Writes nothing."""
    path = Path(path)
    if path.exists() and path.is_dir() != folder:
        raise ConfigError(f"{path} is a {'file' if folder else 'folder'}, not a {'folder' if folder else 'file'}")
    where = path if folder and path.exists() else path.parent
    while not where.exists() and where != where.parent:    # missing folders are made on writing
        where = where.parent
    if not where.is_dir():
        raise ConfigError(f"cannot write under {where}: it is a file, not a folder")
    if not os.access(where, os.W_OK | os.X_OK):
        raise ConfigError(f"cannot write in {where}: permission denied")


def json_lines(path) -> list:
    """``(line, value)`` of each line of ``path`` that is whole JSON: a line a kill cut short
    (the last one of an appended log) is skipped."""
    out = []
    for line in Path(path).read_text().splitlines():
        try:
            out.append((line, json.loads(line)))
        except json.JSONDecodeError:
            continue
    return out
