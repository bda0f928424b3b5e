"""Options every compute command shares: where it runs and in which precision (``shapo_cli.runtime``)."""

from __future__ import annotations

import typer

PRECISION_HELP = "Numeric precision: auto (bf16 only on CPUs with native bfloat16, AMX/AVX512-BF16; fp32 elsewhere) | fp32 | bf16."


def precision_option() -> typer.models.OptionInfo:
    return typer.Option("auto", "--precision", help=PRECISION_HELP, show_default=True)


def verbose_option() -> typer.models.OptionInfo:
    return typer.Option(
        False, "--verbose", "-v", help="Print the runtime (CPU, precision, threads) on stderr."
    )
