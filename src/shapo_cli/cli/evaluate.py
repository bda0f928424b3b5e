"""``shapo evaluate``: NOCS benchmark scores of predictions against ground truth (thin layer over shapo_cli.evaluate)."""

from __future__ import annotations

from pathlib import Path

import typer

from shapo_cli.errors import ShapoError

HELP = """Score 6D pose and size predictions with the NOCS benchmark (ShAPO Table 1).

\b
  shapo evaluate PRED GT              pose-JSON predictions vs a `shapo synth` folder or NOCS GT pickles
  shapo evaluate --pkl PATH...        re-score result pickles (gt_*/pred_* fields) of published pipelines
  shapo evaluate --compare A.json B.json...   runs side by side

The default reproduces object-deformnet's published evaluation (--flavor spd), quirks included;
--flavor nocs is the NOCS authors' script; --iou geometric uses the true oriented-box IoU instead."""


def register(app: typer.Typer) -> None:
    @app.command("evaluate", help=HELP, no_args_is_help=True)
    def evaluate(
        paths: list[Path] = typer.Argument(None, help="PRED GT, or the files/folders of --pkl / --compare"),
        pkl: bool = typer.Option(
            False, "--pkl", help="PATHS are result pickles (files or folders of results_*.pkl)"
        ),
        compare: bool = typer.Option(
            False, "--compare", help="PATHS are evaluation JSONs (--json) to show side by side"
        ),
        flavor: str = typer.Option(
            "spd", "--flavor", help="spd (object-deformnet's evaluation) or nocs (the NOCS authors' script)"
        ),
        iou: str = typer.Option(
            "benchmark", "--iou", help="benchmark (published IoU) or geometric (true box IoU)"
        ),
        json_out: Path = typer.Option(None, "--json", help="write every number to this JSON file"),
        plot: Path = typer.Option(
            None,
            "--plot",
            help="AP-curve PNG",
            show_default="with --json: *_ap.png beside it; else none",
        ),
        label: str = typer.Option(None, "--label", help="name of this run in the JSON and in --compare"),
        ignore_unknown_frames: bool = typer.Option(
            False,
            "--ignore-unknown-frames",
            help="skip prediction frames without ground truth (counted warning)",
        ),
        only_predicted: bool = typer.Option(
            False, "--only-predicted", help="evaluate only ground-truth frames that have a prediction file"
        ),
        shapes: bool = typer.Option(
            False,
            "--shapes",
            help="also Chamfer distance and texture PSNR of matched pairs: predicted codes decoded by the prior, "
            "ground truth from the synth object library (model_id)",
        ),
        prior: Path = typer.Option(
            None,
            "--prior",
            help="with --shapes: prior that decodes the codes",
            show_default="the shipped prior",
        ),
        shape_resolution: int = typer.Option(
            64,
            "--shape-resolution",
            help="with --shapes: marching-cubes cells per axis of the decoded meshes",
        ),
        obj_models: Path = typer.Option(
            None,
            "--obj-models",
            help="GT a published NOCS folder: the release's obj_models",
            show_default="the one beside GT",
        ),
    ) -> None:
        from shapo_cli.evaluate import report

        paths = list(paths or [])
        if pkl and compare:
            raise ShapoError("--pkl and --compare cannot be combined")
        if compare:
            if not paths:
                raise ShapoError("--compare needs one or more evaluation JSON files")
            loaded = [(p, report.read_json(p)) for p in paths]
            records = [(rec.get("label") or p.stem, rec) for p, rec in loaded]
            report.print_comparison(records)
            return
        from shapo_cli.evaluate.run import evaluate_dataset, evaluate_pickles

        if shapes and (pkl or compare):
            raise ShapoError("--shapes needs pose-JSON predictions and a synth GT folder (PRED GT)")
        if pkl:
            if not paths:
                raise ShapoError("--pkl needs one or more result pickles or folders")
            result = evaluate_pickles(paths, flavor=flavor, iou_mode=iou)
        else:
            if len(paths) != 2:
                raise ShapoError(
                    f"expected PRED and GT (2 paths), got {len(paths)}; see `shapo evaluate --help`"
                )
            shape_fn = gt_shape_fn = None
            if shapes:
                from shapo_cli.evaluate.shapes import prior_shape_fn, synth_library_shape_fn
                from shapo_cli.prior.database import load_prior

                shape_fn = prior_shape_fn(load_prior(prior), shape_resolution)
                gt_shape_fn = synth_library_shape_fn()
            result = evaluate_dataset(
                paths[0],
                paths[1],
                flavor=flavor,
                iou_mode=iou,
                ignore_unknown_frames=ignore_unknown_frames,
                only_predicted=only_predicted,
                shape_fn=shape_fn,
                gt_shape_fn=gt_shape_fn,
                obj_models=obj_models,
            )
        result.label = label
        record = result.to_json()
        report.print_table(record)
        if json_out is not None:
            report.write_json(json_out, record)
            typer.echo(f"wrote {json_out}")
            if plot is None:
                plot = json_out.with_name(json_out.stem + "_ap.png")
        if plot is not None:
            report.plot_curves(record, plot)
            typer.echo(f"wrote {plot}")
