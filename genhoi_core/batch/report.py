"""``DIR/report.html``: a self-contained visual report of a batch folder (PNGs beside it, no server).

Charts (matplotlib, Agg) go into ``DIR/report/``: the MuJoCo plausibility rate
and the text-compliance rate per object and per prompt, histograms of the
maximum hand/body penetration and of the mean object tracking error, and a
contact sheet (thumbnails) of the best and the worst items. "Best" ranks the
plausible items first, then by penetration + tracking error (cm); items without
a sequence (errors, failures) are listed in a table, not ranked.
"""

from __future__ import annotations

import html
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from genhoi_core.batch.index import INDEX_NAME, read_index
from genhoi_core.fileio import atomic_write_text

REPORT_NAME = "report.html"
CHARTS_DIR = "report"
SHEET_ITEMS = 6  # thumbnails in each of the best / worst rows
_DPI = 100
_BAR_RGB = (0.20, 0.45, 0.85)
_TEXT_WIDTH = 38  # characters of a prompt shown as a bar label
_LABEL_INSIDE_PCT = 85.0  # bars longer than this carry their label inside


def _finite(values) -> list[float]:
    return [float(v) for v in values if v is not None and math.isfinite(float(v))]


def _badness(row: dict) -> float:
    """Lower is better: implausible items rank after every plausible one."""
    metrics = row.get("metrics") or {}
    penetration = metrics.get("max_penetration_cm")
    tracking = metrics.get("tracking_position_error_mean_cm")
    score = sum(v if v is not None and math.isfinite(v) else 100.0 for v in (penetration, tracking))
    return score + (0.0 if row.get("plausible") else 1e6)


def _figure(width_in: float, height_in: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=_DPI)
    FigureCanvasAgg(fig)
    return fig


