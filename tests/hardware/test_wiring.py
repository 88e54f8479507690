"""The wiring diagram in docs/build.md is the one the project draws, and it shows the pin map."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

from mobipulator.hardware.wiring import SERVOS, main, wiring_svg

ROOT = Path(__file__).resolve().parents[2]
COMMITTED = ROOT / "docs" / "images" / "wiring.svg"


def test_the_committed_diagram_is_the_drawn_one(tmp_path: Path) -> None:
    assert main([str(tmp_path / "w.svg")]) == 0
    drawn = (tmp_path / "w.svg").read_text(encoding="utf-8")
    assert drawn == wiring_svg()  # deterministic
    assert COMMITTED.read_text(encoding="utf-8") == drawn, (
        "docs/images/wiring.svg is stale: python -m mobipulator.hardware.wiring "
        "docs/images/wiring.svg"
    )
    assert "images/wiring.svg" in (ROOT / "docs" / "build.md").read_text(encoding="utf-8")


def test_the_diagram_labels_every_servo_pin_and_the_pull_downs() -> None:
    root = ET.fromstring(wiring_svg())
    texts = [t.text or "" for t in root.iter("{http://www.w3.org/2000/svg}text")]
    for wheel, position, pin in SERVOS:
        assert pin in texts
        assert f"servo {wheel}: {position}" in texts
    assert texts.count("10k") == 4 and "GND" in texts
    assert any(re.search(r"pull-downs 10 kOhm, D8-D11", t) for t in texts)
    # The pin map is the firmware's: wheel 1..4 on D8..D11.
    assert [pin for _, _, pin in SERVOS] == ["D8", "D9", "D10", "D11"]
