"""Presenting an evaluation: the JSON record, a rich table laid out like ShAPO's Table 1, the AP-curve PNG,
and the side-by-side comparison of several runs.

JSON record (``schema: "shapo.evaluation"``, version 1), all APs as fractions in [0, 1], NaN written as null:

- ``flavor`` ("spd" | "nocs"), ``iou_mode`` ("benchmark" | "geometric");
- ``metrics``: for each stable key (``iou25 iou50 iou75 5deg2cm 5deg5cm 5deg10cm 10deg2cm 10deg5cm 10deg10cm``)
  ``{"mean": ..., "per_class": {"bottle": ..., ...}, "mean_present": ...}`` where ``mean`` is the published
  mean over six classes and ``mean_present`` the mean over classes with ground truth;
- ``mean``: ``{key: mean}`` flat, for scripts;
- ``curves``: ``iou`` (AP vs IoU threshold), ``rotation`` (AP vs degrees, any translation: the 100 cm column),
  ``translation`` (AP vs cm, any rotation: the 360-degree row), each with ``thresholds``, one list per class
  and ``mean``; ``pose_grid``: every (degree, cm) AP per class;
- ``counts`` per class (ground truths, predictions, ground truths passing the pose IoU gate), ``n_frames``;
- ``warnings`` (kind, message, count, examples), ``sources``, optional ``reconstruction``.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shapo_cli.categories import CATEGORIES
from shapo_cli.errors import ShapoError
from shapo_cli.evaluate.benchmark import HEADLINE, POSE_IOU_GATE

if TYPE_CHECKING:
    from rich.console import Console

    from shapo_cli.evaluate.run import EvaluationResult

SCHEMA_NAME = "shapo.evaluation"
SCHEMA_VERSION = 1
#: Column order of the terminal table: Table 1's six points first, then the other three.
TABLE_KEYS = (
    "iou25",
    "iou50",
    "5deg5cm",
    "5deg10cm",
    "10deg5cm",
    "10deg10cm",
    "iou75",
    "5deg2cm",
    "10deg2cm",
)
HEADERS = {
    "iou25": "IOU\n25",
    "iou50": "IOU\n50",
    "iou75": "IOU\n75",
    "5deg2cm": "5°\n2cm",
    "5deg5cm": "5°\n5cm",
    "5deg10cm": "5°\n10cm",
    "10deg2cm": "10°\n2cm",
    "10deg5cm": "10°\n5cm",
    "10deg10cm": "10°\n10cm",
}
IOU_MODE_TEXT = {
    "benchmark": "benchmark 3D IoU (the published NOCS/object-deformnet computation, not a volume IoU)",
    "geometric": "geometric 3D IoU (true oriented-box volume IoU; not comparable with published tables)",
}


def _num(x: float) -> float | None:
    x = float(x)
    return None if math.isnan(x) else x


def _nums(a: np.ndarray) -> list:
    return [_num(v) for v in np.asarray(a).reshape(-1)] if np.ndim(a) <= 1 else [_nums(r) for r in a]


def result_to_json(res: EvaluationResult) -> dict[str, Any]:
    """The machine-readable record of an evaluation (layout in the module docstring)."""
    b = res.benchmark
    metrics: dict[str, Any] = {}
    present = b.n_gt > 0
    for key in HEADLINE:
        mean, per = b.point(key)
        metrics[key] = {
            "mean": _num(mean),
            "per_class": {c: _num(v) for c, v in zip(CATEGORIES, per)},
            "mean_present": _num(np.mean(per[present])) if present.any() else None,
        }
    g = b.grids
    d_any, s_any = len(g.degrees) - 1, len(g.cm) - 1

    def curve(thresholds: np.ndarray, per_class: np.ndarray) -> dict[str, Any]:
        out: dict[str, Any] = {"thresholds": _nums(thresholds)}
        for c, row in zip(CATEGORIES, per_class):
            out[c] = _nums(row)
        out["mean"] = _nums(per_class.mean(axis=0))
        return out

    record = {
        "schema": SCHEMA_NAME,
        "version": SCHEMA_VERSION,
        "label": res.label,
        "flavor": b.flavor,
        "iou_mode": b.iou_mode,
        "pose_iou_gate": POSE_IOU_GATE,
        "metrics": metrics,
        "mean": {k: v["mean"] for k, v in metrics.items()},
        "curves": {
            "iou": curve(g.iou, b.iou_ap),
            "rotation": {**curve(g.degrees[:-1], b.pose_ap[:, :-1, s_any]), "at_cm": float(g.cm[s_any])},
            "translation": {
                **curve(g.cm[:-1], b.pose_ap[:, d_any, :-1]),
                "at_degrees": float(g.degrees[d_any]),
            },
        },
        "pose_grid": {
            "degrees": _nums(g.degrees),
            "cm": _nums(g.cm),
            **{c: _nums(b.pose_ap[k]) for k, c in enumerate(CATEGORIES)},
        },
        "counts": {
            c: {"gt": int(b.n_gt[k]), "pred": int(b.n_pred[k]), "gt_after_iou_gate": int(b.n_pose_gt[k])}
            for k, c in enumerate(CATEGORIES)
        },
        "n_frames": b.n_frames,
        "warnings": res.warnings,
        "sources": res.sources,
        "reconstruction": None,
    }
    if res.reconstruction is not None:
        r = res.reconstruction
        record["reconstruction"] = {
            "chamfer": r.chamfer,
            "chamfer_x100": {k: (None if v is None else v * 100) for k, v in r.chamfer.items()},
            "psnr": r.psnr,
            "n_pairs": r.n_pairs,
            "convention": "squared distances, mean per direction, summed; canonical frame (unit bbox diagonal)",
            "note": r.n_points_note,
        }
    return record


def write_json(path: str | os.PathLike, record: dict[str, Any]) -> None:
    from shapo_cli.io.atomic import write_text_atomic

    write_text_atomic(path, json.dumps(record, indent=1, allow_nan=False) + "\n")


def read_json(path: str | os.PathLike) -> dict[str, Any]:
    """Read an evaluation record written by ``--json``; errors name the file."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ShapoError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ShapoError(f"{path}: not a readable JSON file ({exc})") from None
    if not isinstance(data, dict) or data.get("schema") != SCHEMA_NAME or "metrics" not in data:
        raise ShapoError(f"{path}: not a shapo evaluation record (schema {SCHEMA_NAME!r}; written by --json)")
    return data


