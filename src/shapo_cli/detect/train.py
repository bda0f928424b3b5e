"""The training loop behind ``shapo train`` (ShAPO appendix C): AdamW, lr 6e-4 with warm-up and polynomial decay,
validation mAP each epoch with early stopping, checkpoints and resume; data-parallel under ``torchrun``.

Its parts live beside it: the weights files in ``detect.weights``, the process group and collectives in
``detect.distributed``, the per-epoch validation callback in ``detect.validation``, the run's plot in
``detect.plots``. Under torchrun (``WORLD_SIZE`` > 1) every rank caches the dataset, takes its stride of each
global batch (``data.epoch_batches``) and DistributedDataParallel averages the gradients; only rank 0
validates, logs and writes the run folder. Losses are per-image means averaged over the batch, so the update
equals a single process's on the same global batch.
"""

from __future__ import annotations

import csv
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
import yaml

from shapo_cli.detect.config import DetectConfig, config_to_dict
from shapo_cli.detect.data import CodeTable, epoch_batches, iterate_batches, load_dataset
from shapo_cli.detect.distributed import (
    barrier,
    broadcast_from_main,
    init_distributed,
    mean_over_ranks,
    rank_weight_spread,
    wrap_model,
)
from shapo_cli.detect.losses import LOSS_TERMS, detection_losses
from shapo_cli.detect.model import ShapoDetector
from shapo_cli.detect.plots import plot_run
from shapo_cli.detect.validation import Validator
from shapo_cli.detect.weights import KIND, export_weights, load_detector_file
from shapo_cli.errors import ShapoError
from shapo_cli.io.atomic import write_text_atomic
from shapo_cli.io.nocs_labels import GroundTruthReader
from shapo_cli.runs import (
    CONFIG_FILE,
    HISTORY_JSON,
    METRICS_CSV,
    SUMMARY_JSON,
    WEIGHTS_FILE,
    best_checkpoint,
    last_checkpoint,
    save_checkpoint,
)
from shapo_cli.runtime import autocast, cpu_info, resolve_precision


def lr_at(step: int, total: int, cfg) -> float:
    """Linear warm-up, then polynomial decay to 0 at ``total`` steps."""
    if cfg.warmup_steps and step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    frac = min(1.0, step / max(1, total))
    return cfg.lr * (1.0 - frac) ** cfg.poly_power


@dataclass
class TrainResult:
    run: Path
    steps: int
    epochs_done: int
    best_score: float | None
    history: list[dict[str, Any]]
    step_losses: list[dict[str, float]]
    skipped: list[tuple[str, str]]
    seconds: float
    images_per_second: float
    stopped_early: bool = False
    main: bool = True  # this process reports (rank 0, or the only one)
    extras: dict[str, Any] = field(default_factory=dict)


def _write_metrics_row(run: Path, row: dict[str, Any]) -> None:
    path = run / METRICS_CSV
    new = not path.exists()
    with path.open("a", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(row))
        if new:
            w.writeheader()
        w.writerow(row)


