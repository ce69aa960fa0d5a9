"""Keep freed image-sized buffers in the process heap instead of returning them to the kernel.

Every 1000x1000 rgb8 image a node takes costs rclpy two fresh 3 MB buffers (the serialized
message, then the Python bytes), and every set's heatmaps and numpy temporaries a few more of
100 KB to 1 MB. glibc serves such sizes with ``mmap`` and unmaps them on free, so each one is
page-faulted in again on first touch (glibc's adaptive threshold does not help: four images freed
together exceed its trim threshold), and in a VM a page fault is expensive. With the thresholds
raised the freed memory is reused: a raw 3 MB subscription here went from 2,162 page faults and
8.7 ms of CPU per message to 0.1 faults and 4.1 ms (``bench/bench_heap.py``,
``bench/results/heap.json``). The cost is a resident set that stays at its high-water mark (free
memory beyond ``TRIM_THRESHOLD`` at the top of the heap is still returned).

``MVPOSE_MALLOC=system`` leaves the allocator alone. Only glibc has these knobs; elsewhere this is a
no-op.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

__all__ = ["HEAP_ENV", "MMAP_THRESHOLD", "TRIM_THRESHOLD", "keep_freed_memory"]

HEAP_ENV = "MVPOSE_MALLOC"
#: Allocations below this come from the heap (glibc's largest allowed value on 64-bit systems).
MMAP_THRESHOLD = 32 * 1024 * 1024
#: Free memory at the top of the heap beyond this is returned to the kernel.
TRIM_THRESHOLD = 64 * 1024 * 1024
_M_TRIM_THRESHOLD = -1  # glibc's mallopt parameter numbers (malloc.h)
_M_MMAP_THRESHOLD = -3


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds for this process; True when they were set.

    Call it once at process start, before the first large allocations (the nodes' ``main`` and
    ``mvpose run`` do).
    """
    if os.environ.get(HEAP_ENV, "").strip().lower() == "system":
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
