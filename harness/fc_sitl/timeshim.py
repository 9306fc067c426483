"""The harness side of the time shim (timeshim.c): build it, and the shared page that clocks the SITL.

The shim is compiled at run time with the system C compiler (`cc`, or $CC) into a cache folder
($FLYHIL_CACHE, else $XDG_CACHE_HOME/flyhil, else ~/.cache/flyhil), named by the source's hash; nothing
compiled is committed. The page is a 4096-byte file the SITL maps through the shim: 64-bit words, see WORDS.
"""

from __future__ import annotations

import contextlib
import hashlib
import mmap
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

SOURCE = Path(__file__).with_name("timeshim.c")
MAGIC = 0x53544C4948594C46  # "FLYHILTS"
# The page's words, in order (timeshim.c's enum).
WORDS = ("magic", "version", "now", "target", "parks", "udp_done", "tcp_done", "tcp_selects", "select_cap_us",
         "main_sleeps", "pid", "epoch_ns", "attached")  # fmt: skip
W = {name: i for i, name in enumerate(WORDS)}
EPOCH_NS = 1_500_000_000 * 10**9  # CLOCK_REALTIME reads this plus the virtual time (a fixed date: repeatable)


def cache_dir() -> Path:
    root = os.environ.get("FLYHIL_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "flyhil"
    )
    return Path(root)


def build_shim(out_dir: Path | None = None) -> Path:
    """The shim's shared library, compiled once per source version. Raises RuntimeError naming the compiler's
    complaint, or that there is no C compiler."""
    source = SOURCE.read_bytes()
    digest = hashlib.sha256(source).hexdigest()[:16]
    out = (out_dir or cache_dir()) / f"libflyhil_timeshim-{digest}.so"
    if out.exists():
        return out
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise RuntimeError("the SITL time shim needs a C compiler (cc or gcc; apt-get install build-essential)")
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
    os.close(fd)
    try:
        r = subprocess.run([cc, "-shared", "-fPIC", "-O2", "-o", tmp, str(SOURCE), "-ldl"],
                           capture_output=True, text=True)  # fmt: skip
        if r.returncode != 0:
            raise RuntimeError(f"building the SITL time shim failed: {r.stderr.strip()[-800:]}")
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


class TimePage:
    """The page that clocks a shimmed process: `target_ns` lets its main thread run up to that time."""

    def __init__(self, directory: str | os.PathLike | None = None, select_cap_us: int = 200) -> None:
        shm = "/dev/shm" if os.path.isdir("/dev/shm") else None
        fd, path = tempfile.mkstemp(prefix="flyhil-time-", dir=directory or shm)
        os.ftruncate(fd, 4096)
        self.path = path
        self._map = mmap.mmap(fd, 4096)
        os.close(fd)
        self._w = memoryview(self._map).cast("Q")
        self._w[W["select_cap_us"]] = select_cap_us
        self._w[W["epoch_ns"]] = EPOCH_NS
        self._w[W["magic"]] = MAGIC
        self._w[W["version"]] = 1

    def env(self, library: Path) -> dict[str, str]:
        """The environment a child needs to run on this page."""
        pre = os.environ.get("LD_PRELOAD")
        return {"LD_PRELOAD": f"{library}{':' + pre if pre else ''}", "FLYHIL_TIMESHIM": self.path}

    def __getitem__(self, name: str) -> int:
        return self._w[W[name]]

    def set(self, name: str, value: int) -> None:
        self._w[W[name]] = value

    @property
    def now_ns(self) -> int:
        return self._w[W["now"]]

    @property
    def target_ns(self) -> int:
        return self._w[W["target"]]

    @target_ns.setter
    def target_ns(self, value: int) -> None:
        self._w[W["target"]] = value

    def wait(self, name: str, at_least: int, timeout_s: float = 10.0, alive=None) -> None:
        """Until word `name` reaches `at_least` (spinning, then sleeping briefly). TimeoutError after
        `timeout_s` of wall time; `alive()` returning False (the child died) raises ChildProcessError."""
        w, i = self._w, W[name]
        if w[i] >= at_least:
            return
        for _ in range(200):
            if w[i] >= at_least:
                return
        deadline = time.monotonic() + timeout_s
        spins = 0
        while w[i] < at_least:
            spins += 1
            time.sleep(0 if spins < 2000 else 20e-6)
            if spins % 512 == 0:
                if alive is not None and not alive():
                    raise ChildProcessError(f"the shimmed process exited while the harness waited for {name}")
                if time.monotonic() > deadline:
                    raise TimeoutError(f"time shim: {name} stayed at {w[i]} < {at_least} for {timeout_s} s")

    def close(self) -> None:
        self._w.release()
        self._map.close()
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
