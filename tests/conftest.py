"""Fixtures shared by the test modules."""

from __future__ import annotations

import importlib.util

import pytest

from crowdtrack import cli


@pytest.fixture
def run_cli(monkeypatch, capsys):
    """``crowdtrack.cli.main`` in this process: ``run(*argv)`` -> ``(code, stdout,
    stderr)`` (subcommands of modules not present are left out)."""
    present = tuple(m for m in cli._COMMAND_MODULES if importlib.util.find_spec(m) is not None)
    monkeypatch.setattr(cli, "_COMMAND_MODULES", present)

    def run(*argv):
        code = cli.main([str(a) for a in argv])
        out, err = capsys.readouterr()
        return code, out, err

    return run
