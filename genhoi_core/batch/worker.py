"""One batch worker: the models loaded once, then items generated, checked and pictured.

:class:`BatchWorker` is a plain class; :mod:`genhoi_core.batch.runner` turns it
into a Ray actor, so one process holds one pipeline for the whole job instead
of reloading it per sequence. Everything an item produces (the sequence, its
MuJoCo report, metrics, a thumbnail PNG) goes back to the driver, which alone
writes the output folder: workers need no shared filesystem with it.
"""

from __future__ import annotations

import inspect
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from genhoi_core.batch.spec import BatchItem, BatchOptions
from genhoi_core.errors import GenHOIError

THUMB_SIZE_PX = (180, 180)  # per panel of the 3-panel thumbnail (contact sheet of the report)
_THUMB_FRAMES = (1 / 6, 1 / 2, 5 / 6)  # thumbnail frames as fractions of the sequence
REPORT_METRICS = ("max_penetration_cm", "mean_penetration_cm", "frames_over_threshold",
                  "object_floor_penetration_max_cm", "floating_frames", "contact_label_agreement",
                  "foot_sliding_cm_per_frame", "tracking_position_error_mean_cm",
                  "tracking_position_error_max_cm", "tracking_rotation_error_mean_deg")  # copied into the index


@dataclass
class ItemResult:
    """What a worker returns for one item: an index row (without paths), the sequence and a thumbnail."""

    row: dict
    sequence: object | None  # HOISequence, or None when the item errored
    thumbnail_png: bytes | None


class BatchWorker:
    """Loads the pipeline once; :meth:`run` generates a chunk of items."""

    def __init__(self, *, options: BatchOptions, weights_dir: str | None = None, device: str = "cpu",
                 torch_threads: int = 1, thumbnails: bool = True):
        import torch

        from genhoi_core.models.guidance import GuidanceConfig
        from genhoi_core.pipeline import GenHOIPipeline, SamplerOptions

        # One worker per core: more intra-op threads per worker would only fight over the cores.
        torch.set_num_threads(int(torch_threads))
        started = time.perf_counter()
        self.pipeline = GenHOIPipeline.from_pretrained(weights_dir, device=device)
        self.load_s = time.perf_counter() - started
        self.options = options
        self.sampler = SamplerOptions(name=options.sampler, steps=options.steps,
                                      guidance=GuidanceConfig(enabled=options.guidance))
        # Best-of-N with the MuJoCo verifier inside the pipeline where it has one (`verify_physics`);
        # otherwise one sample per item, checked here.
        params = inspect.signature(self.pipeline.generate).parameters
        self.verify_kwargs = {}
        if "candidates" in params and "verify_physics" in params:
            self.verify_kwargs = {"candidates": options.candidates, "verify_physics": True}
        self.thumbnails = thumbnails
        self._classifier = None

    def ready(self) -> dict:
        """Called once after start: the worker's pid and model load time (fails fast on bad weights)."""
        return {"pid": os.getpid(), "load_s": round(self.load_s, 3)}

    def run(self, items: list[BatchItem], paths: list[str], *meshes) -> list[ItemResult]:
        """Generate ``items``; ``meshes[i]`` is the ObjectMesh of ``paths[i]``.

        The meshes come as separate arguments so that Ray resolves them from its
        object store. Bad input gives an ``error`` row; anything else raises.
        """
        by_path = dict(zip(paths, meshes))
        return [self._one(item, by_path[item.object_path]) for item in items]

    def _one(self, item: BatchItem, mesh) -> ItemResult:
        from genhoi_core.metrics import evaluate_sequence

        started = time.perf_counter()
        row = {"key": item.key, "object": item.object_name, "object_path": item.object_path,
               "prompt": item.prompt, "seed": item.seed, "worker_pid": os.getpid()}
        try:
            kwargs = {"seed": item.seed, "num_frames": self.options.frames, "sampler": self.sampler,
                      "motion_source": None if self.options.motion_source == "default" else self.options.motion_source}
            kwargs.update(self.verify_kwargs)
            result = self.pipeline.generate(item.prompt, mesh, **kwargs)
            seq = result.sequence
            seq.object_mesh_uri = item.object_path
            report = getattr(result, "report", None)
            if report is None:
                from genhoi_core.simulation import check_plausibility

                report = check_plausibility(seq)
        except GenHOIError as err:
            row.update(status="error", verdict="error", plausible=False, reasons=[str(err)],
                       seconds=round(time.perf_counter() - started, 3))
            return ItemResult(row, None, None)
        report_dict = report.to_dict()
        row.update(verdict=report.verdict, plausible=bool(report.plausible), reasons=list(report.reasons),
                   metrics={k: report_dict[k] for k in REPORT_METRICS},
                   geometric_metrics=evaluate_sequence(seq), compliance=self._compliance(seq),
                   candidates=len(getattr(result, "candidates", None) or [None]),
                   timings_s={k: round(v, 3) for k, v in result.timings_s.items()})
        checked = time.perf_counter()
        thumbnail = self._thumbnail(seq) if self.thumbnails else None
        row["timings_s"]["thumbnail"] = round(time.perf_counter() - checked, 3)
        row["seconds"] = round(time.perf_counter() - started, 3)
        return ItemResult(row, seq, thumbnail)

    def _compliance(self, seq) -> dict | None:
        """Text compliance (genhoi_core.metrics.compliance), or None where the interaction registry is absent."""
        try:
            from genhoi_core.metrics.compliance import TextClassifier, text_compliance

            if self._classifier is None:
                self._classifier = TextClassifier(self.pipeline.text_encoder)
        except ImportError:
            return None
        result = text_compliance(seq, classifier=self._classifier)
        return {"interaction": result.interaction, "passed": bool(result.passed), "reason": result.reason}

    def _thumbnail(self, seq) -> bytes:
        from genhoi_core.export.render import render_keyframes_png

        frames = sorted({min(seq.num_frames - 1, int(f * seq.num_frames)) for f in _THUMB_FRAMES})
        with tempfile.TemporaryDirectory(prefix="genhoi-thumb-") as tmp:
            path = render_keyframes_png(seq, Path(tmp) / "thumb.png", frames, size_px=THUMB_SIZE_PX)
            return path.read_bytes()
