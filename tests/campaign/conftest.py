"""Fixtures of the campaign tests: the small spec and its serial table, computed once."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from campaign_support import require_module, write_spec

from mobipulator.campaign import CampaignSpec, SerialBackend, load, load_spec, run_campaign


@pytest.fixture(scope="session")
def small_spec(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, CampaignSpec]:
    require_module("pyarrow")
    folder = tmp_path_factory.mktemp("campaign-spec")
    path = write_spec(folder)
    return path, load_spec(path)


@pytest.fixture(scope="session")
def serial_table(
    small_spec: tuple[Path, CampaignSpec], tmp_path_factory: pytest.TempPathFactory
) -> Any:
    """The reference: the small campaign run in this process."""
    out = tmp_path_factory.mktemp("campaign-serial") / "serial.parquet"
    run_campaign(small_spec[1], out, SerialBackend(), progress=False)
    return load(out)
