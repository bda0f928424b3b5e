"""The documentation agrees with the program: docs/cli.md is what the CLI says, option for option."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import typer

from shapo_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]


def _generator():
    spec = importlib.util.spec_from_file_location("gen_cli_docs", ROOT / "scripts" / "gen_cli_docs.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _documented_options(text: str) -> dict[str, set[str]]:
    """``{command: {--option, ...}}`` from the option tables of docs/cli.md."""
    out: dict[str, set[str]] = {}
    command = None
    for line in text.splitlines():
        m = re.match(r"## `shapo ?([\w-]*)`", line)
        if m:
            command = m.group(1)
            out[command] = set()
        elif command is not None and line.startswith("| `-"):
            out[command] |= set(re.findall(r"`(--[\w-]+)`", line.split("|")[1]))
    return out


def _cli_options() -> dict[str, set[str]]:
    root = typer.main.get_command(app)
    ctx = root.make_context("shapo", [], resilient_parsing=True)
    out = {"": {o for p in root.get_params(ctx) for o in (*p.opts, *p.secondary_opts) if o.startswith("--")}}
    for name in root.list_commands(ctx):
        cmd = root.get_command(ctx, name)
        sub = cmd.make_context(name, [], parent=ctx, resilient_parsing=True)
        out[name] = {
            o for p in cmd.get_params(sub) for o in (*p.opts, *p.secondary_opts) if o.startswith("--")
        }
    return out


def test_cli_md_is_what_the_generator_writes():
    text = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    assert text == _generator().generate(), "docs/cli.md is out of date: run python scripts/gen_cli_docs.py"


def test_every_documented_option_exists_and_every_option_is_documented():
    documented = _documented_options((ROOT / "docs" / "cli.md").read_text(encoding="utf-8"))
    real = _cli_options()
    assert set(documented) == set(real)
    for command, options in real.items():
        assert documented[command] == options, (command, documented[command] ^ options)
    assert "--preset" in real["infer"] and "--out" in real["export"]
