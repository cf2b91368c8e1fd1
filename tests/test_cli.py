"""The nsb-gym console script: help, version, clean errors (issue 15, item 5)."""

from __future__ import annotations

import pytest

import nsb_gym
from nsb_gym.cli import main


def test_bare_command_prints_help(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: nsb-gym") and "demo" in out and "--version" in out


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"nsb-gym {nsb_gym.__version__}"


def test_demo_bad_variant_lists_the_choices(capsys):
    with pytest.raises(SystemExit) as e:
        main(["demo", "rigid_formation", "--variant", "nope"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice 'nope' for rigid_formation" in err
    assert "open, static_obstacles, dynamic_obstacle, hard, drift" in err
