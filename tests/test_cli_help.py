"""`--help` stands alone: no source files named, flags without a value type, and near misses suggested."""

from __future__ import annotations

import re

import pytest
import typer
from typer.testing import CliRunner

from shapo_cli.cli import app, suggest_options

COMMANDS = ("synth", "evaluate", "fit-prior", "export", "train", "optimize", "infer")


def _help(*args: str) -> str:
    res = CliRunner().invoke(app, [*args, "--help"], env={"COLUMNS": "200", "NO_COLOR": "1"})
    assert res.exit_code == 0, res.output
    return res.output


@pytest.mark.parametrize("command", COMMANDS)
def test_help_names_no_source_file_and_no_bool_type(command):
    text = _help(command)
    assert "<bool>" not in text
    assert not re.search(r"\b[\w/]+\.py\b|presets/|refine/config", text), text
    assert "(default" not in text.lower()  # defaults go in [default: ...], not in the prose


def _option_help(command: str, option: str) -> str:
    root = typer.main.get_command(app)
    ctx = root.make_context("shapo", [], resilient_parsing=True)
    (param,) = [p for p in root.get_command(ctx, command).params if option in p.opts]
    return param.help


def test_infer_and_optimize_describe_the_same_presets():
    from shapo_cli.refine.config import MODES, PRESETS

    for command in ("infer", "optimize"):
        text = _option_help(command, "--preset")
        for name in PRESETS:
            assert f"{name} (" in text, (command, name)
    assert all(m in _option_help("optimize", "--mode") for m in MODES)


def test_export_help_says_when_out_is_required():
    assert "Required, except with --list" in _option_help("export", "--out")
    assert "Required, except with --list" in " ".join(_help("export").replace("│", " ").split())


def test_unknown_option_suggests_only_near_ones():
    runner = CliRunner()
    res = runner.invoke(app, ["infer", "--bogus"])
    assert res.exit_code == 2
    assert "No such option: --bogus" in res.output and "Possible options" not in res.output
    res = runner.invoke(app, ["infer", "--resum"])
    assert "--resume" in res.output and "--out" not in res.output.split("No such option")[1]
    assert suggest_options("--presett", ["--preset", "--prior", "--out"]) == ["--preset"]
    assert suggest_options("--verson", ["--version", "--help"]) == ["--version"]
    assert suggest_options("--bogus", ["--out", "--iou", "--json"]) == []


def test_every_option_help_has_text():
    root = typer.main.get_command(app)
    ctx = root.make_context("shapo", [], resilient_parsing=True)
    for name in root.list_commands(ctx):
        cmd = root.get_command(ctx, name)
        for p in cmd.params:
            if p.param_type_name == "option":
                assert p.help, (name, p.opts)
