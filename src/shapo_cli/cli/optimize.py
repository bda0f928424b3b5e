"""`shapo optimize`: refine initial per-object estimates of one RGB-D frame against its depth and colour."""

from __future__ import annotations

from pathlib import Path

import typer


def optimize(
    frame: Path = typer.Argument(
        ..., help="NOCS-layout frame prefix (…/0000 or …/0000_color.png), or a colour image with --depth."
    ),
    init: Path = typer.Option(
        ..., "--init", help="Initial estimates: a pose JSON (category, pose, size, mask…)."
    ),
    out: Path = typer.Option(
        ..., "--out", "-o", help="Output folder (poses.json, refine_config.yaml, meshes/)."
    ),
    prior: Path | None = typer.Option(None, "--prior", help="Prior database (default: the shipped one)."),
    preset: str = typer.Option(
        "hybrid",
        "--preset",
        help="hybrid (best measured: README) | fast | infer | paper (presets/refine.yaml lists every option).",
    ),
    config: Path | None = typer.Option(
        None, "--config", help="YAML file of refine options (over the preset)."
    ),
    mode: str | None = typer.Option(None, "--mode", help="hybrid | fast | paper (overrides the preset's)."),
    extractor: str | None = typer.Option(None, "--extractor", help="paper mode: octree | dense."),
    lod: str | None = typer.Option(None, "--lod", help="paper mode: START-END octree levels, e.g. 3-6."),
    iterations: int | None = typer.Option(
        None,
        "--iterations",
        "-n",
        help="Iteration budget of the main run (then finish_iterations fast ones).",
    ),
    fine_tune_texture: bool | None = typer.Option(
        None,
        "--fine-tune-texture/--no-fine-tune-texture",
        help="Also adapt the texture network (appendix B).",
    ),
    depth: Path | None = typer.Option(
        None, "--depth", help="Depth image of a user capture (FRAME is its colour)."
    ),
    intrinsics: Path | None = typer.Option(
        None, "--intrinsics", help="Intrinsics file (default: the init JSON's)."
    ),
    depth_scale: float | None = typer.Option(
        None, "--depth-scale", help="Depth units to metres (PNG: 0.001)."
    ),
    meshes: bool = typer.Option(
        False, "--meshes/--no-meshes", help="Also write the refined textured meshes."
    ),
    mesh_frame: str = typer.Option(
        "camera", "--mesh-frame", help="camera (metres) | canonical (NOCS frame)."
    ),
    threads: int | None = typer.Option(None, "--threads", help="Torch CPU threads (default: torch's)."),
) -> None:
    """Refine shape and appearance codes, rotation, translation and scale of every object (ShAPO §3.5)."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from shapo_cli.errors import ShapoError
    from shapo_cli.refine.config import load_refine_config
    from shapo_cli.refine.run import POSES_NAME, optimize_files

    start_lod = end_lod = None
    if lod is not None:
        try:
            start_lod, end_lod = (int(x) for x in lod.split("-", 1))
        except ValueError:
            raise ShapoError(f"--lod {lod!r}: expected START-END, e.g. 3-6") from None
    cfg = load_refine_config(
        config,
        preset,
        mode=mode,
        extractor=extractor,
        start_lod=start_lod,
        end_lod=end_lod,
        iterations=iterations,
        fine_tune_texture=fine_tune_texture,
        threads=threads,
    )
    console = Console(stderr=True)
    with Progress(
        TextColumn("[bold]optimize[/] {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("loss {task.fields[loss]}"),
        TimeElapsedColumn(),
        console=console,
    ) as bar:
        total = cfg.iterations + cfg.finish_budget
        task = bar.add_task(Path(frame).name, total=total, loss="-")

        def step(it: int, loss: float) -> None:
            bar.update(task, completed=it + 1, loss=f"{loss:.3e}")

        poses, result = optimize_files(
            frame,
            init,
            out,
            cfg,
            prior_path=prior,
            depth=depth,
            intrinsics=intrinsics,
            depth_scale=depth_scale,
            meshes=meshes,
            mesh_frame=mesh_frame,
            progress=step,
        )
        bar.update(task, completed=total)
    for obj in poses.objects:
        info = obj.extras.get("refine", {})
        flags = ",".join(info.get("flags", []))
        console.print(
            f"  {obj.instance_id:>3} {obj.category:<7} {info.get('iterations', 0):>4} it  "
            f"loss {info['loss'][-1] if info.get('loss') else float('nan'):.3e}  [{flags}]"
        )
    console.print(
        f"refined {len(poses.objects)} objects in {result.seconds:.2f} s -> {Path(out) / POSES_NAME}"
    )


def register(app: typer.Typer) -> None:
    app.command("optimize")(optimize)