def _fmt(v: float | None) -> str:
    return "—" if v is None else f"{100 * v:.1f}"


def print_table(record: dict[str, Any], console: Console | None = None, title: str | None = None) -> None:
    """Per-class and mean AP (in %) at the nine points, Table 1's six first, plus the warnings."""
    from rich import box
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    n_gt = sum(v["gt"] for v in record["counts"].values())
    n_pred = sum(v["pred"] for v in record["counts"].values())
    table = Table(
        title=title or "NOCS benchmark — average precision (%)",
        caption=f"flavour {record['flavor']} · {IOU_MODE_TEXT[record['iou_mode']]} · "
        f"{record['n_frames']} frames, {n_gt} GT, {n_pred} predictions",
        box=box.SIMPLE_HEAD,
        show_edge=False,
        collapse_padding=True,
        pad_edge=False,
    )
    table.add_column("class", min_width=6, no_wrap=True)
    for k in TABLE_KEYS:
        table.add_column(HEADERS[k], justify="right", width=5, no_wrap=True)
    table.add_column("GT", justify="right", style="dim")
    for c in CATEGORIES:
        row = (_fmt(record["metrics"][k]["per_class"][c]) for k in TABLE_KEYS)
        table.add_row(c, *row, str(record["counts"][c]["gt"]))
    table.add_section()
    table.add_row("mean", *(_fmt(record["metrics"][k]["mean"]) for k in TABLE_KEYS), str(n_gt), style="bold")
    if any(v["gt"] == 0 for v in record["counts"].values()) and n_gt:
        # the published mean counts classes without ground truth as 0 (or NaN); show the other mean beside it
        row = (_fmt(record["metrics"][k]["mean_present"]) for k in TABLE_KEYS)
        table.add_row("mean*", *row, "", style="dim")
        table.caption += " · mean* = over classes with GT"
    console.print(table)
    rec = record.get("reconstruction")
    if rec:
        rt = Table(title="Reconstruction — Chamfer distance (×10⁻²) and texture PSNR (dB)")
        rt.add_column("")
        for c in (*CATEGORIES, "mean"):
            rt.add_column(c, justify="right")
        rt.add_row(
            "CD",
            *(
                "—" if rec["chamfer_x100"][c] is None else f"{rec['chamfer_x100'][c]:.3f}"
                for c in (*CATEGORIES, "mean")
            ),
        )
        rt.add_row(
            "PSNR",
            *("—" if rec["psnr"][c] is None else f"{rec['psnr'][c]:.2f}" for c in (*CATEGORIES, "mean")),
        )
        console.print(rt)
    for w in record.get("warnings", []):
        ex = f" (e.g. {', '.join(map(str, w['examples'][:3]))})" if w.get("examples") else ""
        console.print(f"[yellow]warning[/]: {w['count']} × {w['message']}{ex}")


