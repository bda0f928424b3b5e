"""The `shapo` command line: a thin typer layer; each subcommand lives in its own module of this package.

Only this package touches typer. Every command parses options, builds a config and calls a stage function that
the tests call directly; a ShapoError becomes a one-line message on stderr and exit code 1.
"""

from __future__ import annotations

import importlib
import sys

import typer

from shapo_cli.errors import ShapoError

app = typer.Typer(
    name="shapo",
    help="Textured 3D meshes, 6D pose and metric size of every object in an RGB-D capture (ShAPO, on a CPU).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _print_version(value: bool) -> None:
    if value:
        from shapo_cli import __version__

        print(__version__)
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", help="Print the version and exit.", is_eager=True, callback=_print_version
    ),
) -> None:
    """shapo: one RGB-D capture in; every object's textured mesh, 6D pose and metric size out."""


# One module per subcommand; each defines `register(app)` and imports its stage lazily, so `shapo --help`
# stays fast.
_COMMAND_MODULES = ("synth", "evaluate", "prior", "train", "optimize", "infer")

for _name in _COMMAND_MODULES:
    importlib.import_module(f"shapo_cli.cli.{_name}").register(app)


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except ShapoError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(1)
    except KeyboardInterrupt:  # Ctrl-C outside a stage that handles it (a batch stops cleanly by itself)
        print("interrupted", file=sys.stderr)
        sys.exit(130)
