"""Validation of a detector: the NOCS benchmark mAP of its detections on cached frames (``evaluate_detector``),
and the per-epoch callback the training loop calls (``Validator``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from shapo_cli.detect.config import DetectConfig
from shapo_cli.detect.data import DetectionDataset, collate
from shapo_cli.detect.decode import detect_batch
from shapo_cli.detect.model import ShapoDetector
from shapo_cli.types import FramePoses

#: mAP points recorded at validation (keys of ``evaluate.benchmark.HEADLINE``).
VAL_POINTS = ("iou25", "iou50", "5deg5cm", "5deg10cm", "10deg5cm", "10deg10cm")


def evaluate_detector(
    model: ShapoDetector,
    dataset: DetectionDataset,
    cfg: DetectConfig,
    max_frames: int | None = None,
    batch: int = 4,
    precision: str = "fp32",
) -> tuple[dict[str, float], list[FramePoses]]:
    """Detect on every (cached, unaugmented) frame and score with the NOCS benchmark -> ({point: mAP}, preds).

    The scores: ``VAL_POINTS`` as fractions (NaN, a class never seen, counts as 0) and
    ``mean_iou50_10deg10cm``."""
    from shapo_cli.detect.data import make_sample
    from shapo_cli.evaluate.benchmark import evaluate_frames
    from shapo_cli.evaluate.sources import frame_result_from_poses

    frames = dataset.frames[:max_frames] if max_frames else dataset.frames
    preds: list[FramePoses] = []
    for i in range(0, len(frames), batch):
        chunk = frames[i : i + batch]
        b = collate([make_sample(f, cfg, None) for f in chunk])
        preds += detect_batch(
            model,
            b["color"],
            b["depth"],
            [f.geometry for f in chunk],
            cfg.decode,
            [f.frame_id for f in chunk],
            precision,
            rotation_frame=cfg.targets.rotation_frame,
        )
    results = [frame_result_from_poses(f.frame_id, f.gt, p) for f, p in zip(frames, preds, strict=True)]
    bench = evaluate_frames(results)
    scores = {k: bench.point(k)[0] for k in VAL_POINTS}
    scores = {k: (0.0 if math.isnan(v) else float(v)) for k, v in scores.items()}
    scores["mean_iou50_10deg10cm"] = 0.5 * (scores["iou50"] + scores["10deg10cm"])
    return scores, preds


@dataclass(frozen=True, eq=False)
class Validator:
    """The training loop's end-of-epoch callback: ``validator(model)`` -> the scores of ``evaluate_detector`` on
    ``dataset`` (the loop picks ``cfg.train.val_metric`` from them for early stopping and the best checkpoint)."""

    dataset: DetectionDataset
    cfg: DetectConfig
    precision: str = "fp32"

    def __len__(self) -> int:
        return len(self.dataset)

    def __call__(self, model: ShapoDetector) -> dict[str, float]:
        scores, _ = evaluate_detector(model, self.dataset, self.cfg, precision=self.precision)
        return scores


__all__ = ["VAL_POINTS", "Validator", "evaluate_detector"]
