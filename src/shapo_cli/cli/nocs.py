"""`shapo nocs-poses`: write the published NOCS folders' ground truth as pose JSONs once (io/nocs_labels.py)."""

from __future__ import annotations

from pathlib import Path

import typer


def nocs_poses_cmd(
    data: Path = typer.Argument(..., help="A NOCS-layout folder (e.g. data/CAMERA/train, data/Real/test)."),
    obj_models: Path | None = typer.Option(
        None, "--obj-models", help="The release's obj_models folder (default: the one beside DATA)."
    ),
    overwrite: bool = typer.Option(False, "--overwrite", help="Rewrite existing _poses.json files too."),
    no_labels: bool = typer.Option(
        False, "--no-labels", help="Ignore _label.pkl files: derive every pose from the NOCS maps."
    ),
) -> None:
    """Write <frame>_poses.json beside every frame from its object-deformnet label or its NOCS map (atomically)."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    from shapo_cli.io.nocs_labels import GroundTruthReader, write_ground_truth_poses

    console = Console(stderr=True)
    reader = GroundTruthReader(obj_models, use_labels=not no_labels)
    with Progress(BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), console=console) as bar:
        task = bar.add_task("frames", total=None)
        summary = write_ground_truth_poses(
            data, reader, overwrite, lambda k, n: bar.update(task, completed=k, total=n)
        )
    console.print(
        f"{summary.written} pose files written, {summary.existing} already there, {summary.skipped} frames skipped"
    )
    for line in summary.warnings.lines():
        console.print(f"warning: {line}")


def register(app: typer.Typer) -> None:
    app.command("nocs-poses")(nocs_poses_cmd)
