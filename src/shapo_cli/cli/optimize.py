"""`shapo optimize`: refine initial per-object estimates of one RGB-D frame against its depth and colour."""

from __future__ import annotations

from pathlib import Path

import typer

from shapo_cli.cli.runtime_options import precision_option, verbose_option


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
    prior: Path | None = typer.Option(
        None, "--prior", help="Prior database (.pt).", show_default="the shipped prior"
    ),
    preset: str = typer.Option(
        "hybrid",
        "--preset",
        help="Refinement preset: hybrid (SDF + free space + octree Chamfer, then a fast finishing stage) | fast "
        "(SDF + free space only) | infer (`shapo infer`'s: hybrid with a stronger shape-code prior, no "
        "finishing stage, the detector's size kept) | paper (octree Chamfer every iteration, 200 iterations). "
        "The same presets as `shapo infer --preset`.",
    ),
    config: Path | None = typer.Option(
        None,
        "--config",
        help="YAML mapping of refinement options over the preset; its keys are those of the "
        "refine_config.yaml this command writes.",
    ),
    mode: str | None = typer.Option(
        None,
        "--mode",
        help="Loss formulation: hybrid | fast | paper (what the presets of those names use).",
        show_default="the preset's",
    ),
    extractor: str | None = typer.Option(
        None,
        "--extractor",
        help="Surface extraction of the hybrid and paper modes: octree | dense.",
        show_default="the preset's: octree",
    ),
    lod: str | None = typer.Option(
        None,
        "--lod",
        help="Octree levels START-END of the hybrid and paper modes, e.g. 3-6.",
        show_default="the preset's",
    ),
    iterations: int | None = typer.Option(
        None,
        "--iterations",
        "-n",
        help="Iteration budget of the main run (before any finishing stage).",
        show_default="the preset's",
    ),
    fine_tune_texture: bool | None = typer.Option(
        None,
        "--fine-tune-texture/--no-fine-tune-texture",
        help="Also adapt the texture network (appendix B).",
        show_default="the preset's: off",
    ),
    depth: Path | None = typer.Option(
        None, "--depth", help="Depth image of a user capture (FRAME is its colour)."
    ),
    intrinsics: Path | None = typer.Option(
        None, "--intrinsics", help="Intrinsics file (YAML/JSON/3x3 txt).", show_default="the init JSON's"
    ),
    depth_scale: float | None = typer.Option(
        None, "--depth-scale", help="Depth units to metres.", show_default="0.001 for a 16-bit PNG"
    ),
    meshes: bool = typer.Option(
        False, "--meshes/--no-meshes", help="Also write the refined textured meshes."
    ),
    mesh_frame: str = typer.Option(
        "camera", "--mesh-frame", help="camera (metres) | canonical (NOCS frame)."
    ),
    threads: int | None = typer.Option(
        None, "--threads", help="Torch CPU threads.", show_default="all cores"
    ),
    device: str = typer.Option(
        "cpu", "--device", help="Device of the refinement and meshing: cpu | cuda[:N]."
    ),
    precision: str = precision_option(),
    verbose: bool = verbose_option(),
) -> None:
    """Refine shape and appearance codes, rotation, translation and scale of every object (ShAPO §3.5)."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from shapo_cli.errors import ShapoError
    from shapo_cli.infer.outputs import POSES_NAME
    from shapo_cli.refine.config import load_refine_config
    from shapo_cli.refine.run import optimize_files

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
    )
    from shapo_cli.runtime import make_runtime

    runtime = make_runtime(device, threads, precision)
    console = Console(stderr=True)
    if verbose:
        console.print(f"runtime: {runtime.describe()}")
    with Progress(
        TextColumn("[bold]optimize[/] {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("loss {task.fields[loss]}"),
        TimeElapsedColumn(),
        console=console,
    ) as bar:
        total = cfg.schedule.iterations + cfg.finish_budget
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
            runtime=runtime,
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
