"""The RPSM kernels of a node that estimates with them: ``core.pose3d.kernel_warmup`` driven by a node timer."""

from __future__ import annotations

from mvpose_ros.core.pose3d.kernel_warmup import KernelWarmup
from mvpose_ros.core.pose3d.pictorial import RpsmConfig
from mvpose_ros.ros.graph_params import COMPILE_WAIT_S

__all__ = ["start_kernels"]

#: How often the node looks whether the compiling child has ended (s).
POLL_PERIOD_S = 0.2


def start_kernels(node, config: RpsmConfig, method: str) -> KernelWarmup:
    """Kernels loaded now where numba's cache holds them, else compiled by a child while the numpy path serves.

    Triangulation and ``compiled=False`` never call them: nothing is started. Call before subscribing.
    """
    logger = node.get_logger()
    warmup = KernelWarmup(logger.info, logger.warning, wait_s=COMPILE_WAIT_S)
    if config.compiled and method != "triangulation":
        warmup.start()
        if warmup.child is not None:  # a child compiles: look for its end until the switch, then stop looking
            def poll() -> None:
                if warmup.poll():
                    node.destroy_timer(timer)

            timer = node.create_timer(POLL_PERIOD_S, poll)
    return warmup