def _rate_chart(path: Path, title: str, groups: dict[str, list[bool]]) -> None:
    labels = sorted(groups)
    rates = [100.0 * np.mean(groups[k]) for k in labels]
    fig = _figure(5.6, 0.9 + 0.32 * len(labels))
    ax = fig.add_subplot(1, 1, 1)
    y = np.arange(len(labels))
    ax.barh(y, rates, color=_BAR_RGB)
    short = [k if len(k) <= _TEXT_WIDTH else k[:_TEXT_WIDTH - 1] + "…" for k in labels]
    ax.set_yticks(y, [f"{s}  (n={len(groups[k])})" for s, k in zip(short, labels)], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlim(0, 100)
    ax.set_xlabel("% of items")
    ax.set_title(title, fontsize=10)
    for yi, rate in zip(y, rates):
        inside = rate > _LABEL_INSIDE_PCT  # a label past the bar's end would leave the axes
        ax.text(rate - 1 if inside else rate + 1, yi, f"{rate:.0f}%", va="center", fontsize=8,
                ha="right" if inside else "left", color="white" if inside else "black")
    fig.tight_layout()
    fig.savefig(path)


def _histogram(path: Path, title: str, values: list[float], unit: str) -> None:
    fig = _figure(4.8, 3.0)
    ax = fig.add_subplot(1, 1, 1)
    if values:
        ax.hist(values, bins=min(30, max(5, len(values) // 2)), color=_BAR_RGB)
        ax.axvline(float(np.median(values)), color="k", linestyle="--", linewidth=1,
                   label=f"median {np.median(values):.2f} {unit}")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no finite values", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel(unit)
    ax.set_ylabel("items")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)


def _cm(metrics: dict, name: str) -> str:
    value = metrics.get(name)
    return "n/a" if value is None else f"{value:.1f} cm"


def _sheet_html(title: str, rows: list[dict]) -> str:
    cells = []
    for row in rows:
        metrics = row.get("metrics") or {}
        caption = (f"<b>{html.escape(row['object'])}</b> seed {row['seed']}<br>{html.escape(row['prompt'])}<br>"
                   f"{html.escape(row['verdict'])}; penetration {_cm(metrics, 'max_penetration_cm')}, "
                   f"tracking {_cm(metrics, 'tracking_position_error_mean_cm')}")
        image = (f'<img src="{html.escape(row["thumbnail"])}" alt="{html.escape(row["key"])}">'
                 if row.get("thumbnail") else "<div class='noimg'>no thumbnail</div>")
        cells.append(f"<figure>{image}<figcaption>{caption}</figcaption></figure>")
    return f"<h3>{html.escape(title)}</h3><div class='sheet'>{''.join(cells) or '<p>none</p>'}</div>"


_STYLE = """body{font-family:sans-serif;margin:24px;max-width:1200px}img{max-width:100%}
.charts{display:flex;flex-wrap:wrap;gap:12px;align-items:flex-start}.sheet{display:flex;flex-wrap:wrap;gap:10px}
figure{margin:0;width:360px;font-size:11px}figure img{width:360px;border:1px solid #ccc}
table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px}
.na{color:#a33}"""


def write_report(folder) -> Path:
    """Write ``folder/report.html`` and its charts from ``folder/index.jsonl``; returns the HTML path."""
    folder = Path(folder)
    rows = read_index(folder / INDEX_NAME)
    charts = folder / CHARTS_DIR
    charts.mkdir(exist_ok=True)
    generated = [r for r in rows if r["status"] in ("kept", "discarded")]
    by_object, by_prompt = defaultdict(list), defaultdict(list)
    comply_object, comply_prompt = defaultdict(list), defaultdict(list)
    for row in generated:
        by_object[row["object"]].append(bool(row["plausible"]))
        by_prompt[row["prompt"]].append(bool(row["plausible"]))
        if row.get("compliance"):
            comply_object[row["object"]].append(bool(row["compliance"]["passed"]))
            comply_prompt[row["prompt"]].append(bool(row["compliance"]["passed"]))
    images = []
    if generated:
        for name, title, groups in (("plausible_by_object.png", "MuJoCo plausible, per object", by_object),
                                    ("plausible_by_prompt.png", "MuJoCo plausible, per prompt", by_prompt),
                                    ("compliant_by_object.png", "text compliance, per object", comply_object),
                                    ("compliant_by_prompt.png", "text compliance, per prompt", comply_prompt)):
            if groups:
                _rate_chart(charts / name, title, groups)
                images.append(f"{CHARTS_DIR}/{name}")
        pen = _finite((r.get("metrics") or {}).get("max_penetration_cm") for r in generated)
        track = _finite((r.get("metrics") or {}).get("tracking_position_error_mean_cm") for r in generated)
        _histogram(charts / "penetration_hist.png", "max penetration per item", pen, "cm")
        _histogram(charts / "tracking_hist.png", "mean object tracking error per item", track, "cm")
        images += [f"{CHARTS_DIR}/penetration_hist.png", f"{CHARTS_DIR}/tracking_hist.png"]
    ranked = sorted(generated, key=_badness)
    half = min(SHEET_ITEMS, (len(ranked) + 1) // 2)  # a small job splits its items between the two rows
    best, worst = ranked[:half], ranked[half:][::-1][:SHEET_ITEMS]
    counts = defaultdict(int)
    for row in rows:
        counts[row["status"]] += 1
    plausible = sum(bool(r["plausible"]) for r in generated)
    compliance_note = "" if comply_object else (
        "<p class='na'>Text compliance: not available (no item has a compliance result; it needs "
        "genhoi_core.metrics.compliance and the interaction registry).</p>")
    problems = [r for r in rows if r["status"] in ("error", "failed")]
    problem_rows = "".join(f"<tr><td>{html.escape(r['object'])}</td><td>{html.escape(r['prompt'])}</td>"
                           f"<td>{r['seed']}</td><td>{r['status']}</td><td>{html.escape('; '.join(r['reasons']))}"
                           f"</td></tr>" for r in problems)
    body = [f"<h1>genhoi batch report: {html.escape(folder.name)}</h1>",
            f"<p>{len(rows)} items: {counts['kept']} kept, {counts['discarded']} discarded (implausible), "
            f"{counts['error']} refused input, {counts['failed']} failed. MuJoCo plausible: {plausible} of "
            f"{len(generated)} generated ({100.0 * plausible / max(len(generated), 1):.0f}%).</p>",
            compliance_note,
            "<div class='charts'>" + "".join(f'<img src="{src}" alt="{src}">' for src in images) + "</div>",
            _sheet_html("Best items", best), _sheet_html("Worst items", worst)]
    if problems:
        body.append("<h3>Errors and failures</h3><table><tr><th>object</th><th>prompt</th><th>seed</th>"
                    f"<th>status</th><th>reason</th></tr>{problem_rows}</table>")
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>genhoi batch report</title>"
            f"<style>{_STYLE}</style></head><body>{''.join(body)}</body></html>\n")
    return atomic_write_text(folder / REPORT_NAME, page)
