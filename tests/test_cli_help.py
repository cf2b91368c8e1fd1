"""Every CLI option has help text and shows its default at most once (issue 15, item 5)."""

import argparse
import re

import pytest

from nsb_gym import cli
from nsb_gym._help import HelpFormatter


def _parsers():
    from nsb_gym.training.evaluate import build_parser as eval_parser
    from nsb_gym.training.ppo import build_parser as train_parser

    out = {"train": train_parser(), "evaluate": eval_parser()}
    captured = {}
    real = argparse.ArgumentParser.parse_args

    def grab(self, args=None, namespace=None):  # capture cli.main's parser, parse nothing
        captured["main"] = self
        raise SystemExit(0)

    argparse.ArgumentParser.parse_args = grab
    try:
        with pytest.raises(SystemExit):
            cli.main(["demo", "rigid_formation"])
    finally:
        argparse.ArgumentParser.parse_args = real
    main = captured["main"]
    sub = next(a for a in main._actions if isinstance(a, argparse._SubParsersAction))
    for name in ("demo", "compare", "record"):
        out[name] = sub.choices[name]
    return out


@pytest.mark.parametrize("name", ["train", "evaluate", "demo", "compare", "record"])
def test_every_option_has_help_and_one_default(name):
    parser = _parsers()[name]
    assert parser.formatter_class is HelpFormatter
    text = parser.format_help()
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        assert action.help, f"{name}: {action.option_strings or action.dest} has no help"
    for block in re.split(r"\n  (?=-)", text):
        assert block.lower().count("default") <= 1, f"{name}: a default shown twice in {block!r}"


def test_formatter_shows_zero_but_not_none():
    ap = argparse.ArgumentParser(formatter_class=HelpFormatter)
    ap.add_argument("--seed", type=int, default=0, help="a seed")
    ap.add_argument("--out", default=None, help="a folder")
    ap.add_argument("--flag", action="store_true", help="a flag")
    ap.add_argument("--n", type=int, default=3, help="n (default: three)")
    text = " ".join(ap.format_help().split())
    assert "a seed (default: 0)" in text
    assert "a folder (default" not in text and "a flag (default" not in text
    assert "(default: three)" in text and "(default: 3)" not in text


def test_demo_names_its_files_by_the_variant_run(tmp_path):
    pytest.importorskip("imageio")
    from nsb_gym.demo import demo

    import nsb_gym.demo as demo_mod

    real = demo_mod.run_expert
    # a 2 s episode: the file name, not the run, is under test
    demo_mod_run = lambda *a, **k: real(*a, duration=2.0, **k)  # noqa: E731
    demo_mod.run_expert = demo_mod_run
    try:
        res = demo("move_to_goal", out=str(tmp_path), method="nsb")
    finally:
        demo_mod.run_expert = real
    assert res["gif"].endswith("move_to_goal_thesis_nsb.gif")
