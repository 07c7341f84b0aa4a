"""Batch datasets: ``genhoi batch SPEC --out DIR`` on Ray, only verified sequences kept.

* :mod:`~genhoi_core.batch.spec`: the SPEC file (objects x prompts x seeds, options);
* :mod:`~genhoi_core.batch.worker`: the Ray actor body (models loaded once per worker);
* :mod:`~genhoi_core.batch.runner`: the driver (chunks, retries, resume, the output folder);
* :mod:`~genhoi_core.batch.index`: ``index.jsonl``, one row per item;
* :mod:`~genhoi_core.batch.dataset`: reading the folder back, the flat numpy export;
* :mod:`~genhoi_core.batch.report`: ``report.html`` with charts and a contact sheet.

Ray is imported only when a job runs.
"""

from genhoi_core.batch.dataset import export_flat, iter_sequences, load_flat, read_rows
from genhoi_core.batch.index import INDEX_NAME, BatchIndex, read_index
from genhoi_core.batch.report import write_report
from genhoi_core.batch.runner import BatchSummary, RunnerConfig, run_batch
from genhoi_core.batch.spec import BatchItem, BatchOptions, BatchSpec, BatchSpecError, load_spec

__all__ = ["BatchIndex", "BatchItem", "BatchOptions", "BatchSpec", "BatchSpecError", "BatchSummary", "INDEX_NAME",
           "RunnerConfig", "export_flat", "iter_sequences", "load_flat", "load_spec", "read_index", "read_rows",
           "run_batch", "write_report"]
