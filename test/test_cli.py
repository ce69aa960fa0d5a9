"""The `mvpose` CLI: help lists every registered subcommand; errors are one line, not tracebacks."""

import subprocess
import sys

from mvpose_ros.cli import SUBCOMMAND_MODULES, build_parser, main


def test_help_lists_every_subcommand(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    parser = build_parser()
    choices = parser._subparsers._group_actions[0].choices
    assert len(choices) == len(SUBCOMMAND_MODULES)
    for name in choices:
        assert name in out


def test_cli_runs_as_a_module():
    result = subprocess.run([sys.executable, "-m", "mvpose_ros.cli", "--help"], capture_output=True, text=True)
    assert result.returncode == 0
    assert "usage: mvpose" in result.stdout


def test_unknown_subcommand_fails_cleanly():
    result = subprocess.run([sys.executable, "-m", "mvpose_ros.cli", "no-such-command"],
                            capture_output=True, text=True)
    assert result.returncode != 0
    assert "Traceback" not in result.stderr


def test_unexpected_exception_is_one_line(monkeypatch, capsys):
    import mvpose_ros.cli.calib as calib

    def broken(args):
        raise RuntimeError("boom")

    monkeypatch.setattr(calib, "run", broken)
    monkeypatch.delenv("MVPOSE_DEBUG", raising=False)
    assert main(["calib", "show", "nothing.yaml"]) == 1
    err = capsys.readouterr().err
    assert "mvpose calib: internal error: RuntimeError: boom" in err and "Traceback" not in err