def train_detector(
    data: str | os.PathLike,
    out: str | os.PathLike,
    cfg: DetectConfig,
    codes: CodeTable,
    val: str | os.PathLike | None = None,
    resume: bool = False,
    init: str | os.PathLike | None = None,
    log: Callable[[str, dict[str, Any]], None] | None = None,
    max_frames: int | None = None,
    command: str | None = None,
    precision: str = "auto",
    obj_models: str | os.PathLike | None = None,
    device: str | None = None,
    threads: int = 1,
) -> TrainResult:
    """Train the detector on ``data`` into the run folder ``out``; see the module docstring.

    ``log(event, info)`` receives ``"data"``, ``"start"``, ``"step"``, ``"epoch"`` and ``"done"`` events (rank 0).
    ``resume``: continue from ``out/checkpoints/last.pt`` at its step (its architecture must match ``cfg``).
    ``init``: start from the weights of another detector file (same architecture).
    ``precision``: of the forward passes (``shapo_cli.runtime.PRECISIONS``; auto: bf16 only where native).
    ``obj_models``: the NOCS release's model folder, for folders without pose JSONs (None: looked up beside
    the data, ``io.nocs_labels.find_obj_models``).
    ``device``: ``cpu`` or ``cuda[:N]`` for a single process (under torchrun each rank takes its local GPU).
    ``threads``: torch threads per process (0: torch's own choice). 1, measured on the shared 2-core CPU: 6.9
    images/s with one thread vs 1.1 with two (spinning thread pools under load); run torchrun with one process
    per core instead.
    """
    info = init_distributed(device)
    precision = resolve_precision(precision, info.device, **({} if info.main else {"warn": None}))
    tr = cfg.train
    if threads:
        torch.set_num_threads(threads)
    torch.manual_seed(tr.seed)
    out = Path(out)
    emit = log if (log is not None and info.main) else (lambda *_: None)
    model_cfg = config_to_dict(cfg)["model"]

    if resume and not last_checkpoint(out).exists():
        raise ShapoError(f"{out}: nothing to resume ({last_checkpoint(out)} not found)")
    if not resume and last_checkpoint(out).exists():
        raise ShapoError(
            f"{out}: already holds a run (pass --resume to continue it, or choose another --out)"
        )
    ckpt = load_detector_file(last_checkpoint(out), model_cfg) if resume else None
    init_state = load_detector_file(init, model_cfg)["state_dict"] if init is not None else None
    if tr.batch_size % info.world:
        raise ShapoError(f"batch size {tr.batch_size} is not divisible by the {info.world} processes")

    t0 = time.perf_counter()
    dataset = load_dataset(
        data,
        codes,
        cfg,
        progress=lambda k, n: emit("data", {"done": k, "total": n}),
        ground_truth=GroundTruthReader(obj_models, seed=tr.seed),
    )
    # the end-of-epoch validation callback (rank 0 only)
    validate = (
        Validator(
            load_dataset(
                val,
                None,
                cfg,
                max_frames=tr.max_val_frames,
                ground_truth=GroundTruthReader(obj_models, seed=tr.seed),
            ),
            cfg,
            precision,
        )
        if (val is not None and info.main)
        else None
    )
    n_batches = len(dataset) // tr.batch_size
    if n_batches == 0:
        raise ShapoError(f"{data}: {len(dataset)} readable frames, fewer than one batch of {tr.batch_size}")
    # The schedule spans the planned epochs; --max-steps only stops early, so a resumed run continues identically.
    schedule_steps = tr.epochs * n_batches
    total_steps = schedule_steps if tr.max_steps is None else min(tr.max_steps, schedule_steps)

    model = ShapoDetector(cfg.model).to(info.device)
    model.set_code_stats(*codes.stats())
    if init_state is not None:
        model.load_state_dict(init_state)
    opt = torch.optim.AdamW(model.parameters(), lr=tr.lr, weight_decay=tr.weight_decay)
    step, epoch, batch_start = 0, 0, 0
    loop_seconds_before = (
        0.0  # training + validation time of earlier runs of this run folder (for the budget)
    )
    history: list[dict[str, Any]] = []
    best, bad_epochs = None, 0
    if ckpt is not None:
        model.load_state_dict(ckpt["state_dict"])
        opt.load_state_dict(ckpt["optimizer"])
        step, epoch, batch_start = int(ckpt["step"]), int(ckpt["epoch"]), int(ckpt["batch"])
        history = list(ckpt.get("history", []))
        best, bad_epochs = ckpt.get("best"), int(ckpt.get("bad_epochs", 0))
        schedule_steps = int(ckpt.get("schedule_steps", schedule_steps))
        total_steps = schedule_steps if tr.max_steps is None else min(tr.max_steps, schedule_steps)
        loop_seconds_before = float(ckpt.get("loop_seconds", 0.0))
    net = wrap_model(model, info)

    if info.main:
        out.mkdir(parents=True, exist_ok=True)
        record = {
            "config": config_to_dict(cfg),
            "data": str(data),
            "val": None if val is None else str(val),
            "codes": codes.source,
            "world_size": info.world,
            "command": command,
            "runtime": {
                "precision": precision,
                "threads": torch.get_num_threads(),
                "cpu": cpu_info().to_dict(),
            },
        }
        write_text_atomic(
            out / CONFIG_FILE,
            "# shapo train run config (yaml.safe_load)\n" + yaml.safe_dump(record, sort_keys=False),
        )

    last_save = [time.monotonic()]

    def checkpoint(path: Path, next_epoch: int, next_batch: int) -> None:
        last_save[0] = time.monotonic()
        if not info.main:
            return
        save_checkpoint(
            path,
            KIND,
            model_cfg,
            state_dict={k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
            optimizer=opt.state_dict(),
            step=step,
            epoch=next_epoch,
            batch=next_batch,
            history=history,
            best=best,
            bad_epochs=bad_epochs,
            schedule_steps=schedule_steps,
            loop_seconds=loop_seconds_before + time.perf_counter() - loop_start,
            config=config_to_dict(cfg),
        )

    emit(
        "start",
        {
            "frames": len(dataset),
            "skipped": len(dataset.skipped),
            "total_steps": total_steps,
            "step": step,
            "batches_per_epoch": n_batches,
            "val_frames": 0 if validate is None else len(validate),
            "runtime": f"precision {precision}, {torch.get_num_threads()} threads, {info.device} "
            f"({cpu_info().describe()})",
        },
    )
    step_losses: list[dict[str, float]] = []
    images, t_train = 0, 0.0
    stopped_early = False
    loop_start = time.perf_counter()
    while epoch < tr.epochs and step < total_steps:
        batches = epoch_batches(len(dataset), tr.batch_size, epoch, tr.seed, info.rank, info.world)
        epoch_sum, epoch_n = torch.zeros(len(LOSS_TERMS)), 0
        stopped_mid_epoch = False
        t_prev = time.perf_counter()
        for k, batch in iterate_batches(dataset, cfg, batches, epoch, batch_start):
            lr = lr_at(step, schedule_steps, tr)
            for g in opt.param_groups:
                g["lr"] = lr
            batch = {key: v.to(info.device) for key, v in batch.items()}
            with autocast(precision, info.device):
                outputs = net(batch["color"], batch["depth"])
            losses = detection_losses(outputs, batch, cfg.loss)
            opt.zero_grad(set_to_none=True)
            losses["total"].backward()
            if tr.grad_clip:
                torch.nn.utils.clip_grad_norm_(model.parameters(), tr.grad_clip)
            opt.step()
            step += 1
            vals = mean_over_ranks(torch.stack([losses[t].detach().float().cpu() for t in LOSS_TERMS]), info)
            now = time.perf_counter()
            dt, t_prev = now - t_prev, now  # data preparation included
            images += tr.batch_size
            t_train += dt
            epoch_sum += vals
            epoch_n += 1
            row = {
                "step": step,
                "epoch": epoch,
                "lr": lr,
                **{t: float(v) for t, v in zip(LOSS_TERMS, vals, strict=True)},
                "images_per_s": tr.batch_size / dt,
                "time": round(now - t0, 2),
            }
            step_losses.append(row)
            if info.main and (step % tr.log_every == 0 or step == 1 or step >= total_steps):
                _write_metrics_row(out, row)
            emit("step", {**row, "total_steps": total_steps, "images_per_s_avg": images / max(t_train, 1e-9)})
            due = tr.checkpoint_seconds > 0 and time.monotonic() - last_save[0] >= tr.checkpoint_seconds
            if step % tr.checkpoint_every == 0 or due:
                checkpoint(last_checkpoint(out), epoch, k + 1)
            if step >= total_steps and k + 1 < len(batches):
                stopped_mid_epoch = True
                break
            t_prev = time.perf_counter()
        if stopped_mid_epoch:  # max_steps reached inside an epoch: no validation of a partial epoch
            checkpoint(last_checkpoint(out), epoch, k + 1)
            break
        batch_start = 0
        entry: dict[str, Any] = {
            "epoch": epoch,
            "step": step,
            "train": {
                t: float(v) for t, v in zip(LOSS_TERMS, (epoch_sum / max(epoch_n, 1)).tolist(), strict=True)
            },
            "val": None,
        }
        improved = True
        if validate is not None:
            scores = validate(model)
            entry["val"] = scores
            score = scores[tr.val_metric]
            improved = best is None or score > best
            if improved:
                best, bad_epochs = score, 0
            else:
                bad_epochs += 1
        history.append(entry)
        epoch += 1
        planned = schedule_steps // n_batches
        if tr.time_budget_min is not None:
            # Fit the schedule to the time budget: as many more epochs as the mean epoch time allows.
            spent = loop_seconds_before + time.perf_counter() - loop_start
            per_epoch = spent / max(1, len(history))
            left = max(0, int((60.0 * tr.time_budget_min - spent) // max(per_epoch, 1e-9)))
            planned = min(planned, epoch + left)
        stop = torch.tensor([1 if (validate is not None and bad_epochs >= tr.patience) else 0, planned])
        stop = broadcast_from_main(stop, info)
        if int(stop[1]) * n_batches != schedule_steps:
            schedule_steps = int(stop[1]) * n_batches
            total_steps = schedule_steps if tr.max_steps is None else min(tr.max_steps, schedule_steps)
            entry["planned_epochs"] = int(stop[1])
        checkpoint(last_checkpoint(out), epoch, 0)
        if improved:
            checkpoint(best_checkpoint(out), epoch, 0)
        if info.main:
            write_text_atomic(out / HISTORY_JSON, json.dumps(history, indent=1) + "\n")
            plot_run(out)
        emit("epoch", entry)
        if int(stop[0]):
            stopped_early = True
            break

    seconds = time.perf_counter() - t0
    rank_diff = rank_weight_spread(model, info)
    if info.main:
        write_text_atomic(out / HISTORY_JSON, json.dumps(history, indent=1) + "\n")
        src = best_checkpoint(out) if best_checkpoint(out).exists() and best is not None else None
        final = model
        if src is not None:
            final = ShapoDetector(cfg.model)
            final.load_state_dict(load_detector_file(src, model_cfg)["state_dict"])
        export_weights(out / WEIGHTS_FILE, final, cfg, {"steps": step, "best": best, "data": str(data)})
        summary = {
            "steps": step,
            "epochs_done": len(history),
            "best_score": best,
            "val_metric": tr.val_metric,
            "frames": len(dataset),
            "skipped_frames": len(dataset.skipped),
            "skipped": [{"frame": p, "reason": r} for p, r in dataset.skipped[:50]],
            "ground_truth_warnings": dataset.warnings.as_list(),
            "seconds": round(seconds, 1),
            "train_images_per_second": round(images / max(t_train, 1e-9), 2),
            "world_size": info.world,
            "stopped_early": stopped_early,
            "rank_weight_max_diff": rank_diff,
        }
        write_text_atomic(out / SUMMARY_JSON, json.dumps(summary, indent=1) + "\n")
        plot_run(out)
    result = TrainResult(
        out,
        step,
        len(history),
        best,
        history,
        step_losses,
        dataset.skipped,
        seconds,
        images / max(t_train, 1e-9),
        stopped_early,
        main=info.main,
        extras={"ground_truth_warnings": dataset.warnings.lines()},
    )
    emit("done", {"steps": step, "best": best, "skipped": len(dataset.skipped), "seconds": seconds})
    barrier(info)
    return result
