"""core.pose3d.kernel_warmup in fresh processes with an empty numba cache (numba reads NUMBA_CACHE_DIR at import):
the child compiles while this process asks for nothing, the switch loads (numba's stats: no misses); a child
that dies leaves the process to compile the kernels itself, saying so.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("numba", reason="numba is not installed")

REPO = Path(__file__).resolve().parents[1]

_SCRIPT = """
import json, sys, time
from mvpose_ros.core.pose3d import compiled
from mvpose_ros.core.pose3d.kernel_warmup import KernelWarmup

lines = []
warmup = KernelWarmup(lines.append)
warmup.start()
held = {"state": warmup.state, "ready": compiled.ready(), "asked": list(compiled._wanted),
        "cached": compiled.cached()}
if sys.argv[1] == "kill":
    warmup.child.kill()
deadline = time.monotonic() + 600
while not warmup.poll() and time.monotonic() < deadline:
    time.sleep(0.05)
print(json.dumps({"held": held, "after": warmup.summary(), "ready": compiled.ready(), "cached": compiled.cached(),
                  "report": warmup.child_report, "lines": lines}))
"""


def _run(tmp_path: Path, mode: str) -> dict:
    cache = tmp_path / "numba_cache"
    cache.mkdir()
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    out = subprocess.run([sys.executable, "-c", _SCRIPT, mode], env=env, cwd=REPO, capture_output=True, text=True,
                         timeout=900)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_child_compiles_into_the_cache_and_the_switch_loads(tmp_path):
    result = _run(tmp_path, "wait")
    held = result["held"]
    # while the child compiles: not cached, not ready, and nothing asked of this process's compiler
    assert held == {"state": "compiling", "ready": False, "asked": [], "cached": False}, result
    after = result["after"]
    assert after["state"] == "compiled" and after["switch_s"] is not None, result
    assert after["hits"] > 0 and after["misses"] == 0, result  # loaded from the cache, not compiled again
    assert result["ready"] and result["cached"], result
    assert result["report"]["ok"] and result["report"]["saved"] and result["report"]["misses"] > 0, result
    assert any("compiling them in process" in line for line in result["lines"]), result


def test_a_child_that_dies_leaves_the_compile_to_the_process(tmp_path):
    result = _run(tmp_path, "kill")
    after = result["after"]
    assert after["state"] == "compiled" and after["misses"] > 0, result  # compiled here, as before
    assert result["ready"], result
    assert any("the compiling process failed" in line for line in result["lines"]), result
