"""Options the compute commands share: where they run, in which precision (``shapo_cli.runtime``), how often
the training commands checkpoint."""

from __future__ import annotations

import typer

from shapo_cli.errors import ShapoError

PRECISION_HELP = "Numeric precision: auto (bf16 only on CPUs with native bfloat16, AMX/AVX512-BF16; fp32 elsewhere) | fp32 | bf16."


def precision_option() -> typer.models.OptionInfo:
    return typer.Option("auto", "--precision", help=PRECISION_HELP, show_default=True)


def verbose_option() -> typer.models.OptionInfo:
    return typer.Option(
        False, "--verbose", "-v", help="Print the runtime (CPU, precision, threads) on stderr."
    )


def checkpoint_minutes_option() -> typer.models.OptionInfo:
    return typer.Option(
        None,
        "--checkpoint-minutes",
        help="Save the resumable checkpoint at least this often, besides every checkpoint_every steps "
        "(0: by steps only).",
        show_default="3",
    )


def checkpoint_seconds(minutes: float | None) -> float | None:
    """``--checkpoint-minutes`` as the configs' ``checkpoint_seconds`` (None: the config's own)."""
    if minutes is None:
        return None
    if not minutes >= 0:
        raise ShapoError(f"--checkpoint-minutes {minutes}: must be >= 0")
    return 60.0 * minutes
