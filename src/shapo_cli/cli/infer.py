"""`shapo infer`: the whole pipeline on one RGB-D capture or a folder of them (batch, resumable, shardable)."""

from __future__ import annotations

from pathlib import Path

import typer

from shapo_cli.cli.runtime_options import precision_option, verbose_option
from shapo_cli.errors import ShapoError


def infer(
    input_path: Path = typer.Argument(
        ...,
        metavar="INPUT",
        help="Colour image (with --depth), NOCS frame prefix (…/0000), or a folder of captures.",
    ),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder: OUT/<frame_id>/poses.json, meshes, …"),
    depth: Path | None = typer.Option(
        None, "--depth", help="Depth image of a single capture (INPUT = colour)."
    ),
    intrinsics: Path | None = typer.Option(
        None, "--intrinsics", help="Camera file (YAML/JSON fx fy cx cy width height, or a 3x3 txt)."
    ),
    depth_scale: float | None = typer.Option(
        None,
        "--depth-scale",
        help="Depth units to metres.",
        show_default="0.001 for a 16-bit PNG, 1 for .npy/.exr",
    ),
    prior: Path | None = typer.Option(
        None, "--prior", help="Prior database (.pt).", show_default="the shipped prior"
    ),
    detector: Path | None = typer.Option(
        None, "--detector", help="Detector weights (.pt).", show_default="the shipped detector"
    ),
    refine: bool = typer.Option(True, "--refine/--no-refine", help="Test-time refinement after detection."),
    fit_scores: bool = typer.Option(
        False,
        "--fit-scores/--no-fit-scores",
        help="With --no-refine: multiply each estimate's score by its fit to the depth at its pose (the check that "
        "scores refined estimates, always on for them; about 65 ms per object), so that estimates off their "
        "depth rank last.",
    ),
    preset: str = typer.Option(
        "infer",
        "--preset",
        help="Refinement preset: infer (hybrid tuned for detector starts: stronger shape-code prior, no finishing "
        "stage, the detector's size kept) | hybrid (SDF + free space + octree Chamfer, then a fast finishing "
        "stage) | fast (SDF + free space only) | paper (octree Chamfer every iteration). The same presets as `shapo optimize --preset`.",
    ),
    refine_config: Path | None = typer.Option(
        None,
        "--refine-config",
        help="YAML mapping of refinement options over the preset; its keys are those of the "
        "refine_config.yaml that `shapo optimize` writes.",
    ),
    iters: int | None = typer.Option(
        None,
        "--iters",
        help="Refinement iteration budget of the main run (before any finishing stage).",
        show_default="the preset's; infer: 40",
    ),
    lod: str | None = typer.Option(
        None,
        "--lod",
        help="Octree levels START-END of the refinement, e.g. 3-5.",
        show_default="the preset's; infer: 3-5",
    ),
    formats: str | None = typer.Option(
        None,
        "--format",
        help="Comma list of json, glb, ply, obj, scene, overlay, mask, or all.",
        show_default="all but obj",
    ),
    mesh_resolution: int = typer.Option(
        64, "--mesh-resolution", help="Marching-cubes cells per axis (>= 8)."
    ),
    points: bool = typer.Option(True, "--points/--no-points", help="Observed point cloud in scene.glb."),
    min_score: float = typer.Option(0.0, "--min-score", help="Drop detections scoring below this."),
    upright: str = typer.Option(
        "plane",
        "--upright",
        help="Objects stand on one support plane: snap their up axes to the plane fitted to the depth (plane), "
        "to the objects' consensus (objects), or not (off).",
    ),
    mug_handle: bool = typer.Option(
        True, "--mug-handle/--no-mug-handle", help="Turn upright mugs to face the handle seen in their depth."
    ),
    handle_half_thickness: float = typer.Option(
        0.0,
        "--handle-half-thickness",
        help="Move the mean of a mug's seen handle points this far (canonical units, bbox diagonal 1) away from "
        "the camera's side, back onto the handle's mid-plane: the camera sees the handle's near face. 0.0125 "
        "suits thick handles such as the procedural mugs'; 0: not moved.",
    ),
    handle_circle: str = typer.Option(
        "seen",
        "--handle-circle",
        help="How a mug's body circle is fitted before its handle is read: seen (the algebraic or the geometric "
        "fit, whichever hides fewer of the seen points behind its near wall) or algebraic (that fit alone).",
    ),
    settle: bool = typer.Option(
        True,
        "--settle/--no-settle",
        help="After refinement, grow a box whose bottom floats more than 1 cm above the table around its mask "
        "down onto it, its top kept (the refinement fits the seen surface; a hidden bottom stays unknown).",
    ),
    handle_agreement: bool = typer.Option(
        True,
        "--handle-agreement/--no-handle-agreement",
        help="After refinement, score a mug lower where its refined shape would put its handle more than 6° "
        "from where its heading does (the heading read off the handle is then less often right).",
    ),
    size_check: bool = typer.Option(
        True,
        "--size-check/--no-size-check",
        help="Give a detection whose box has proportions no object of its class has (a camera twice as tall as "
        "wide) its most probable class that has them.",
    ),
    closed_top: bool = typer.Option(
        True,
        "--closed-top/--no-closed-top",
        help="Make an upright mug a can where its depth shows a lid near its axis (a mug is open at the top).",
    ),
    box_faces: bool = typer.Option(
        True,
        "--box-faces/--no-box-faces",
        help="Turn upright cameras and laptops so that the flat faces seen in their depth lie on their axes.",
    ),
    flip_average: bool | None = typer.Option(
        None,
        "--flip-average/--no-flip-average",
        help="Also run the detector network on the mirrored frame and average the two (the network runs twice).",
        show_default="the detector's own choice (on for the shipped one)",
    ),
    resume: bool = typer.Option(False, "--resume", help="Skip frames whose outputs are complete."),
    workers: int = typer.Option(1, "--workers", "-j", help="Frames processed in parallel (processes)."),
    shard: str | None = typer.Option(
        None, "--shard", help="K/N: process only shard K (0-based) of N.", show_default="every frame"
    ),
    device: str = typer.Option(
        "cpu", "--device", help="Device of detection, refinement and meshing: cpu | cuda[:N]."
    ),
    threads: int | None = typer.Option(
        None,
        "--threads",
        help="Torch CPU threads per process.",
        show_default="all cores for one process, an equal share per worker",
    ),
    precision: str = precision_option(),
    verbose: bool = verbose_option(),
) -> None:
    """Textured mesh, 6D pose and metric size of every object in RGB-D capture(s)."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )
    from rich.table import Table

    from shapo_cli.infer.batch import EngineSpec, InferOptions, find_captures, parse_shard, run_batch
    from shapo_cli.infer.outputs import parse_formats
    from shapo_cli.infer.scene_priors import ScenePriorConfig, check_upright_mode
    from shapo_cli.refine.config import load_refine_config

    start_lod = end_lod = None
    if lod is not None:
        try:
            start_lod, end_lod = (int(x) for x in lod.split("-", 1))
        except ValueError:
            raise ShapoError(f"--lod {lod!r}: expected START-END, e.g. 3-5") from None
    if workers < 1:
        raise ShapoError(f"--workers {workers}: must be >= 1")
    check_upright_mode(upright, "--upright")
    from shapo_cli.runtime import make_runtime

    runtime = make_runtime(
        device, threads, precision, workers
    )  # checks --precision, warns where bf16 is slow
    cfg = load_refine_config(refine_config, preset, start_lod=start_lod, end_lod=end_lod, iterations=iters)
    fmt = parse_formats(formats)
    shard_kn = parse_shard(shard)
    captures = find_captures(input_path, depth, intrinsics)
    spec = EngineSpec(
        detector=str(detector) if detector else None,
        prior=str(prior) if prior else None,
        refine=cfg,
        device=device,
        threads=threads,
        min_score=min_score,
        scene_priors=ScenePriorConfig(
            upright=upright,
            box_faces=box_faces,
            mug_handle=mug_handle,
            handle_half_thickness=handle_half_thickness,
            handle_circle=handle_circle,
            settle=settle,
            handle_agreement=handle_agreement,
            closed_top=closed_top,
            size_check=size_check,
        ),
        precision=precision,
        flip_average=flip_average,
    )
    opts = InferOptions(refine, iters, fmt, points, mesh_resolution, depth_scale, fit_scores)
    console = Console(stderr=True)
    if verbose:
        console.print(
            f"runtime: {runtime.describe()}" + (f" per worker, {workers} workers" if workers > 1 else "")
        )
    with Progress(
        TextColumn("[bold]infer[/]"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("frames  {task.fields[rate]} objects/s  {task.fields[failed]} failed"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=console,
    ) as bar:
        task = bar.add_task("infer", total=None, rate="-", failed=0)
        state = {"objects": 0, "failed": 0}

        def start(n: int, skipped: int) -> None:
            bar.update(task, total=n)
            if skipped:
                console.print(f"resume: {skipped} frames already complete, skipped")

        def frame_done(rec: dict) -> None:
            import time

            state.setdefault("t0", time.perf_counter())
            if rec["status"] == "ok":
                state["objects"] += rec["objects"]
            else:
                state["failed"] += 1
                console.print(f"[red]failed[/] {rec['frame']}: {rec['reason']}")
            elapsed = bar.tasks[0].elapsed or 1e-9
            bar.update(task, advance=1, rate=f"{state['objects'] / elapsed:.2f}", failed=state["failed"])

        def warn(msg: str) -> None:
            console.print(f"[yellow]warning[/] {msg}")

        summary = run_batch(
            captures,
            out,
            spec,
            opts,
            resume,
            workers,
            shard_kn,
            on_start=start,
            on_frame=frame_done,
            on_warning=warn,
        )
    d = summary.to_dict()
    table = Table(title=f"shapo infer -> {out} (median s per frame)")
    for col in ("frames", "ok", "failed", "skipped", "objects", "total", "detect", "refine", "mesh"):
        table.add_column(col, justify="right", no_wrap=True)
    med = d["median_s"]

    def f(v):
        return "-" if v is None else f"{v:.2f}"

    table.add_row(
        str(d["frames_total"]),
        str(d["frames_done"]),
        str(d["frames_failed"]),
        str(d["frames_skipped"]),
        str(d["objects"]),
        f(med["total_s"]),
        f(med["detect_s"]),
        f(med["refine_s"]),
        f(med["mesh_s"]),
    )
    console.print(table)
    if d["objects_per_category"]:
        console.print("objects: " + ", ".join(f"{k} {v}" for k, v in d["objects_per_category"].items()))
    for rec in summary.done[:1] if len(summary.done) == 1 else []:
        console.print(f"outputs: {Path(rec['output']).parent}")
    console.print(f"summary: {summary.summary_path}")
    left = len(summary.abandoned) + summary.not_started
    if summary.interrupted:
        import signal

        console.print(
            f"interrupted by {summary.interrupted}: {d['frames_done']} frames done, {left} left "
            f"(rerun with --resume to finish)"
        )
        raise typer.Exit(128 + int(signal.Signals[summary.interrupted]))
    if summary.stopped:
        raise ShapoError(
            f"{summary.stopped}: stopped with {d['frames_done']} frames done and {left} left "
            "(free space, then rerun with --resume)"
        )
    if summary.failed:
        raise ShapoError(
            f"{len(summary.failed)} of {d['frames_total']} frames failed; see {summary.errors_path}"
        )
    if summary.write_failures:
        raise ShapoError(f"{len(summary.write_failures)} run files not written: {summary.write_failures[0]}")


def register(app: typer.Typer) -> None:
    app.command("infer")(infer)
