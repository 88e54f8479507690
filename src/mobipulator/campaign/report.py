"""The report of a campaign: PNG plots and a Markdown summary from a results table.

Files written into the output folder:

- ``success_rate.png``: the share of runs that reached the goal, per scenario and mode;
- ``error_cdf.png``: the cumulative distribution of the final sheet position error, per mode;
- ``error_vs_parameters.png``: the final error against each varied parameter (one panel each);
- ``summary.md``: per scenario and mode the counts of every status and the error's median,
  95th percentile and maximum; per varied parameter its rank correlation with the error (the
  parameters that break a plan stand out); the most frequent error and violation texts.

The plots take the table only; nothing here simulates.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mobipulator.atomic import atomic_path, atomic_write_text, check_output_dir
from mobipulator.campaign.run import KEY_COLUMNS, RESULT_COLUMNS, STATUSES, RowStatus
from mobipulator.campaign.spec import MODES
from mobipulator.errors import InvalidValueError

#: Errors below this [m] are drawn at it on the log axes (the ideal model's rounding, ~1e-16).
ERROR_FLOOR_M = 1e-9


@dataclass(frozen=True)
class Report:
    """The files :func:`write_report` wrote."""

    folder: Path
    files: tuple[Path, ...]


def _columns(table: Any) -> dict[str, list[Any]]:
    return {n: table.column(n).to_pylist() for n in table.schema.names}


def parameter_names(names: list[str]) -> list[str]:
    """The table's parameter columns: those between the key and the result columns."""
    fixed = {n for n, _ in (*KEY_COLUMNS, *RESULT_COLUMNS)} | {"spec_hash"}
    return [n for n in names if n not in fixed]


def _floats(values: list[Any]) -> np.ndarray:
    return np.array([np.nan if v is None else float(v) for v in values], dtype=float)


