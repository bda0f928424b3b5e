"""`shapo nocs-poses`: write the published NOCS folders' ground truth as pose JSONs once (io/nocs_labels.py)."""

from __future__ import annotations

from pathlib import Path

import typer


def nocs_poses_cmd(
    data: list[Path] = typer.Argument(
        ..., help="NOCS-layout folders (e.g. data/CAMERA/train, or some of its scene folders)."
    ),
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
    written = existing = skipped = 0
    with Progress(BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), console=console) as bar:
        for folder in data:
            task = bar.add_task(str(folder), total=None)
            summary = write_ground_truth_poses(
                folder, reader, overwrite, lambda k, n, t=task: bar.update(t, completed=k, total=n)
            )
            written, existing, skipped = (
                written + summary.written,
                existing + summary.existing,
                skipped + summary.skipped,
            )
    console.print(f"{written} pose files written, {existing} already there, {skipped} frames skipped")
    for line in reader.warnings.lines():
        console.print(f"warning: {line}")


def register(app: typer.Typer) -> None:
    app.command("nocs-poses")(nocs_poses_cmd)
