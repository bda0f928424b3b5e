"""The `shapo` command line: a thin typer layer; each subcommand lives in its own module of this package.

Only this package touches typer. Every command parses options, builds a config and calls a stage function that
the tests call directly. Every error a user can cause ends as one line ``error: FILE: what is wrong`` on stderr
and exit code 1, no traceback (``shapo --debug COMMAND`` shows it): a ShapoError, an OSError (a read-only or
full output folder), input nested too deeply to parse (RecursionError), memory exhausted.
"""

from __future__ import annotations

import difflib
import importlib
import os
import sys

import typer
import typer.core

from shapo_cli.errors import ShapoError

try:  # typer >= 0.20 carries its own copy of click
    from typer._click.exceptions import NoSuchOption
except ImportError:  # pragma: no cover - older typer on top of click
    from click.exceptions import NoSuchOption

#: How close an unknown option must be to a real one (difflib ratio, leading dashes ignored) to be suggested.
SUGGEST_CUTOFF = 0.6


def suggest_options(name: str, options: list[str], cutoff: float = SUGGEST_CUTOFF) -> list[str]:
    """The real options nearest to an unknown ``name`` (``--bogus``), best first; empty when none is close.

    Click compares with the dashes, so any two long options share two characters and ``--bogus`` came out as
    ``--out``; here the names are compared without them.
    """
    bare = {o.lstrip("-"): o for o in options if o.startswith("--")}
    return [bare[m] for m in difflib.get_close_matches(name.lstrip("-"), list(bare), n=3, cutoff=cutoff)]


def _with_suggestions(exc: NoSuchOption) -> NoSuchOption:
    ctx = exc.ctx
    params = ctx.command.get_params(ctx) if ctx is not None else []
    opts = [o for p in params for o in (*p.opts, *p.secondary_opts)]
    exc.possibilities = suggest_options(exc.option_name, opts)
    return exc


class _Group(typer.core.TyperGroup):
    """The root command: an unknown option anywhere suggests only the real options near it."""

    def parse_args(self, ctx, args: list[str]) -> list[str]:
        try:
            return super().parse_args(ctx, args)
        except NoSuchOption as exc:
            raise _with_suggestions(exc) from None

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except NoSuchOption as exc:
            raise _with_suggestions(exc) from None


def _display_type(self, ctx) -> str | None:
    # A value-less flag (--resume, --refine/--no-refine) takes no value: show no "<bool>" beside it.
    if self.is_flag or self.count:
        return None
    return _typer_display_type(self, ctx)


_typer_display_type = getattr(typer.core.TyperOption, "display_type_rich", None)
if _typer_display_type is not None:  # typer versions that print a type beside every option
    typer.core.TyperOption.display_type_rich = _display_type

app = typer.Typer(
    name="shapo",
    cls=_Group,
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


_DEBUG = {"on": False}


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", help="Print the version and exit.", is_eager=True, callback=_print_version
    ),
    debug: bool = typer.Option(
        False, "--debug", help="On an error, show the Python traceback as well as the one-line message."
    ),
    max_image_pixels: float | None = typer.Option(
        None,
        "--max-image-pixels",
        help="Largest image (width x height) any input may declare; default 1e8 (env SHAPO_MAX_IMAGE_PIXELS).",
    ),
    max_input_bytes: float | None = typer.Option(
        None,
        "--max-input-bytes",
        help="Largest input file read into memory, bytes; default 2^30 (env SHAPO_MAX_INPUT_BYTES).",
    ),
    allow_outside_paths: bool = typer.Option(
        False,
        "--allow-outside-paths",
        help="Let files named inside input files (mask.file, mesh textures) lie outside the naming file's folder.",
    ),
) -> None:
    """shapo: one RGB-D capture in; every object's textured mesh, 6D pose and metric size out."""
    from shapo_cli.io import limits

    _DEBUG["on"] = debug or _DEBUG["on"]
    # environment variables, so that worker processes inherit them
    for env, value in (
        (limits.ENV_MAX_IMAGE_PIXELS, max_image_pixels),
        (limits.ENV_MAX_INPUT_BYTES, max_input_bytes),
    ):
        if value is not None:
            if not value > 0:
                raise ShapoError(
                    f"{env.replace('SHAPO_', '--').replace('_', '-').lower()}: expected a positive number"
                )
            os.environ[env] = str(int(value))
    if allow_outside_paths:
        os.environ[limits.ENV_ALLOW_OUTSIDE_PATHS] = "1"


# One module per subcommand; each defines `register(app)` and imports its stage lazily, so `shapo --help`
# stays fast.
_COMMAND_MODULES = ("synth", "evaluate", "prior", "train", "optimize", "infer", "nocs")

for _name in _COMMAND_MODULES:
    importlib.import_module(f"shapo_cli.cli.{_name}").register(app)


def error_line(exc: BaseException) -> str | None:
    """The one-line message for an error a user can cause; None for anything else (a bug)."""
    if isinstance(exc, ShapoError):
        return str(exc)
    if isinstance(exc, OSError):
        what = exc.strerror or str(exc) or type(exc).__name__
        name = exc.filename if exc.filename is not None else None
        if name is not None and exc.filename2 is not None:
            return f"{os.fsdecode(name)} -> {os.fsdecode(exc.filename2)}: {what}"
        return f"{os.fsdecode(name)}: {what}" if name is not None else what
    if isinstance(exc, RecursionError):
        return "an input is nested too deeply to read (RecursionError)"
    if isinstance(exc, MemoryError):
        return "out of memory (an input too large for this machine?)"
    return None


def main() -> None:
    """Console-script entry point: errors become one line on stderr and exit code 1 (``--debug``: traceback)."""
    _DEBUG["on"] = os.environ.get("SHAPO_DEBUG", "").strip() not in ("", "0")
    try:
        app()
    except Exception as exc:  # typer/click handle --help, usage errors and Ctrl-C themselves
        if _DEBUG["on"]:
            raise
        line = error_line(exc)
        if line is None:
            line = f"internal error: {type(exc).__name__}: {exc} (run shapo --debug ... for the traceback)"
        print(f"error: {' '.join(line.split())}", file=sys.stderr)
        sys.exit(1)
    except KeyboardInterrupt:  # Ctrl-C outside a stage that handles it (a batch stops cleanly by itself)
        print("interrupted", file=sys.stderr)
        sys.exit(130)
