"""The robot's wiring diagram, drawn as a small deterministic SVG (docs/images/wiring.svg).

``python -m mobipulator.hardware.wiring docs/images/wiring.svg`` redraws it; a test checks that
the committed file is what this module draws. The pin map comes from the same table the docs and
the firmware use (wheel 1..4 on D8..D11).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import escape

from mobipulator.atomic import atomic_write_text

#: (wheel, position, Uno pin), as firmware/README.md and docs/hardware.md.
SERVOS = (
    (1, "front-left (hand)", "D8"),
    (2, "front-right (hand)", "D9"),
    (3, "rear-left (foot)", "D10"),
    (4, "rear-right (foot)", "D11"),
)
SIGNAL = "#e6a100"  # servo signal: white/yellow/orange on the connector
POWER = "#d62728"  # servo + (red)
GROUND = "#222222"  # ground (black/brown)
USB = "#1f77b4"

WIDTH, HEIGHT = 900, 560


class _Svg:
    def __init__(self) -> None:
        self.parts: list[str] = []

    def rect(self, x: float, y: float, w: float, h: float, fill: str, stroke: str = "#333") -> None:
        self.parts.append(
            f'<rect x="{x:g}" y="{y:g}" width="{w:g}" height="{h:g}" rx="6" fill="{fill}" '
            f'stroke="{stroke}" stroke-width="1.5"/>'
        )

    def text(
        self, x: float, y: float, s: str, size: int = 13, anchor: str = "start", bold: bool = False
    ) -> None:
        weight = ' font-weight="bold"' if bold else ""
        self.parts.append(
            f'<text x="{x:g}" y="{y:g}" font-size="{size}" text-anchor="{anchor}"{weight}>'
            f"{escape(s)}</text>"
        )

    def wire(self, points: list[tuple[float, float]], color: str, width: float = 2.5) -> None:
        d = " ".join(f"{x:g},{y:g}" for x, y in points)
        self.parts.append(
            f'<polyline points="{d}" fill="none" stroke="{color}" stroke-width="{width:g}" '
            'stroke-linejoin="round"/>'
        )

    def dot(self, x: float, y: float, color: str) -> None:
        self.parts.append(f'<circle cx="{x:g}" cy="{y:g}" r="3.5" fill="{color}"/>')

    def resistor(self, x: float, y0: float, y1: float, label: str) -> None:
        """A vertical zig-zag resistor between (x, y0) and (x, y1)."""
        mid0, mid1 = y0 + (y1 - y0) * 0.25, y0 + (y1 - y0) * 0.75
        pts = [(x, y0), (x, mid0)]
        n = 6
        for k in range(n):
            pts.append((x + (6 if k % 2 == 0 else -6), mid0 + (mid1 - mid0) * (k + 0.5) / n))
        pts += [(x, mid1), (x, y1)]
        self.wire(pts, GROUND, 1.5)
        self.text(x + 9, (y0 + y1) / 2 + 4, label, 10)

    def ground(self, x: float, y: float) -> None:
        """A ground symbol hanging at (x, y)."""
        for k, half in enumerate((7, 4.5, 2)):
            yy = y + 3 * k
            self.wire([(x - half, yy), (x + half, yy)], GROUND, 1.5)

    def svg(self) -> str:
        body = "\n".join(self.parts)
        return (
            f'<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{HEIGHT}" '
            f'viewBox="0 0 {WIDTH} {HEIGHT}" font-family="Helvetica, Arial, sans-serif">\n'
            f'<rect width="{WIDTH}" height="{HEIGHT}" fill="white"/>\n{body}\n</svg>\n'
        )


@dataclass(frozen=True)
class _UnoPins:
    """Where the Uno's pins sit in the drawing [px].

    Attributes:
        x: the x of its right edge, where every wire leaves.
        y: the y of each servo's signal pin (D8..D11).
        gnd_y: the y of its GND pin.
    """

    x: int
    y: dict[str, int]
    gnd_y: int


def _draw_uno(s: _Svg) -> _UnoPins:
    """The Uno with its signal and GND pins and its USB cable; returns where the pins are."""
    ux, uy, uw, uh = 60, 90, 250, 330
    s.rect(ux, uy, uw, uh, "#dfeee0")
    s.text(ux + uw / 2, uy + 24, "Arduino Uno (ATmega328P)", 14, "middle", True)
    s.text(ux + uw / 2, uy + 44, "firmware: mobipulator firmware flash", 11, "middle")
    pin_x = ux + uw
    pin_y = {pin: uy + 90 + 45 * k for k, (_w, _p, pin) in enumerate(SERVOS)}
    for pin, y in pin_y.items():
        s.text(pin_x - 10, y + 4, pin, 13, "end", True)
        s.dot(pin_x, y, SIGNAL)
    gnd_y = uy + uh - 40
    s.text(pin_x - 10, gnd_y + 4, "GND", 13, "end", True)
    s.dot(pin_x, gnd_y, GROUND)
    s.text(ux + 12, uy + uh - 60, "USB to the computer", 11)
    s.text(ux + 12, uy + uh - 45, "(serial link + the Uno's power)", 11)
    s.wire([(ux + 20, uy + uh), (ux + 20, uy + uh + 60)], USB, 4)
    s.text(ux + 30, uy + uh + 55, "USB cable (115200 baud)", 12)
    return _UnoPins(pin_x, pin_y, gnd_y)


def _draw_pull_downs(s: _Svg, uno: _UnoPins) -> None:
    """A pull-down resistor from each signal line to a ground symbol just below it."""
    for k, (_w, _p, pin) in enumerate(SERVOS):
        x = uno.x + 70 + 50 * k
        y = uno.y[pin]
        s.dot(x, y, SIGNAL)
        s.resistor(x, y, y + 28, "10k")
        s.ground(x, y + 28)
    s.text(uno.x + 40, 500, "pull-downs 10 kOhm, D8-D11 to GND: the servo lines", 11)
    s.text(uno.x + 40, 514, "stay low while the bootloader runs (no stray pulse)", 11)


def _draw_servos(s: _Svg, uno: _UnoPins) -> tuple[float, float]:
    """The four servos wired to their pins, and their power and ground rails on the right;
    returns the rails' x [px] (power, ground)."""
    sx, sw, sh = 560, 230, 38
    for wheel, pos, pin in SERVOS:
        y = uno.y[pin]
        top = y - 14
        s.rect(sx, top, sw, sh, "#eeeeff")
        s.text(sx + 10, top + 16, f"servo {wheel}: {pos}", 12, bold=True)
        s.text(sx + 10, top + 31, "S3004-class, modified for 360", 10)
        s.wire([(uno.x, y), (sx, y)], SIGNAL)
    rail_p, rail_g = sx + sw + 30, sx + sw + 55
    top_y, bottom_y = uno.y["D8"], uno.y["D11"]
    for pin in uno.y:
        y = uno.y[pin]
        s.wire([(sx + sw, y - 6), (rail_p, y - 6)], POWER)
        s.wire([(sx + sw, y + 6), (rail_g, y + 6)], GROUND)
        s.dot(rail_p, y - 6, POWER)
        s.dot(rail_g, y + 6, GROUND)
    s.wire([(rail_p, top_y - 6), (rail_p, 400)], POWER)
    s.wire([(rail_g, top_y + 6), (rail_g, bottom_y + 6), (rail_g, 430)], GROUND)
    return rail_p, rail_g


