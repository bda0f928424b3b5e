"""`shapo train`: train the single-shot detector on synth / NOCS-layout folders (also under torchrun)."""

from __future__ import annotations

import shlex
import sys
from dataclasses import replace
from pathlib import Path

import typer

from shapo_cli.cli.runtime_options import checkpoint_minutes_option, checkpoint_seconds, precision_option
from shapo_cli.errors import ShapoError


def _size(text: str | None) -> tuple[int | None, int | None]:
    if text is None:
        return None, None
    try:
        w, h = text.lower().split("x")
        return int(w), int(h)
    except ValueError:
        raise ShapoError(f"--input-size {text!r}: expected WIDTHxHEIGHT, e.g. 320x240") from None


def train(
    data: Path = typer.Option(
        ...,
        "--data",
        help="Training folder (NOCS layout: _poses.json ground truth, or the published CAMERA/Real folders).",
    ),
    out: Path = typer.Option(..., "--out", "-o", help="Run folder (config, metrics, checkpoints, plot)."),
    val: Path | None = typer.Option(None, "--val", help="Validation folder: mAP each epoch, early stopping."),
    prior: Path | None = typer.Option(
        None,
        "--prior",
        help="Prior database with the training instances' codes.",
        show_default="the shipped prior",
    ),
    preset: str = typer.Option(
        "default", "--preset", help="default (sized for a laptop CPU) | tiny (a few seconds, for tests)."
    ),
    config: Path | None = typer.Option(
        None, "--config", help="YAML of detector options (sections as config.yaml)."
    ),
    epochs: int | None = typer.Option(None, "--epochs", help="Epochs.", show_default="30"),
    batch_size: int | None = typer.Option(
        None, "--batch-size", "-b", help="Global batch size (split across torchrun ranks).", show_default="8"
    ),
    max_steps: int | None = typer.Option(
        None, "--max-steps", help="Stop after this many optimizer steps.", show_default="no limit"
    ),
    lr: float | None = typer.Option(None, "--lr", help="Peak learning rate.", show_default="6e-4"),
    input_size: str | None = typer.Option(
        None, "--input-size", help="Network input WIDTHxHEIGHT.", show_default="320x240"
    ),
    threads: int | None = typer.Option(
        None, "--threads", help="Torch threads per process (0: torch's own choice).", show_default="1"
    ),
    precision: str = precision_option(),
    seed: int | None = typer.Option(None, "--seed", help="Sampling and augmentation seed.", show_default="0"),
    flip: float | None = typer.Option(
        None,
        "--flip",
        min=0.0,
        max=1.0,
        help="Probability of a left-right mirrored training frame (its targets mirrored with it).",
        show_default="0",
    ),
    hue: float | None = typer.Option(
        None,
        "--hue",
        min=0.0,
        max=0.5,
        help="Random hue turn of training frames, up to this fraction of the colour circle (0.5: any hue).",
        show_default="0",
    ),
    patience: int | None = typer.Option(
        None, "--patience", help="Early-stopping patience in epochs.", show_default="5"
    ),
    time_budget: float | None = typer.Option(
        None,
        "--time-budget",
        help="Minutes of training + validation: the epochs (and lr decay) fit into it.",
        show_default="no budget",
    ),
    resume: bool = typer.Option(
        False,
        "--resume",
        help="Continue the run in --out from its last checkpoint, with its config.yaml (unless --config is given).",
    ),
    init: Path | None = typer.Option(
        None, "--init", help="Start from these detector weights (same architecture)."
    ),
    obj_models: Path | None = typer.Option(
        None,
        "--obj-models",
        help="The NOCS release's obj_models folder (model extents, mug_meta.pkl) for folders without pose "
        "JSONs; default: the obj_models folder beside the data.",
    ),
    device: str | None = typer.Option(
        None, "--device", help="cpu | cuda[:N] for a single process (torchrun: each rank its local GPU)."
    ),
    checkpoint_minutes: float | None = checkpoint_minutes_option(),
) -> None:
    """Train the ShAPO single-shot detector (heatmaps, masks, z_sdf, z_tex, pose) on RGB-D frames."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from shapo_cli.detect.config import load_detect_config
    from shapo_cli.detect.data import CodeTable
    from shapo_cli.detect.train import train_detector
    from shapo_cli.runs import CONFIG_FILE

    w, h = _size(input_size)
    overrides = {
        "train": {
            "epochs": epochs,
            "batch_size": batch_size,
            "max_steps": max_steps,
            "lr": lr,
            "input_width": w,
            "input_height": h,
            "seed": seed,
            "patience": patience,
            "time_budget_min": time_budget,
            "checkpoint_seconds": checkpoint_seconds(checkpoint_minutes),
        },
        "augment": {"flip": flip, "hue": hue},
    }
    if resume and config is None and (out / CONFIG_FILE).is_file():
        # the run continues with its own options (an older run's implied values too)
        config = out / CONFIG_FILE
    cfg = load_detect_config(preset, config, overrides)
    if w is not None and cfg.train.focal is not None:
        # another input size keeps the field of view: the canonical focal length scales with the width
        base = load_detect_config(preset, config).train
        cfg = replace(cfg, train=replace(cfg.train, focal=base.focal * w / base.input_width))
    from shapo_cli.runtime import check_precision

    check_precision(precision)
    codes = CodeTable.from_file(prior)
    console = Console(stderr=True)
    command = "shapo " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    with Progress(
        TextColumn("[bold]train[/] {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[info]}"),
        TimeRemainingColumn(),
        console=console,
    ) as bar:
        tasks: dict[str, int] = {}

        def log(event: str, info: dict) -> None:
            if event == "data":
                if "data" not in tasks:
                    tasks["data"] = bar.add_task("reading frames", total=info["total"], info="")
                bar.update(tasks["data"], completed=info["done"])
            elif event == "start":
                console.print(f"runtime: {info['runtime']}")
                console.print(
                    f"{info['frames']} frames ({info['skipped']} skipped), {info['batches_per_epoch']} batches/epoch, "
                    f"{info['val_frames']} validation frames; steps {info['step']}..{info['total_steps']}"
                )
                tasks["steps"] = bar.add_task(
                    "steps", total=info["total_steps"], completed=info["step"], info=""
                )
            elif event == "step":
                text = (
                    f"ep {info['epoch']} loss {info['total']:.3f} (inst {info['inst']:.3f} sdf {info['sdf']:.3f} "
                    f"tex {info['tex']:.3f} pose {info['pose']:.3f} mask {info['mask']:.3f}) "
                    f"{info['images_per_s_avg']:.1f} img/s"
                )
                bar.update(tasks["steps"], completed=info["step"], info=text)
                if not console.is_terminal and (info["step"] % 50 == 0 or info["step"] == 1):
                    console.print(
                        f"step {info['step']}/{info['total_steps']}: {text}"
                    )  # logs of background runs
            elif event == "epoch":
                v = info.get("val")
                text = f"epoch {info['epoch']} (step {info['step']}): train loss {info['train']['total']:.4f}"
                if v:
                    text += "; val mAP " + " ".join(f"{k} {100 * x:.1f}" for k, x in v.items())
                console.print(text)

        result = train_detector(
            data,
            out,
            cfg,
            codes,
            val=val,
            resume=resume,
            init=init,
            log=log,
            command=command,
            precision=precision,
            obj_models=obj_models,
            device=device,
            threads=1 if threads is None else threads,
        )
    if not result.main:
        return  # under torchrun, rank 0 reports for all
    for line in result.extras.get("ground_truth_warnings", []):
        console.print(f"warning: {line}")
    console.print(
        f"done: {result.steps} steps in {result.seconds / 60:.1f} min ({result.images_per_second:.1f} img/s), "
        f"best val score {result.best_score if result.best_score is not None else '-'}; "
        f"{len(result.skipped)} corrupt frames skipped; weights: {out / 'detector.pt'}"
    )


def register(app: typer.Typer) -> None:
    app.command("train")(train)
