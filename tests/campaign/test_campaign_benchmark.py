"""benchmarks/campaign.py runs (tiny) and finds every backend's table equal to the serial one."""

from __future__ import annotations

import subprocess
import sys

from campaign_support import ROOT, require_module


def test_campaign_benchmark_tiny() -> None:
    require_module("distributed")
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benchmarks" / "campaign.py"),
            "--runs",
            "1",
            "--noop-runs",
            "4",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    for backend in ("| serial |", "| pool (2 processes) |", "| Dask LocalCluster (2 workers) |"):
        assert backend in out, out
    assert "| `--dask local` (2 workers): start-up, run, close |" in out, out
    assert "| NO |" not in out and out.count("| yes |") == 4, out
    assert "ms per run" in out