def _draw_supply(s: _Svg, uno: _UnoPins, rail_p: float, rail_g: float) -> None:
    """The servo supply on the rails, and the common ground from its minus to the Uno's GND
    (and the pull-downs)."""
    bx, by, bw, bh = 560, 380, 230, 62
    bus_gnd_y = 470  # the ground bus below the pull-downs
    s.rect(bx, by, bw, bh, "#fff1dd")
    s.text(bx + 10, by + 20, "servo supply 4.8-6 V, >= 2 A", 12, bold=True)
    s.text(bx + 10, by + 36, "4 x AA NiMH, or a 5-6 V BEC", 11)
    s.text(bx + 10, by + 51, "+ 470 uF across it, near the servos", 11)
    s.wire([(rail_p, 400), (bx + bw, 400)], POWER)
    s.wire([(rail_g, 430), (bx + bw, 430)], GROUND)
    s.wire(
        [
            (bx, 430),
            (bx - 40, 430),
            (bx - 40, bus_gnd_y),
            (uno.x + 30, bus_gnd_y),
            (uno.x + 30, uno.gnd_y),
            (uno.x, uno.gnd_y),
        ],
        GROUND,
    )
    s.text(bx - 36, bus_gnd_y - 6, "common ground", 11)


def _draw_legend(s: _Svg) -> None:
    """The wire colours' legend under the title."""
    for k, (name, color) in enumerate(
        (("signal", SIGNAL), ("servo +", POWER), ("ground", GROUND), ("USB", USB))
    ):
        x = 330 + 110 * k
        s.wire([(x, 60), (x + 30, 60)], color, 4)
        s.text(x + 36, 64, name, 12)


def wiring_svg() -> str:
    """The wiring diagram as SVG text (the same bytes every time)."""
    s = _Svg()
    s.text(
        WIDTH / 2,
        28,
        "mobipulator wiring: Arduino Uno, four continuous-rotation servos",
        17,
        "middle",
        True,
    )
    uno = _draw_uno(s)
    _draw_pull_downs(s, uno)
    rail_p, rail_g = _draw_servos(s, uno)
    _draw_supply(s, uno, rail_p, rail_g)
    s.text(
        WIDTH / 2,
        HEIGHT - 12,
        "Never power the servos from the Uno's 5 V pin: four stalling servos reset it (brown-out).",
        12,
        "middle",
    )
    _draw_legend(s)
    return s.svg()


def main(argv: list[str] | None = None) -> int:
    """Write the wiring diagram to ARGV[0] (default wiring.svg), atomically."""
    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0]) if args else Path("wiring.svg")
    atomic_write_text(out, wiring_svg())
    print(f"wiring diagram written to {out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
