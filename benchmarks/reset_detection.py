"""How fast the host notices a board reset during a run, by the two detectors, in the same run.

The real firmware in libsimavr behind a pty (PtyBridge, real time) runs plans/carry-and-turn.json
from `robot run`'s driver; the bridge resets the board (reset button, or brown-out) at a seeded
random time 0.3-3 s after START. Detectors:
  - READY: the banner the firmware sends after every reset (the normal case);
  - board time: the READY frames are dropped on the way (line noise), so the host must notice the
    board time going back in its next STATUS reply.
Latency = when the link noticed (time.monotonic) minus when the bridge reset the board.
Also reported: whether STOP was confirmed afterwards (the run's error message says so).

Usage: python benchmarks/reset_detection.py [--resets 6] [--seed 1] [--build-dir DIR]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from mobipulator.errors import HardwareError
from mobipulator.hardware import firmware
from mobipulator.hardware import protocol as p
from mobipulator.hardware.calibration import nominal_calibration
from mobipulator.hardware.driver import run_plan
from mobipulator.hardware.link import Link, LinkSettings, open_serial_port
from mobipulator.hardware.port_filter import dropping
from mobipulator.hardware.simavr import PtyBridge, SimulatedUno
from mobipulator.schedule import load_plan

ROOT = Path(__file__).resolve().parents[1]
PLAN = ROOT / "plans" / "carry-and-turn.json"


def one_reset(
    elf: Path, lib: Path, after_s: float, kind: str, lose_ready: bool
) -> tuple[float, bool, str]:
    """(latency s, STOP confirmed, evidence) of one reset ``after_s`` into the plan."""
    plan = load_plan(PLAN)
    with SimulatedUno(elf, lib) as uno, PtyBridge(uno) as bridge:
        bridge.schedule_fault(kind, after_s)
        port = open_serial_port(bridge.port)
        link = Link(
            dropping(port, p.MsgType.READY) if lose_ready else port,
            settings=LinkSettings(ready_timeout_s=0.5 if lose_ready else 2.0, reply_timeout_s=0.15),
        )
        link.connect()
        try:
            run_plan(link, plan, nominal_calibration())
        except HardwareError as exc:
            message = str(exc)
        else:
            message = "completed"
        finally:
            link.close()
        if not bridge.faults_fired or not link.resets:
            raise SystemExit(f"reset at {after_s:.2f} s not noticed: {message}")
        latency = link.resets[0].noticed_at - bridge.faults_fired[0].wall_time
        return latency, message.endswith("STOP confirmed"), link.resets[0].evidence


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resets", type=int, default=6, help="resets per detector (default 6)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--build-dir", type=Path, default=None, help="firmware build folder")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        build = args.build_dir or Path(tmp)
        result = firmware.build(build)
        lib = firmware.build_simulator_library(build)
        rng = np.random.default_rng(args.seed)
        times = rng.uniform(0.3, 3.0, size=args.resets)
        print(f"{args.resets} resets per detector at {', '.join(f'{t:.2f}' for t in times)} s")
        print("| detector | fault | resets | latency median | latency max | STOP confirmed |")
        print("|---|---|---|---|---|---|")
        for name, kind, lose in (("READY", "reset", False), ("board time", "brownout", True)):
            rows = [one_reset(result.elf_path, lib, float(t), kind, lose) for t in times]
            lat = np.array([r[0] for r in rows]) * 1000
            confirmed = sum(r[1] for r in rows)
            print(
                f"| {name} | {kind} | {len(rows)} | {np.median(lat):.1f} ms | {lat.max():.1f} ms "
                f"| {confirmed}/{len(rows)} |"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
