"""A node's RPSM kernels without a compile on its serving path: loaded from numba's cache, or compiled by a child.

A cold compile of the kernels costs ~6 s of CPU (``bench/results/rpsm_speed.json``) and, in a thread of the
node, holds the GIL long enough to lose sets. So at start ``KernelWarmup.start`` asks ``compiled.cached``: where
numba's cache holds the kernels it loads them at once (~1 s, before the node subscribes); where it does not, it
holds the kernels (``compiled.hold``: the estimate runs its numpy reference path) and runs
``python -m mvpose_ros.core.pose3d.kernel_warmup`` (same environment, so the same cache folder; ``os.nice``
below the node), which compiles them into the cache and checks they were saved. ``poll`` (the node's timer)
sees the child end, loads the kernels from the cache in the node's own thread (the one pause, timed:
``switch_seconds``; numba's dispatcher stats say whether it loaded or compiled) and the estimate switches to
them. Where nothing can be cached, or the child fails, the node compiles in process as before, saying so.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable

from mvpose_ros.core.pose3d import compiled

__all__ = ["KernelWarmup", "main"]

#: Niceness the compiling child adds to its own: the node's serving keeps the CPU.
CHILD_NICE = 10


class KernelWarmup:
    """The kernel groups ``names`` of one process, from the cache or a child's compile; see the module docstring.

    ``state``: 'numpy' (not started or not used), 'compiling' (a child compiles; the numpy path serves),
    'compiled' (the kernels serve), 'failed' (the numpy path serves for good).
    """

    def __init__(self, log: Callable[[str], None], warn: Callable[[str], None] | None = None,
                 names: tuple[str, ...] = compiled.PRODUCT, wait_s: float = 120.0) -> None:
        self.log, self.warn, self.names, self.wait_s = log, warn or log, tuple(names), wait_s
        self.state = "numpy"
        self.child: subprocess.Popen | None = None
        self.started: float | None = None
        #: Seconds ``compiled.cached`` took at start (numba's import and the cache indexes).
        self.check_seconds = 0.0
        #: Seconds the process waited for the kernels at start (a cache load, or the fallback's compile).
        self.start_seconds = 0.0
        #: Seconds the serving thread blocked at the switch (the cache load after the child), None before it.
        self.switch_seconds: float | None = None
        #: Seconds from ``start`` until the kernels served (None before).
        self.ready_after: float | None = None
        self.child_report: dict | None = None
        self.counts: dict[str, int] = {}

    def start(self) -> None:
        """Load the kernels now where cached; else start the child and hold them (no wait)."""
        self.started = time.perf_counter()
        state = compiled.cached(self.names)
        self.check_seconds = time.perf_counter() - self.started
        if state is None:
            self.warn("RPSM kernels: numba cannot cache here (not importable, or no writable cache folder, "
                     "NUMBA_CACHE_DIR): compiling in this process before serving (several seconds)")
            return self._wait_here("start")
        if state:
            return self._wait_here("start")
        compiled.hold(True)
        self.child = subprocess.Popen([sys.executable, "-m", __name__, *self.names], stdout=subprocess.PIPE,
                                      text=True, env=dict(os.environ))
        self.state = "compiling"
        self.log(f"RPSM kernels not in numba's cache: compiling them in process {self.child.pid} (nice "
                 f"+{CHILD_NICE}); the numpy path serves until they are ready")

    def poll(self) -> bool:
        """Switch to the kernels once the child has ended (True the call it switched); cheap otherwise."""
        if self.child is None or self.child.poll() is None:
            return False
        out, _ = self.child.communicate()
        code, self.child = self.child.returncode, None
        compiled.hold(False)
        try:
            self.child_report = json.loads(out.strip().splitlines()[-1]) if out.strip() else None
        except json.JSONDecodeError:
            self.child_report = None
        if code != 0:
            self.warn(f"RPSM kernels: the compiling process failed (exit {code}, {self.child_report}): compiling in "
                     "this process instead; sets wait meanwhile")
            self._wait_here("switch")
            return True
        self._wait_here("switch")
        if self.counts.get("misses"):
            self.warn(f"RPSM kernels: {self.counts['misses']} signatures compiled again here, not loaded from "
                     f"the cache the child filled ({self.counts})")
        return True

    def _wait_here(self, when: str) -> None:
        begin = time.perf_counter()
        ok = compiled.wait(self.wait_s, self.names)
        seconds = time.perf_counter() - begin
        self.counts = compiled.cache_counts(self.names)
        if when == "start":
            self.start_seconds = seconds
        else:
            self.switch_seconds = seconds
        self.state = "compiled" if ok else "failed"
        self.ready_after = time.perf_counter() - self.started if ok else None
        how = f"{self.counts['hits']} loaded from numba's cache, {self.counts['misses']} compiled"
        self.log(f"RPSM kernels {'ready' if ok else 'unusable: numpy path'} after {seconds:.2f} s at {when} ({how})")

    def summary(self) -> dict:
        """What a node's status reports."""
        return {"state": self.state, "check_s": round(self.check_seconds, 3), "start_s": round(self.start_seconds, 3),
                "switch_s": None if self.switch_seconds is None else round(self.switch_seconds, 3),
                "ready_after_s": None if self.ready_after is None else round(self.ready_after, 3)} | self.counts

    def close(self) -> None:
        """End a child still compiling (its cache files are written whole or not at all) and release the hold."""
        if self.child is not None and self.child.poll() is None:
            self.child.terminate()
            try:
                self.child.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.child.kill()
        self.child = None
        compiled.hold(False)


def main(argv: list[str] | None = None) -> int:
    """The child: compile the groups (argv, default ``PRODUCT``) into the cache at low priority; print one JSON
    line; exit 0 only when every kernel is in the cache afterwards (read back from the index files).
    """
    names = tuple(sys.argv[1:] if argv is None else argv) or compiled.PRODUCT
    try:
        os.nice(CHILD_NICE)
    except OSError:
        pass
    begin = time.perf_counter()
    ok = compiled.wait(600, names)
    saved = compiled.cached(names) if ok else None
    print(json.dumps({"ok": ok, "saved": saved, "seconds": round(time.perf_counter() - begin, 3),
                      "group_cpu_seconds": {k: round(v, 3) for k, v in compiled.group_cpu_seconds.items()}}
                     | compiled.cache_counts(names)), flush=True)
    return 0 if ok and saved else 3


if __name__ == "__main__":
    sys.exit(main())