def plot_curves(record: dict[str, Any], path: str | os.PathLike) -> None:
    """AP-vs-threshold PNG (3D IoU, rotation, translation), per class and mean, like the paper's mAP figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from shapo_cli.io.atomic import atomic_path

    curves = record["curves"]
    fig, axes = plt.subplots(1, 3, figsize=(10, 3.6))
    panels = [
        ("iou", "3D IoU", "IoU threshold (%)", 100.0, (0, 100)),
        ("rotation", "Rotation (any translation)", "degrees", 1.0, (0, 60)),
        ("translation", "Translation (any rotation)", "cm", 1.0, (0, 10)),
    ]
    for ax, (key, title, xlabel, xscale, xlim) in zip(axes, panels):
        cur = curves[key]
        x = np.array(cur["thresholds"], dtype=float) * xscale
        for c in (*CATEGORIES, "mean"):
            y = np.array([np.nan if v is None else 100 * v for v in cur[c]], dtype=float)
            style = {"color": "k", "linestyle": "--", "linewidth": 2.0} if c == "mean" else {"linewidth": 1.2}
            ax.plot(x, y, label=c, **style)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel(xlabel)
        ax.set_xlim(*xlim)
        ax.set_ylim(0, 100)
        ax.grid(True, alpha=0.4)
    axes[0].set_ylabel("average precision (%)")
    axes[2].legend(loc="lower right", fontsize="small")
    fig.suptitle(f"flavour {record['flavor']}, {record['iou_mode']} IoU", fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)


def print_comparison(records: Sequence[tuple[str, dict[str, Any]]], console: Console | None = None) -> None:
    """Several evaluation records side by side: one row per run, mean AP (%) at the nine points."""
    from rich import box
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    modes = {(r["flavor"], r["iou_mode"]) for _, r in records}
    caption = None
    if len(modes) == 1:
        flavor, iou_mode = next(iter(modes))
        caption = f"flavour {flavor} · {IOU_MODE_TEXT[iou_mode]}"
    table = Table(
        title="Runs compared — mean average precision (%)",
        caption=caption,
        box=box.SIMPLE_HEAD,
        show_edge=False,
        collapse_padding=True,
        pad_edge=False,
    )
    table.add_column("run", overflow="fold", min_width=8)
    if len(modes) > 1:
        table.add_column("mode", no_wrap=True)
    for k in TABLE_KEYS:
        table.add_column(HEADERS[k], justify="right", width=5, no_wrap=True)
    for name, rec in records:
        mode = [f"{rec['flavor']}/{rec['iou_mode'][:4]}"] if len(modes) > 1 else []
        table.add_row(name, *mode, *(_fmt(rec["metrics"][k]["mean"]) for k in TABLE_KEYS))
    console.print(table)
    if len(modes) > 1:
        console.print(
            "[yellow]warning[/]: the runs use different flavours or IoU modes; their numbers are not comparable"
        )
