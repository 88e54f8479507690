"""campaign report: plots and a summary that agree with the table; load() from Python."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from mobipulator.campaign import load
from mobipulator.campaign.report import spearman, summary_markdown
from mobipulator.cli import main


def _with_failures(table: Any) -> Any:
    """The serial table with two rows turned into a miss and an error (for the counts)."""
    import pyarrow as pa

    rows = table.to_pylist()
    rows[1].update(status="missed", position_error_m=0.02)
    rows[2].update(status="error", position_error_m=None, error="RuntimeError: boom")
    return pa.Table.from_pylist(rows, schema=table.schema)


def test_report_files_and_counts(
    serial_table: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import pyarrow.parquet as pq

    results = tmp_path / "results.parquet"
    pq.write_table(_with_failures(serial_table), results)
    folder = tmp_path / "report"
    assert main(["campaign", "report", str(results), "-o", str(folder)]) == 0
    printed = capsys.readouterr().out.split()
    names = ["success_rate.png", "error_cdf.png", "error_vs_parameters.png", "summary.md"]
    assert [Path(p).name for p in printed] == names
    for name in names[:3]:
        with Image.open(folder / name) as im:
            assert im.size[0] > 300 and im.size[1] > 200
            assert len(np.unique(np.asarray(im.convert("L")))) > 10  # something is drawn
    md = (folder / "summary.md").read_text()
    rows = load(results).to_pylist()
    a4 = [r for r in rows if r["scenario_index"] == 0 and r["mode"] == "open-loop"]
    st = Counter(r["status"] for r in a4)
    assert st == {"reached": 3, "missed": 1}
    label = a4[0]["scenario"]
    line = next(x for x in md.splitlines() if x.startswith(f"| {label} | open-loop |"))
    assert "| 4 | 3 (75 %) | 1 | 0 | 0 | 0 | 0 |" in line
    assert "1 x RuntimeError: boom" in md
    for p in ("margins.desk", "jitter(robot.start)[0]"):
        assert f"| {p} |" in md


def test_spearman_against_numpy() -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(size=40)
    y = x**3 + 0.1 * rng.normal(size=40)
    rank = lambda v: np.argsort(np.argsort(v))  # noqa: E731 - no ties here
    assert spearman(x, y) == pytest.approx(np.corrcoef(rank(x), rank(y))[0, 1])
    assert spearman(x, -np.exp(x)) == pytest.approx(-1.0)
    assert np.isnan(spearman(x[:2], y[:2]))


def test_load_from_python(serial_table: Any, tmp_path: Path) -> None:
    import pyarrow.csv as pcsv

    csv = tmp_path / "t.csv"
    pcsv.write_csv(serial_table, csv)
    back = load(csv)
    assert back.num_rows == serial_table.num_rows
    assert back.cast(serial_table.schema).equals(serial_table)
    assert "# Campaign" in summary_markdown(back)
    with pytest.raises(Exception, match="path = "):
        load(tmp_path / "missing.parquet")