def _ranks(x: np.ndarray) -> np.ndarray:
    order = np.argsort(x, kind="stable")
    r = np.empty(len(x))
    r[order] = np.arange(len(x), dtype=float)
    # ties get their mean rank
    for v in np.unique(x):
        m = x == v
        if m.sum() > 1:
            r[m] = r[m].mean()
    return r


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation of the finite pairs (NaN when fewer than 3 or constant)."""
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3:
        return math.nan
    rx, ry = _ranks(x[ok]), _ranks(y[ok])
    if rx.std() == 0 or ry.std() == 0:
        return math.nan
    return float(np.corrcoef(rx, ry)[0, 1])


def write_report(table: Any, folder: str | Path) -> Report:
    """Write the plots and ``summary.md`` of a results ``table`` (``pyarrow.Table``) in
    ``folder`` (created if needed)."""
    out = check_output_dir(folder, "-o")
    cols = _columns(table)
    if not table.num_rows:
        raise InvalidValueError("results", 0, "a results table with at least one row")
    params = [p for p in parameter_names(list(cols)) if _is_numeric(cols[p])]
    files = [
        _success_plot(cols, out / "success_rate.png"),
        _cdf_plot(cols, out / "error_cdf.png"),
    ]
    if params:
        files.append(_parameter_plot(cols, params, out / "error_vs_parameters.png"))
    summary = out / "summary.md"
    atomic_write_text(summary, summary_markdown(table, [f.name for f in files]))
    files.append(summary)
    return Report(out, tuple(files))


def _is_numeric(values: list[Any]) -> bool:
    return all(v is None or isinstance(v, (int, float)) for v in values)


def _modes(cols: dict[str, list[Any]]) -> list[str]:
    present = set(cols["mode"])
    return [m for m in MODES if m in present] + sorted(present - set(MODES))


def _scenarios(cols: dict[str, list[Any]]) -> list[str]:
    by_index: dict[str, int] = {}
    for s, i in zip(cols["scenario"], cols["scenario_index"], strict=True):
        by_index.setdefault(s, i)
    return sorted(by_index, key=lambda s: by_index[s])


def _save(fig: Any, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp)


def _figure(width: float, height: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=100, layout="constrained")


def _success_plot(cols: dict[str, list[Any]], path: Path) -> Path:
    scenarios, modes = _scenarios(cols), _modes(cols)
    fig = _figure(max(5.0, 1.2 * len(scenarios) + 2), 4.0)
    ax = fig.add_subplot()
    width = 0.8 / len(modes)
    x = np.arange(len(scenarios))
    for k, mode in enumerate(modes):
        rates = []
        for s in scenarios:
            sel = [
                st
                for st, sc, m in zip(cols["status"], cols["scenario"], cols["mode"], strict=True)
                if sc == s and m == mode
            ]
            rates.append(sel.count(RowStatus.REACHED) / len(sel) if sel else 0.0)
        ax.bar(x + (k - (len(modes) - 1) / 2) * width, rates, width, label=mode)
    ax.set_xticks(x, [Path(s).stem for s in scenarios], rotation=20, ha="right")
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("runs that reached the goal")
    ax.set_title("Success rate per scenario and mode")
    ax.legend()
    _save(fig, path)
    return path


def _cdf_plot(cols: dict[str, list[Any]], path: Path) -> Path:
    fig = _figure(6.0, 4.0)
    ax = fig.add_subplot()
    err = _floats(cols["position_error_m"])
    for mode in _modes(cols):
        sel = np.array([m == mode for m in cols["mode"]])
        e = np.sort(err[sel & np.isfinite(err)])
        if not e.size:
            continue
        y = np.arange(1, e.size + 1) / sel.sum()
        ax.step(np.maximum(e, ERROR_FLOOR_M) * 1000, y, where="post", label=f"{mode} ({e.size})")
    ax.set_xscale("log")
    ax.set_xlabel("final sheet position error [mm] (log)")
    ax.set_ylabel("fraction of runs")
    ax.set_ylim(0, 1.02)
    ax.set_title("Final error, cumulative (runs without a final state never reach 1)")
    ax.legend()
    _save(fig, path)
    return path


def _parameter_plot(cols: dict[str, list[Any]], params: list[str], path: Path) -> Path:
    n = len(params)
    ncol = min(3, n)
    nrow = math.ceil(n / ncol)
    fig = _figure(4.0 * ncol, 3.2 * nrow)
    err = np.maximum(_floats(cols["position_error_m"]), ERROR_FLOOR_M) * 1000
    reached = np.array([s == RowStatus.REACHED for s in cols["status"]])
    for i, p in enumerate(params):
        ax = fig.add_subplot(nrow, ncol, i + 1)
        x = _floats(cols[p])
        for mode in _modes(cols):
            sel = np.array([m == mode for m in cols["mode"]])
            ax.scatter(x[sel & reached], err[sel & reached], s=12, label=f"{mode} reached")
            ax.scatter(
                x[sel & ~reached], err[sel & ~reached], s=18, marker="x", label=f"{mode} not"
            )
        ax.set_yscale("log")
        ax.set_xlabel(p)
        ax.set_ylabel("final error [mm]")
        if i == 0:
            ax.legend(fontsize=7)
    fig.suptitle("Final sheet error against each varied parameter")
    _save(fig, path)
    return path


def summary_markdown(table: Any, figures: Sequence[str] = ()) -> str:
    """The summary as Markdown text."""
    cols = _columns(table)
    meta = table.schema.metadata or {}
    name = meta.get(b"campaign", b"").decode() or "campaign"
    hashes = sorted({h for h in cols.get("spec_hash", []) if h})
    lines = [f"# Campaign {name}", ""]
    lines.append(f"{table.num_rows} rows; spec hash {', '.join(hashes) or 'unknown'}.")
    lines.append("")
    head = ["scenario", "mode", "runs", "reached", *STATUSES[1:], "median mm", "p95 mm", "max mm"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    err = _floats(cols["position_error_m"]) * 1000
    for s in _scenarios(cols):
        for mode in _modes(cols):
            sel = np.array(
                [
                    sc == s and m == mode
                    for sc, m in zip(cols["scenario"], cols["mode"], strict=True)
                ]
            )
            if not sel.any():
                continue
            st = Counter(x for x, ok in zip(cols["status"], sel, strict=True) if ok)
            n = int(sel.sum())
            e = err[sel & np.isfinite(err)]
            stats = [f"{np.median(e):.3g}", f"{np.percentile(e, 95):.3g}", f"{e.max():.3g}"]
            if not e.size:
                stats = ["-", "-", "-"]
            reached = f"{st['reached']} ({100 * st['reached'] / n:.0f} %)"
            cells = [s, mode, str(n), reached, *(str(st[k]) for k in STATUSES[1:]), *stats]
            lines.append("| " + " | ".join(cells) + " |")
    params = [p for p in parameter_names(list(cols)) if _is_numeric(cols[p])]
    if params:
        lines += ["", "## Parameters against the final error", ""]
        lines.append(
            "Spearman rank correlation of each varied parameter with the final sheet position "
            "error, per mode (|rho| near 1: the parameter drives the error)."
        )
        lines.append("")
        modes = _modes(cols)
        lines += ["| parameter | " + " | ".join(modes) + " |", "|---|" + "---|" * len(modes)]
        for p in params:
            x = _floats(cols[p])
            rhos = []
            for mode in modes:
                sel = np.array([m == mode for m in cols["mode"]])
                r = spearman(x[sel], err[sel])
                rhos.append("-" if math.isnan(r) else f"{r:+.2f}")
            lines.append(f"| {p} | " + " | ".join(rhos) + " |")
    for column, title in (("violation", "Violations"), ("error", "Errors")):
        counts = Counter(v for v in cols[column] if v)
        if counts:
            lines += ["", f"## {title} (most frequent)", ""]
            lines += [f"- {n} x {text}" for text, n in counts.most_common(5)]
    if figures:
        lines += ["", "## Figures", ""]
        lines += [f"![{f}]({f})" for f in figures]
    return "\n".join(lines) + "\n"
