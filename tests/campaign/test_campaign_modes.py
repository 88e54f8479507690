"""The open loop through the friction model and the closed loop, in a campaign: physics and
camera seeded by the run, the same rows in this process and in a worker process."""

from __future__ import annotations

from pathlib import Path

from campaign_support import comparable, require_module

from mobipulator.campaign import PoolBackend, SerialBackend, load, run_campaign, spec_from_dict

SPEC = {
    "name": "friction-closed",
    "scenarios": ["default"],
    "runs": 1,
    "seed": 3,
    "mode": ["open-loop", "closed-loop"],
    "vary": {
        "physics.model": {"choice": ["friction"]},
        "physics.step": {"choice": [0.02]},
        "physics.mu_sheet_desk": {"uniform": [0.1, 0.2]},
    },
}


def test_friction_open_loop_and_closed_loop(tmp_path: Path) -> None:
    require_module("pyarrow")
    spec = spec_from_dict(SPEC, "modes")
    run_campaign(spec, tmp_path / "serial.parquet", SerialBackend(), progress=False)
    run_campaign(spec, tmp_path / "pool.parquet", PoolBackend(1), progress=False)
    serial = load(tmp_path / "serial.parquet")
    assert comparable(load(tmp_path / "pool.parquet")).equals(comparable(serial))
    open_row, closed_row = serial.to_pylist()
    assert (open_row["mode"], closed_row["mode"]) == ("open-loop", "closed-loop")
    assert 0.1 <= open_row["physics.mu_sheet_desk"] <= 0.2
    for row in (open_row, closed_row):
        assert row["error"] == "" or row["status"] != "reached"
        assert row["slip_sheet_on_desk_m"] > 0.01  # the friction model slides the sheet
        assert row["position_error_m"] is not None
    assert open_row["replans"] is None and closed_row["replans"] is not None
    assert closed_row["corrections"] is not None and closed_row["segments"] >= 1
