"""`shapo synth`: render a synthetic RGB-D dataset with exact ground truth, in the NOCS layout."""

from __future__ import annotations

from pathlib import Path

import typer

from shapo_cli.errors import ShapoError


def _int_range(text: str, what: str) -> tuple[int, int]:
    try:
        if "-" in text:
            lo, hi = text.split("-", 1)
            return int(lo), int(hi)
        return int(text), int(text)
    except ValueError:
        raise ShapoError(f"{what} {text!r}: expected N or MIN-MAX") from None


def synth(
    out: Path = typer.Option(..., "--out", "-o", help="Dataset folder to create."),
    frames: int = typer.Option(16, "--frames", "-n", help="Number of frames to render."),
    seed: int = typer.Option(0, "--seed", help="Scene seed: the same seed gives byte-identical files."),
    split: str = typer.Option(
        "train", "--split", help="train|val|test: object instances are disjoint between splits."
    ),
    objects: str | None = typer.Option(
        None, "--objects", help="Objects per scene, N or MIN-MAX.", show_default="1-8"
    ),
    categories: str | None = typer.Option(
        None, "--categories", help="Comma-separated subset of the six categories.", show_default="all six"
    ),
    meshes: Path | None = typer.Option(
        None, "--meshes", help="Folder of CAD models (CATEGORY/INSTANCE...) to use."
    ),
    meshes_split: bool | None = typer.Option(
        None,
        "--meshes-split/--no-meshes-split",
        help="Split the --meshes models 80/10/10 into train/val/test, or use every model in any split (a "
        "validation set of models).",
    ),
    frames_per_scene: int | None = typer.Option(
        None, "--frames-per-scene", help="Views per object layout.", show_default="4"
    ),
    library: str | None = typer.Option(
        None,
        "--library",
        help="Procedural object library: classic (the objects the shipped weights were trained on) | wide "
        "(real-world sizes, materials, photographic labels and varied lighting; docs/object_library.md).",
        show_default="classic",
    ),
    instances: int | None = typer.Option(
        None,
        "--instances-per-category",
        help="Procedural objects per category in the split's pool.",
        show_default="64",
    ),
    depth_noise: str | None = typer.Option(
        None,
        "--depth-noise",
        help="none (exact) | kinect (axial noise, edge holes, dropout) | stereo (simulated active stereo: "
        "speckle IR pair + semi-global matching).",
        show_default="none",
    ),
    depth_encoding: str | None = typer.Option(
        None,
        "--depth-encoding",
        help="real (uint16 mm) | camera (NOCS CAMERA 3-channel).",
        show_default="real",
    ),
    intrinsics: Path | None = typer.Option(
        None,
        "--intrinsics",
        help="Camera intrinsics file (YAML/JSON/3x3 txt).",
        show_default="REAL275's camera, 640x480",
    ),
    config: Path | None = typer.Option(
        None, "--config", help="YAML file of synth options (CLI options override it)."
    ),
    shadows: bool | None = typer.Option(
        None, "--shadows/--no-shadows", help="Cast shadows.", show_default="on"
    ),
    workers: int = typer.Option(1, "--workers", "-j", help="Parallel worker processes."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output folder."),
    contact_sheet: bool = typer.Option(
        True, "--contact-sheet/--no-contact-sheet", help="Write contact_sheet.png."
    ),
    object_sheets: int = typer.Option(
        0,
        "--object-sheets",
        help="Also write objects_<category>.png: the first N procedural instances of each category's pool, each "
        "alone at its size, with its material.",
    ),
) -> None:
    """Render a synthetic RGB-D dataset (colour, depth, mask, NOCS map, poses) of the six NOCS categories."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from shapo_cli.synth.config import load_synth_config
    from shapo_cli.synth.dataset import CONTACT_SHEET_NAME, MANIFEST_NAME, generate_dataset

    overrides = {
        "objects_per_frame": None if objects is None else _int_range(objects, "--objects"),
        "categories": None
        if categories is None
        else tuple(c.strip() for c in categories.split(",") if c.strip()),
        "meshes": None if meshes is None else str(meshes),
        "meshes_split": meshes_split,
        "frames_per_scene": frames_per_scene,
        "instances_per_category": instances,
        "library": library,
        "depth_noise": depth_noise,
        "depth_encoding": depth_encoding,
        "shadows": shadows,
    }
    if intrinsics is not None:
        from shapo_cli.io.rgbd import read_intrinsics

        overrides["intrinsics"] = read_intrinsics(intrinsics)
    cfg = load_synth_config(config, **overrides)
    console = Console(stderr=True)
    with Progress(
        TextColumn("[bold]synth[/] {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[fps]} frames/s"),
        TimeRemainingColumn(),
        console=console,
        transient=False,
    ) as bar:
        task = bar.add_task(split, total=frames, fps="-")

        def advance(n: int) -> None:
            bar.advance(task, n)
            t = bar.tasks[0]
            if t.elapsed:
                bar.update(task, fps=f"{t.completed / t.elapsed:.1f}")

        manifest = generate_dataset(
            out,
            cfg,
            frames,
            seed=seed,
            split=split,
            workers=workers,
            overwrite=overwrite,
            progress=advance,
            contact_sheet=contact_sheet,
            object_sheets=object_sheets,
        )
    console.print(
        f"wrote {manifest['frames']} frames ({manifest['objects']} objects) to {out} "
        f"at {manifest['frames_per_second']:.1f} frames/s; manifest: {out / MANIFEST_NAME}"
        + (f"; contact sheet: {out / CONTACT_SHEET_NAME}" if contact_sheet else "")
    )


def register(app: typer.Typer) -> None:
    app.command("synth")(synth)
