"""torch's CPU threads: fusion_node's / rpsm_node's ``torch_threads`` parameter and ``--torch-threads`` of the
commands that run a network. Each check that sets threads runs in a fresh interpreter (the count is global)."""

import subprocess
import sys
from pathlib import Path

import pytest

from mvpose_ros.cli import build_parser, main
from mvpose_ros.core.cpu_threads import DEFAULT_TORCH_THREADS, check_torch_threads
from mvpose_ros.errors import MvposeError

REPO = Path(__file__).resolve().parents[1]


def run_python(code: str) -> str:
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=REPO)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip().splitlines()[-1]


@pytest.mark.parametrize("threads", [None, 2])
def test_fusion_node_sets_torch_threads_for_its_process(threads):
    """With epipolar fusion (torch) on the ground-truth source: the parameter, or its default, is set."""
    pytest.importorskip("rclpy", reason="rclpy is not installed")
    extra = "" if threads is None else f", Parameter('torch_threads', value={threads})"
    code = f"""
import os, rclpy, torch
from rclpy.parameter import Parameter
from mvpose_ros.ros.nodes.fusion_node import FusionNode
torch.set_num_threads(3)
context = rclpy.Context()
rclpy.init(context=context, domain_id=180 + os.getpid() % 40)
params = [Parameter('source', value='ground_truth'), Parameter('epipolar', value='sum'){extra}]
node = FusionNode(context=context, parameter_overrides=params)
print(torch.get_num_threads())
node.destroy_node()
rclpy.shutdown(context=context)
"""
    assert int(run_python(code)) == (threads or DEFAULT_TORCH_THREADS)


def test_torch_threads_parameter_is_checked_and_reaches_the_rpsm_config():
    pytest.importorskip("rclpy", reason="rclpy is not installed")
    from mvpose_ros.ros.graph import node_overrides
    from mvpose_ros.ros.graph_params import FUSION_PARAMS, RPSM_PARAMS, rpsm_config
    from mvpose_ros.ros.params import validate_all

    with pytest.raises(MvposeError, match="fusion_node: parameter 'torch_threads': 0 is below the minimum 1"):
        node_overrides(None, "fusion_node", {"torch_threads": 0})
    assert validate_all(FUSION_PARAMS, {}, "fusion_node")["torch_threads"] == DEFAULT_TORCH_THREADS
    values = validate_all(RPSM_PARAMS, {"torch_threads": 2}, "rpsm_node")
    assert rpsm_config(values).torch_threads == 2


def test_thread_counts_below_one_are_named_errors():
    assert check_torch_threads(3) == 3
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(MvposeError, match="torch_threads must be an integer >= 1"):
            check_torch_threads(bad)


@pytest.mark.parametrize("command,default", [("eval", DEFAULT_TORCH_THREADS), ("demo", DEFAULT_TORCH_THREADS),
                                             ("adapt", DEFAULT_TORCH_THREADS), ("run", None), ("live", None)])
def test_every_command_that_runs_a_network_has_the_option(command, default):
    parser = build_parser()
    required = {"eval": ["BAG", "--dataset", "h36m"], "demo": [], "adapt": ["--bag", "B", "--out", "O"],
                "run": ["--bag", "B"], "live": ["--rig", "R", "--cameras", "C"]}[command]
    assert parser.parse_args([command, *required]).torch_threads == default
    assert parser.parse_args([command, *required, "--torch-threads", "2"]).torch_threads == 2


def test_adapt_keeps_its_threads_spelling():
    args = build_parser().parse_args(["adapt", "--bag", "B", "--out", "O", "--threads", "2"])
    assert args.torch_threads == 2


@pytest.mark.parametrize("argv", [["run", "--bag", "/nonexistent", "--torch-threads", "0"],
                                  ["eval", "/nonexistent", "--dataset", "h36m", "--source", "network",
                                   "--torch-threads", "0"]])
def test_a_bad_count_is_one_line_naming_the_option(argv, capsys):
    assert main(argv) == 2
    assert "option --torch-threads must be an integer >= 1, got 0" in capsys.readouterr().err


def test_the_option_sets_the_process_threads():
    code = """
import argparse, torch
from mvpose_ros.cli._options import add_torch_threads_option, torch_threads_from_args
parser = argparse.ArgumentParser()
add_torch_threads_option(parser)
torch.set_num_threads(3)
torch_threads_from_args(parser.parse_args([]))
first = torch.get_num_threads()
torch_threads_from_args(parser.parse_args(["--torch-threads", "2"]))
print(first, torch.get_num_threads())
"""
    assert run_python(code) == f"{DEFAULT_TORCH_THREADS} 2"
