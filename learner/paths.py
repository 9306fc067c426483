"""Where the data folders (airframes/, scenarios/) are, from a checkout or from an installed copy; and the
atomic write that every file the project saves goes through.

Shared by both sides: the drone reads its sensor layout from airframes/ too.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

_CHECKOUT = Path(__file__).resolve().parent.parent
CONFIG_DIR = Path(__file__).resolve().parent / "configs"  # drone.toml, presets.toml


def data_dir(name: str) -> Path:
    """The folder `name` ("airframes" or "scenarios").

    Looked for in $FLYHIL_DATA, then beside the package (a checkout or an editable install), then under
    <prefix>/share/flyhil (a wheel install, see pyproject's data-files).
    """
    candidates = []
    if env := os.environ.get("FLYHIL_DATA"):
        candidates.append(Path(env) / name)
    candidates += [_CHECKOUT / name, Path(sys.prefix) / "share" / "flyhil" / name]
    for path in candidates:
        if path.is_dir():
            return path
    raise FileNotFoundError(f"no {name}/ folder found; looked in: {', '.join(map(str, candidates))}")


def atomic_write(path: Path, write) -> None:
    """`write(fh)` into a temporary file beside `path`, synced, then renamed over it: a crash or kill -9
    leaves the old file or the new one, never half of either."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
