"""The yolopose command line: help without torch, presets and defaults from their one definition."""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys

import pytest

from yolopose.cli import build_parser
from yolopose.config import PRESETS
from yolopose.engine.options import EVAL_SCORE_THRESHOLD, EvalOptions, PretrainOptions, TrainOptions

OPTIONS = {"train": TrainOptions, "eval": EvalOptions, "pretrain-backbone": PretrainOptions}
FLAG_FIELDS = {"lr_drop": "lr_drop_fraction", "clip": "clip_max_norm"}  # flags named otherwise than their field


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


def test_help_does_not_import_torch():
    """``yolopose --help`` and ``yolopose <command> --help`` for every command, in a fresh interpreter."""
    probe = """
import contextlib, io, sys
from yolopose.cli import main
commands = sys.argv[1:]
for argv in ([], *([c] for c in commands)):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        try:
            main([*argv, "--help"])
        except SystemExit as stop:
            assert stop.code == 0, (argv, stop.code)
    assert "usage: yolopose" in out.getvalue(), argv
print(sorted(m for m in sys.modules if m == "torch" or m.startswith("torch.")))
"""
    commands = sorted(_subparsers())
    run = subprocess.run([sys.executable, "-c", probe, *commands], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "[]"


def test_train_help_lists_every_preset():
    parser = _subparsers()["train"]
    (config,) = [a for a in parser._actions if a.dest == "config"]
    assert f"preset ({', '.join(PRESETS)})" in config.help
    assert f"preset ({', '.join(PRESETS)})" in " ".join(parser.description.split())


@pytest.mark.parametrize("command", sorted(_subparsers()))
def test_every_default_is_printed_at_most_once(command):
    parser = _subparsers()[command]
    formatter = parser._get_formatter()
    for action in parser._actions:
        text = formatter._expand_help(action) if action.help else ""
        assert text.count("default") <= 1, (action.dest, text)
        assert "(default: None)" not in text and "(default: False)" not in text and "(default: [])" not in text


@pytest.mark.parametrize("command", sorted(OPTIONS))
def test_flag_defaults_are_the_options_defaults(command):
    fields = {f.name: f for f in dataclasses.fields(OPTIONS[command])}
    checked = 0
    for action in _subparsers()[command]._actions:
        name = FLAG_FIELDS.get(action.dest, action.dest)
        if name in fields and fields[name].default is not dataclasses.MISSING and action.default is not None:
            assert action.default == fields[name].default, name
            checked += 1
    assert checked >= 5


def test_eval_keeps_every_detection_by_default():
    assert EvalOptions.__dataclass_fields__["score_threshold"].default == EVAL_SCORE_THRESHOLD == 0.0
    args = build_parser().parse_args(["eval", "--data", "d", "--checkpoint", "c"])
    assert args.score_threshold == EVAL_SCORE_THRESHOLD
