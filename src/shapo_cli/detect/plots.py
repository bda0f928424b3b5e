"""The training run's plot: ``curves.png`` from the run folder's ``metrics.csv`` and ``history.json``."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

from shapo_cli.detect.losses import LOSS_TERMS
from shapo_cli.runs import HISTORY_JSON, METRICS_CSV, PLOT_FILE


def plot_run(run: str | os.PathLike) -> Path | None:
    """``curves.png``: training loss terms over steps and validation mAP over epochs (None: no metrics yet)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run = Path(run)
    rows = []
    if (run / METRICS_CSV).exists():
        with (run / METRICS_CSV).open(encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    history = json.loads((run / HISTORY_JSON).read_text()) if (run / HISTORY_JSON).exists() else []
    if not rows:
        return None
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    steps = [int(r["step"]) for r in rows]
    for term in LOSS_TERMS:
        a1.plot(steps, [float(r[term]) for r in rows], label=term, lw=1.5 if term == "total" else 1)
    a1.set_yscale("log")
    a1.set_xlabel("step")
    a1.set_title("training loss (weighted terms)")
    a1.legend(fontsize=8)
    val = [h for h in history if h.get("val")]
    if val:
        for k in ("iou50", "10deg10cm", "5deg5cm"):
            a2.plot([h["epoch"] for h in val], [100 * h["val"][k] for h in val], marker="o", label=k)
        a2.legend(fontsize=8)
    a2.set_xlabel("epoch")
    a2.set_title("validation mAP (%)")
    fig.tight_layout()
    path = run / PLOT_FILE
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


__all__ = ["plot_run"]
