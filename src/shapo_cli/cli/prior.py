"""`shapo fit-prior` (train the shape/appearance prior) and `shapo export` (codes -> mesh files, renders)."""

from __future__ import annotations

import shlex
import sys
import time
from pathlib import Path

import typer

from shapo_cli.cli.runtime_options import checkpoint_minutes_option, checkpoint_seconds, precision_option
from shapo_cli.errors import ShapoError


class _Reporter:
    """A rich progress bar on a terminal; on a pipe or log file, one plain line every ``every`` seconds."""

    def __init__(self, every: float = 20.0) -> None:
        from rich.console import Console

        self.console = Console(stderr=True)
        self.live = self.console.is_terminal
        self.every = every
        self.progress = None
        self.tasks: dict[str, int] = {}
        self.last: dict[str, float] = {}

    def __enter__(self) -> _Reporter:
        if self.live:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self.progress = Progress(
                TextColumn("{task.description:<10}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeRemainingColumn(),
                TextColumn("{task.fields[info]}"),
                console=self.console,
            )
            self.progress.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        if self.progress is not None:
            self.progress.__exit__(*exc)

    def update(self, name: str, done: int, total: int, info: str = "") -> None:
        if self.progress is not None:
            if name not in self.tasks:
                self.tasks[name] = self.progress.add_task(name, total=total, info="")
            self.progress.update(self.tasks[name], completed=done, total=total, info=info)
            return
        now = time.monotonic()
        if done >= total or now - self.last.get(name, 0.0) >= self.every:
            self.last[name] = now
            print(f"[{time.strftime('%H:%M:%S')}] {name} {done}/{total} {info}", file=sys.stderr, flush=True)


def _losses(d: dict[str, float]) -> str:
    return " ".join(f"{k}={v:.2e}" for k, v in d.items())


def _print_report(report: dict, console) -> None:
    from rich.table import Table

    table = Table(title="prior quality (CD x10^-2, evaluate convention; PSNR dB)")
    for col in (
        "category",
        "train CD",
        "train PSNR",
        "held-out CD",
        "held-out PSNR",
        "mean-code CD",
        "fit s",
    ):
        table.add_column(col, justify="right")
    cats = [c for c in report.get("train", {}) if c != "mean"] + ["mean"]
    for c in cats:
        tr = report.get("train", {}).get(c, {})
        ho = report.get("held_out", {}).get(c, {})

        def f(d, k, scale=1.0, fmt="{:.3f}"):
            return fmt.format(d[k] * scale) if k in d else "-"

        table.add_row(
            c,
            f(tr, "cd", 100),
            f(tr, "psnr", fmt="{:.1f}"),
            f(ho, "cd", 100),
            f(ho, "psnr", fmt="{:.1f}"),
            f(ho, "cd_mean_code", 100),
            f(ho, "fit_seconds", fmt="{:.2f}"),
        )
    console.print(table)


def fit_prior_cmd(
    out: Path = typer.Option(..., "--out", "-o", help="Prior database file to write (.pt)."),
    synth: int | None = typer.Option(None, "--synth", help="Train on N procedural instances per category."),
    library: str = typer.Option(
        "classic",
        "--library",
        help="With --synth: the procedural object library, classic (the shipped prior's) | wide (real-world "
        "sizes and materials).",
    ),
    meshes: Path | None = typer.Option(
        None,
        "--meshes",
        help="Train on a CAD folder (CATEGORY/INSTANCE...) or the NOCS release's obj_models folder.",
    ),
    nocs_subsets: str | None = typer.Option(
        None,
        "--nocs-subsets",
        help="With --meshes obj_models: comma-separated subsets to train on.",
        show_default="train,real_train",
    ),
    preset: str = typer.Option(
        "default",
        "--preset",
        help="default (CPU-sized: SDF MLP 4x192, SIREN 128 wide) | paper (the paper's SDF 8x512 and SIREN 6x512: "
        "hours on a CPU) | tiny (seconds, for tests).",
    ),
    held_out: int = typer.Option(
        3, "--held-out", help="Held-out instances per category for the final report."
    ),
    categories: str | None = typer.Option(
        None, "--categories", help="Comma-separated subset of categories.", show_default="all six"
    ),
    sdf_steps: int | None = typer.Option(
        None, "--sdf-steps", help="SDF training steps.", show_default="the preset's"
    ),
    tex_steps: int | None = typer.Option(
        None, "--tex-steps", help="Texture training steps.", show_default="the preset's"
    ),
    threads: int | None = typer.Option(None, "--threads", help="Torch threads.", show_default="1"),
    seed: int | None = typer.Option(None, "--seed", help="Training seed.", show_default="0"),
    cache: Path | None = typer.Option(
        None,
        "--cache",
        help="Folder of cached mesh samples.",
        show_default="$SHAPO_CACHE/prior_samples or ~/.cache/shapo/prior_samples",
    ),
    workers: int = typer.Option(2, "--workers", "-j", help="Processes that sample meshes."),
    extend: Path | None = typer.Option(
        None,
        "--extend",
        help="Add the --synth / --meshes instances to this trained prior instead of training: their codes are "
        "fitted with the networks frozen and appended (detector training targets for new objects).",
    ),
    fit_iterations: int = typer.Option(
        600, "--fit-iterations", help="With --extend: latent-fitting steps per added instance."
    ),
    precision: str = precision_option(),
    checkpoint_minutes: float | None = checkpoint_minutes_option(),
) -> None:
    """Train the shape/appearance prior (SDF auto-decoder + texture field); resumes from OUT.ckpt. With --extend,
    add instances to a trained prior instead."""
    from dataclasses import replace

    from shapo_cli.categories import CATEGORIES
    from shapo_cli.prior.config import preset as get_preset
    from shapo_cli.prior.pipeline import checkpoint_path, fit_prior
    from shapo_cli.runtime import resolve_precision

    resolved = resolve_precision(precision)
    cfg = get_preset(preset)
    every_s = checkpoint_seconds(checkpoint_minutes)
    overrides = {
        k: v
        for k, v in {
            "sdf_steps": sdf_steps,
            "tex_steps": tex_steps,
            "seed": seed,
            "checkpoint_seconds": every_s,
        }.items()
        if v is not None
    }
    if overrides:
        cfg = replace(cfg, train=replace(cfg.train, **overrides))
    cats = tuple(c.strip() for c in categories.split(",")) if categories else CATEGORIES
    command = "shapo " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    if extend is not None:
        _extend(extend, out, synth, meshes, cats, library, cache, workers, fit_iterations, command, threads)
        return
    with _Reporter() as rep:
        from shapo_cli.runtime import cpu_info

        rep.console.print(f"runtime: precision {resolved} (SDF network), {cpu_info().describe()}")
        if checkpoint_path(out).exists():
            rep.console.print(f"resuming from {checkpoint_path(out)}")
        result = fit_prior(
            out,
            cfg,
            synth_per_category=synth,
            meshes=meshes,
            held_out_per_category=held_out,
            categories=cats,
            cache_dir=cache,
            workers=workers,
            sample_progress=lambda d, t, name: rep.update("samples", d, t, name),
            train_progress=lambda ph, s, t, losses: rep.update(ph, s, t, _losses(losses)),
            eval_progress=lambda d, t: rep.update("evaluate", d, t),
            command=command,
            precision=resolved,
            nocs_subsets=tuple(x.strip() for x in nocs_subsets.split(",")) if nocs_subsets else None,
            library=library,
            threads=threads or 1,
        )
    _print_report(result.report, rep.console)
    unsampled = result.prior.meta.get("data", {}).get("unsampled", [])
    if unsampled:
        rep.console.print(
            f"warning: {len(unsampled)} models could not be sampled and have no codes "
            f"(e.g. {unsampled[0]['name']}: {unsampled[0]['reason']}); listed in the prior's meta.data.unsampled"
        )
    size = result.path.stat().st_size
    rep.console.print(f"wrote {result.path} ({size / 1e6:.2f} MB) in {result.seconds / 60:.1f} min")


def _extend(
    base, out, synth, meshes, cats, library, cache, workers, fit_iterations, command, threads
) -> None:
    from rich.table import Table

    from shapo_cli.prior.pipeline import extend_prior

    with _Reporter() as rep:
        result = extend_prior(
            base,
            out,
            synth_per_category=synth,
            meshes=meshes,
            categories=cats,
            library=library,
            cache_dir=cache,
            workers=workers,
            fit_iterations=fit_iterations,
            sample_progress=lambda d, t, name: rep.update("samples", d, t, name),
            fit_progress=lambda d, t: rep.update("fit codes", d, t),
            command=command,
            threads=threads or 1,
        )
    report = result.report["extended"]
    table = Table(title="added instances: fitted codes (CD x10^-2, evaluate convention; PSNR dB)")
    for col in ("category", "added", "CD", "PSNR", "fit s"):
        table.add_column(col, justify="right")
    for c, r in report.items():
        table.add_row(
            c, str(r.get("n", "")), f"{100 * r['cd']:.3f}", f"{r['psnr']:.1f}", f"{r['fit_seconds']:.2f}"
        )
    rep.console.print(table)
    n = len(result.prior.meta["extensions"][-1]["instances"])
    rep.console.print(
        f"wrote {result.path} ({len(result.prior.names)} instances, {n} added) in {result.seconds / 60:.1f} min"
    )


def export_cmd(
    out: Path | None = typer.Option(
        None,
        "--out",
        "-o",
        help="Mesh file: .ply, .glb or .obj (by suffix); a folder with --poses. Required, except with --list or "
        "--latent-png alone.",
    ),
    prior: Path | None = typer.Option(
        None, "--prior", help="Prior database (.pt).", show_default="the shipped prior"
    ),
    instance: str | None = typer.Option(None, "--instance", help="A training instance's codes, by name."),
    category: str | None = typer.Option(None, "--category", help="A category's mean codes."),
    codes: Path | None = typer.Option(None, "--codes", help='JSON {"z_sdf": [...], "z_tex": [...]}.'),
    resolution: int = typer.Option(128, "--resolution", help="Marching-cubes cells per axis (any >= 8)."),
    turntable: int = typer.Option(0, "--turntable", help="Also write N turntable PNG views beside OUT."),
    latent_png: Path | None = typer.Option(
        None, "--latent-png", help="Write a PNG of the shape latent space."
    ),
    list_instances: bool = typer.Option(False, "--list", help="List the prior's instances and categories."),
    poses: Path | None = typer.Option(
        None,
        "--poses",
        help="A poses.json (shapo infer / optimize): re-decode its objects into the folder OUT.",
    ),
    fmt: str = typer.Option("glb", "--format", help="With --poses: glb | ply | obj."),
    frame: str = typer.Option("object", "--frame", help="With --poses: object | camera | canonical."),
    precision: str = precision_option(),
) -> None:
    """Turn prior codes into a watertight vertex-coloured mesh (and renders / a latent-space plot)."""
    from shapo_cli.prior.database import load_prior
    from shapo_cli.prior.pipeline import export_codes
    from shapo_cli.runtime import resolve_precision

    resolved = resolve_precision(precision)
    db = load_prior(prior)
    if poses is not None:
        from shapo_cli.infer.outputs import export_from_poses

        if out is None:
            raise ShapoError("export --poses: give --out, the folder to write the meshes into")
        if instance or category or codes:
            raise ShapoError("export: --poses replaces --instance, --category and --codes")
        for f in export_from_poses(poses, out, db, resolution, fmt.lower(), frame, resolved):
            print(f)
        return
    if list_instances:
        for c in db.category_mean_sdf:
            names = [n for n, k in zip(db.names, db.categories, strict=True) if k == c]
            print(f"{c}: {len(names)} instances: {' '.join(names)}")
        if out is None and latent_png is None:
            return
    res = export_codes(
        db, out, instance, category, codes, resolution, turntable, latent_png=latent_png, precision=resolved
    )
    for f in res.files:
        print(f)
    if res.vertices:
        print(f"{res.vertices} vertices, {res.faces} faces, watertight: {res.watertight}", file=sys.stderr)
    if res.watertight is False:
        raise ShapoError(f"{out}: the extracted surface is not watertight")


def register(app: typer.Typer) -> None:
    app.command("fit-prior")(fit_prior_cmd)
    app.command("export")(export_cmd)
