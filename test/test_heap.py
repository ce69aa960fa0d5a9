"""The heap tuning of node processes: freed image-sized buffers are reused instead of faulted in again."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mvpose_ros.ros.heap import HEAP_ENV

REPO = Path(__file__).resolve().parents[1]

# 50 sets of 4 cameras: allocate and touch four 3 MB buffers (image messages), then free them; print
# the minor page faults.
CHILD = """
import json, resource, sys
from mvpose_ros.ros.heap import keep_freed_memory
tuned = keep_freed_memory()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(50):
    images = [bytearray(3_000_000) for _ in range(4)]  # calloc'ed: the zeroing touches every page
    del images
print(json.dumps({"tuned": tuned, "faults": resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before}))
"""


def page_faults(env: dict) -> dict:
    done = subprocess.run([sys.executable, "-c", CHILD], env=env, cwd=REPO, capture_output=True, text=True,
                          timeout=180, check=True)
    return json.loads(done.stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_freed_image_buffers_are_reused_without_page_faults():
    default = page_faults(dict(os.environ, **{HEAP_ENV: "system"}))
    tuned = page_faults({k: v for k, v in os.environ.items() if k != HEAP_ENV})
    assert default["tuned"] is False and tuned["tuned"] is True
    # Untuned, glibc gives the freed 12 MB back to the kernel (it is over its trim threshold), and every
    # set faults its 4 x ~730 pages of 4 KiB in again.
    assert default["faults"] > 50 * 4 * 500
    # Tuned, the first set's buffers are faulted in once and then reused.
    assert tuned["faults"] < default["faults"] / 10
