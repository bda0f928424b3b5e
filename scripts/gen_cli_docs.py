"""Write docs/cli.md from the `shapo` command tree itself: every command, argument and option with its default.

    python scripts/gen_cli_docs.py            # rewrite docs/cli.md
    python scripts/gen_cli_docs.py --check    # exit 1 when docs/cli.md differs from what the CLI says

``tests/test_docs.py`` runs the check, so an option added, renamed or dropped in ``shapo_cli.cli`` without
regenerating the page fails the suite.
"""

from __future__ import annotations

import argparse
import inspect
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLI_MD = ROOT / "docs" / "cli.md"

HEADER = """# Command reference

Generated from the CLI by `python scripts/gen_cli_docs.py`; do not edit by hand (`tests/test_docs.py` checks
that this page and the CLI agree). `shapo COMMAND --help` prints the same text. Defaults in parentheses are
descriptions rather than literal values: the value then comes from a preset or the input.
"""


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def _names(param) -> str:
    names = ", ".join(f"`{o}`" for o in param.opts)
    if param.secondary_opts:
        names += " / " + ", ".join(f"`{o}`" for o in param.secondary_opts)
    return names


def _value(param, ctx) -> str:
    if getattr(param, "is_flag", False) or getattr(param, "count", False):
        return ""
    metavar = param.metavar
    if metavar is None:
        display = getattr(param, "display_type", None)
        metavar = display(ctx) if display is not None else param.type.name.upper()
    return f"`{metavar}`" if metavar else ""


def _default(param) -> str:
    show = getattr(param, "show_default", None)
    if isinstance(show, str):
        return f"({show})"
    if param.required:
        return "required"
    default = param.default
    if default is None or callable(default):
        return ""
    if getattr(param, "is_flag", False):
        if param.secondary_opts:  # --x/--no-x: name the side that is on by default
            return f"`{(param.opts if default else param.secondary_opts)[0]}`"
        return "off" if not default else "on"
    if isinstance(default, (list, tuple)):
        return ", ".join(f"`{d}`" for d in default) if default else ""
    return f"`{default}`"


def _help(param) -> str:
    return getattr(param, "help", None) or ""


def generate() -> str:
    """The Markdown page, from ``shapo_cli.cli.app``."""
    import typer

    from shapo_cli.cli import app

    root = typer.main.get_command(app)
    ctx = root.make_context("shapo", [], resilient_parsing=True)
    out = [HEADER]
    out.append("## `shapo`\n")
    out.append(inspect.cleandoc(root.help or "") + "\n")
    out.extend(_table(root, ctx))
    out.append("Commands: " + ", ".join(f"[`{n}`](#shapo-{n})" for n in root.list_commands(ctx)) + ".\n")
    for name in root.list_commands(ctx):
        cmd = root.get_command(ctx, name)
        sub = cmd.make_context(name, [], parent=ctx, resilient_parsing=True)
        out.append(f"## `shapo {name}`\n")
        text = inspect.cleandoc(cmd.help or "").replace("\b\n", "")
        out.append(_as_markdown(text) + "\n")
        out.append("```\n" + " ".join(["shapo", name, *cmd.collect_usage_pieces(sub)]) + "\n```\n")
        out.extend(_table(cmd, sub))
    return "\n".join(out).rstrip() + "\n"


def _as_markdown(text: str) -> str:
    """Indented example lines of a help text become a code block; the prose stays prose."""
    lines, block, result = text.splitlines(), [], []
    for line in lines + [""]:
        if line.startswith("  ") and line.strip():
            block.append(line.strip())
            continue
        if block:
            result += ["```", *block, "```"]
            block = []
        result.append(line)
    return "\n".join(result).strip()


def _table(cmd, ctx) -> list[str]:
    params = cmd.get_params(ctx)
    args = [p for p in params if p.param_type_name == "argument"]
    opts = [p for p in params if p.param_type_name == "option"]
    rows = []
    if args:
        rows += ["| argument | value | default | meaning |", "|---|---|---|---|"]
        for p in args:
            label = p.metavar or (p.name or "").upper()
            rows.append(f"| `{label}` | {_value(p, ctx)} | {_default(p)} | {_cell(_help(p))} |")
        rows.append("")
    if opts:
        rows += ["| option | value | default | meaning |", "|---|---|---|---|"]
        for p in opts:
            rows.append(f"| {_names(p)} | {_value(p, ctx)} | {_cell(_default(p))} | {_cell(_help(p))} |")
        rows.append("")
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare instead of writing")
    args = parser.parse_args(argv)
    text = generate()
    if args.check:
        if not CLI_MD.is_file() or CLI_MD.read_text(encoding="utf-8") != text:
            print(f"{CLI_MD}: out of date; run python scripts/gen_cli_docs.py", file=sys.stderr)
            return 1
        return 0
    CLI_MD.parent.mkdir(parents=True, exist_ok=True)
    CLI_MD.write_text(text, encoding="utf-8")
    print(f"wrote {CLI_MD}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
