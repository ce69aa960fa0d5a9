"""How many CPU threads torch's operators use in a process that runs a network (fusion_node, ``mvpose eval`` /
``run`` / ``live`` / ``adapt``).

torch starts one OpenMP worker per core, and idle workers spin-wait for the next parallel region. On a host
whose cores other processes hold (the other nodes of the graph, other jobs), the workers and the spinning
take the CPU the forward needs. One network set (4 views x 128 px, shipped checkpoint) on the shared 2-core
host, medians over 3 alternated rounds (bench/results/torch_threads.json): at its own load (1-min load 3.5-5.5)
133 ms with torch's default (2 threads) and 47 ms with one (x2.9); with 2 more busy processes (load 5.4-8.5)
1975 ms and 149 ms (x13). One thread is the default; a machine with cores to spare for the network can raise
it. ``OMP_WAIT_POLICY=PASSIVE`` (read when torch is imported) gave the default count about the same gain
(42 ms, 143 ms) but nothing on top of one thread, which has no workers to wait; it is not set, as it would
have to be set in the environment of every process before torch loads.
"""

from __future__ import annotations

from mvpose_ros.errors import MvposeError

__all__ = ["DEFAULT_TORCH_THREADS", "set_torch_threads", "check_torch_threads"]

#: torch intra-op threads of the processes that run a network (bench/results/torch_threads.json).
DEFAULT_TORCH_THREADS = 1


def check_torch_threads(count: object, name: str = "torch_threads") -> int:
    """``count`` as a thread count >= 1; MvposeError naming ``name`` otherwise."""
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise MvposeError(f"{name} must be an integer >= 1, got {count!r}")
    return count


def set_torch_threads(count: int, name: str = "torch_threads") -> int:
    """Set torch's intra-op thread count for this process (importing torch); returns the previous count."""
    count = check_torch_threads(count, name)
    import torch

    previous = torch.get_num_threads()
    if previous != count:
        torch.set_num_threads(count)
    return previous
