"""The SITL time shim (harness/fc_sitl/timeshim.c) on a small program of ours (tests/data/timeshim_probe.c):
time moves only when the harness raises the target, by the main thread's sleeps; no SITL binary needed."""

from __future__ import annotations

import shutil
import subprocess
import threading
import time
from pathlib import Path

import pytest

from harness.fc_sitl.timeshim import EPOCH_NS, TimePage, build_shim

PROBE = Path(__file__).parent / "data" / "timeshim_probe.c"
pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler (cc)")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    d = tmp_path_factory.mktemp("shim")
    probe = d / "probe"
    subprocess.run(["cc", "-O1", "-o", str(probe), str(PROBE), "-lpthread"], check=True)
    return build_shim(d), probe


class Lines:
    def __init__(self, proc: subprocess.Popen) -> None:
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self._t.start()

    def _read(self, proc):
        for line in proc.stdout:
            self.lines.append(line.strip())

    def wait_for(self, prefix: str, n: int = 1, timeout: float = 10.0) -> list[str]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            got = [x for x in self.lines if x.startswith(prefix)]
            if len(got) >= n:
                return got
            time.sleep(0.005)
        raise AssertionError(f"no {n} x {prefix!r} in {self.lines}")


def values(lines: list[str]) -> list[int]:
    return [int(x.split()[1]) for x in lines]


def test_build_is_cached(built, tmp_path):
    lib, _ = built
    assert build_shim(lib.parent) == lib  # same source, same file: not rebuilt


def test_time_advances_only_when_stepped(built):
    lib, probe = built
    page = TimePage()
    try:
        env = {"PATH": "/usr/bin:/bin", **page.env(lib), "FLYHIL_SITL_PORTS": "0,0,0"}
        proc = subprocess.Popen([str(probe), "10"], stdout=subprocess.PIPE, text=True, env=env)
        out = Lines(proc)
        page.wait("attached", 1)
        page.wait("parks", 1)  # the first 50 us sleep reaches the target 0 and parks
        assert out.wait_for("port")[0] != "port 9003"  # the shim moved the SITL's state port (0: any free one)
        # The other thread slept 30 ms of wall time: no virtual time passed.
        assert values(out.wait_for("other")) == [0]
        assert values(out.wait_for("start")) == [0]
        time.sleep(0.2)  # wall time passes, virtual time does not
        assert page.now_ns == 0 and not [x for x in out.lines if x.startswith("tick")]
        page.target_ns = 200_000
        page.wait("parks", 2)
        assert page.now_ns == 200_000
        # The parked sleep ended at 0 (tick 0); three 50 us sleeps, then the fourth reaches 200 us and parks.
        assert values(out.wait_for("tick", 4)) == [0, 50_000, 100_000, 150_000]
        time.sleep(0.1)
        assert len(out.wait_for("tick")) == 4  # parked at 200 us until the target moves again
        page.target_ns = 10_000_000
        out.wait_for("done")
        assert proc.wait(10) == 0
        assert values(out.wait_for("tick", 10)) == [50_000 * k for k in range(10)]
        assert values(out.wait_for("usleep")) == [1_450_000]
        sec, usec = map(int, out.wait_for("tod")[0].split()[1:])
        assert sec * 10**9 + usec * 1000 == EPOCH_NS + 1_450_000
        assert page["parks"] == 2 and page.now_ns == 1_450_000
    finally:
        page.close()


def test_without_the_page_time_is_real(built):
    lib, probe = built
    t0 = time.monotonic_ns()
    r = subprocess.run([str(probe), "3"], capture_output=True, text=True, env={"LD_PRELOAD": str(lib),
                       "FLYHIL_SITL_PORTS": "0,0,0"}, timeout=10)  # fmt: skip
    assert r.returncode == 0
    lines = r.stdout.splitlines()
    ticks = values([x for x in lines if x.startswith("tick")])
    start = values([x for x in lines if x.startswith("start")])[0]
    # Real monotonic time: after our t0, and the other thread's 30 ms sleep counted.
    assert start >= t0 and ticks == sorted(ticks) and ticks[0] > start
    other = values([x for x in lines if x.startswith("other")])[0]
    assert other - t0 >= 30_000_000
