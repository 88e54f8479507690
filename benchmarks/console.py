"""The console's speed, as a page in headless Chromium sees it (issue 19's Speed section).

Starts ``mobipulator console`` (the default scenario, real time) in a subprocess and opens its
page with ``?metrics=1`` (the page then records every animation frame, the latency of every live
update it draws and the WebSocket's round trip). It measures

- live updates drawn per second during a run (target >= 20), against the world's own control
  steps per second (50: the executor's 20 ms step);
- from a change of the world's state (the server's timestamp) to the animation frame that drew
  it (median, target <= 100 ms), against the socket's round trip (ping to pong) in the same run;
- the longest frame of the page while a plan is computed (target: none over 50 ms), against the
  longest frame while nothing happens;
- the server's CPU (user + system from /proc) while idle with a page open (target < 5 % of one
  core), against the same server with no page open.

Run: ``nice -n 10 .venv/bin/python benchmarks/console.py`` (about 30 s; ``--screenshots
docs/images`` also takes the pictures of docs/console.md, and ``--camera-shot`` the camera's,
with the rendered camera); a test runs it at a tiny size.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import statistics
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / ticks


def post(base: str, path: str, body: dict, client: str) -> dict:
    req = urllib.request.Request(
        base + path,
        data=json.dumps(body).encode(),
        method="POST",
        headers={"Content-Type": "application/json", "X-Console-Client": client},
    )
    with urllib.request.urlopen(req, timeout=30) as r:
        return json.loads(r.read())


def status(base: str) -> dict:
    with urllib.request.urlopen(base + "api/status", timeout=30) as r:
        return json.loads(r.read())


def wait_status(base: str, states: tuple[str, ...], timeout_s: float) -> dict:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        st = status(base)
        if st["status"] in states:
            return st
        time.sleep(0.05)
    raise SystemExit(f"timed out waiting for {states}")


@contextlib.contextmanager
def _browser(given):
    """``given``, or headless Debian Chromium launched for the run."""
    if given is not None:
        yield given
        return
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(
            executable_path="/usr/bin/chromium",
            args=["--headless", "--no-sandbox", "--disable-gpu"],
        )
        try:
            yield b
        finally:
            b.close()


def shoot(page, args: argparse.Namespace, name: str) -> None:
    """A screenshot of the page for docs/console.md (with --screenshots)."""
    if args.screenshots is not None:
        args.screenshots.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(args.screenshots / name))


def metrics(page) -> dict:
    return page.evaluate(
        "({updates: window.__consoleMetrics.updates, latencies: window.__consoleMetrics.latencies"
        ".slice(), frames: window.__consoleMetrics.frames.slice(), pings: "
        "window.__consoleMetrics.pings.slice()})"
    )


def camera_shot(args: argparse.Namespace, browser=None) -> None:
    """The picture of the camera's frame under the drawing (docs/console.md): a console with
    the rendered camera (``--camera render``), a run's fourth frame shown."""
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "mobipulator.cli", "console", "default", "--http-port", "0",
         "--camera", "render", "--speed", "2"],
        stdout=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    assert proc.stdout is not None
    base = proc.stdout.readline().split(" ", 1)[1].strip()
    try:
        with _browser(browser) as b:
            page = b.new_page(viewport={"width": 1200, "height": 800})
            page.goto(base)
            page.wait_for_selector("[data-testid=run-status]:text-is('idle')")
            page.click("[data-testid=go-button]")
            frame = "+document.querySelector('#camera-frame').getAttribute('data-frame')"
            end = time.monotonic() + 60
            while page.evaluate(frame) < 4 and time.monotonic() < end:
                page.wait_for_timeout(50)
            page.wait_for_timeout(100)  # (the frame's blob decoded and painted)
            shoot(page, args, "console-camera.png")
            page.close()
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(30)


def measure(args: argparse.Namespace, browser=None) -> list[tuple[str, str, str, str]]:
    """The table's rows; ``browser``: a Playwright browser to use (default: launch one)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "mobipulator.cli", "console", "default", "--http-port", "0",
         "--speed", "1", "--time-budget", str(args.plan_budget)],
        stdout=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    assert proc.stdout is not None
    base = proc.stdout.readline().split(" ", 1)[1].strip()
    rows = []
    try:
        time.sleep(args.settle_s)
        c0, t0 = cpu_s(proc.pid), time.monotonic()
        time.sleep(args.idle_s)
        idle_alone = 100 * (cpu_s(proc.pid) - c0) / (time.monotonic() - t0)
        with _browser(browser) as b:
            page = b.new_page(viewport={"width": 1200, "height": 800})
            page.goto(base + "?metrics=1")
            page.wait_for_selector("[data-testid=run-status]:text-is('idle')")
            client = page.evaluate("sessionStorage.getItem('mobipulator-console-client')")
            time.sleep(args.settle_s)
            c0, t0 = cpu_s(proc.pid), time.monotonic()
            before = metrics(page)
            time.sleep(args.idle_s)
            idle_page = 100 * (cpu_s(proc.pid) - c0) / (time.monotonic() - t0)
            idle_frames = metrics(page)["frames"][len(before["frames"]) :]
            # A plan that uses its whole budget (the sheet turned round: the search works for
            # it), the page's frames meanwhile.
            post(base, "api/scenario", {"goal": [0.45, 0.30, 3.0]}, client)
            before = metrics(page)
            t_plan = time.monotonic()
            post(base, "api/plan", {}, client)
            wait_status(base, ("planned", "failed"), 120)
            plan_frames = metrics(page)["frames"][len(before["frames"]) :]
            plan_s = time.monotonic() - t_plan
            post(base, "api/scenario", {"goal": [0.50, 0.34, 0.3]}, client)  # the file's
            if args.screenshots is not None:  # the plan the run then follows, scrubbed half-way
                post(base, "api/plan", {}, client)
                wait_status(base, ("planned", "failed"), 60)
                page.wait_for_selector("[data-testid=plan-segment]")
                duration = float(page.get_attribute("[data-testid=plan-scrub]", "max") or 0)
                page.locator("[data-testid=plan-scrub]").fill(str(duration / 2))
                shoot(page, args, "console-planned.png")
            # A run in real time: updates drawn and their latency.
            post(base, "api/go", {}, client)
            wait_status(base, ("running",), 30)
            time.sleep(2 * args.settle_s)  # past the executor's settle and the plan's start
            before = metrics(page)
            t0 = time.monotonic()
            time.sleep(args.run_s)
            after = metrics(page)
            span = time.monotonic() - t0
            shoot(page, args, "console-running.png")
            post(base, "api/stop", {}, client)
            end = wait_status(base, ("stopped", "done", "failed"), 30)["status"]
            page.wait_for_selector(f"[data-testid=run-status]:text-is('{end}')")
            shoot(page, args, f"console-{end}.png")
            post(base, "api/scenario", {"goal": [0.70, 0.34, 0.3]}, client)  # off the desk
            page.wait_for_selector("[data-testid=goal-sheet].invalid")
            shoot(page, args, "console-invalid-goal.png")
            page.close()
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(30)
    rate = (after["updates"] - before["updates"]) / span
    lat = after["latencies"][len(before["latencies"]) :]
    pings = after["pings"][len(before["pings"]) :] or after["pings"]
    med = statistics.median(lat) if lat else float("nan")
    p95 = sorted(lat)[int(0.95 * (len(lat) - 1))] if lat else float("nan")
    rows.append(("live updates drawn", f"{rate:.1f} /s", ">= 20 /s", "world: 50 control steps/s"))
    rows.append(
        (
            "world change to frame drawn, median (p95)",
            f"{med:.1f} ms ({p95:.1f})",
            "<= 100 ms",
            f"socket round trip median {statistics.median(pings):.1f} ms" if pings else "-",
        )
    )
    worst = max(plan_frames) if plan_frames else float("nan")
    over = sum(1 for f in plan_frames if f > 50)
    rows.append(
        (
            f"longest frame while planning ({plan_s:.1f} s of a {args.plan_budget:g} s budget)",
            f"{worst:.1f} ms ({over} of {len(plan_frames)} over 50 ms)",
            "none over 50 ms",
            f"idle page: {max(idle_frames) if idle_frames else float('nan'):.1f} ms",
        )
    )
    rows.append(
        (
            "server CPU, idle, one page open",
            f"{idle_page:.2f} % of a core",
            "< 5 %",
            f"no page open: {idle_alone:.2f} %",
        )
    )
    return rows


def main(argv: list[str] | None = None, browser=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--run-s", type=float, default=4.0, help="seconds of the run measured (then Stop)"
    )
    parser.add_argument("--idle-s", type=float, default=5.0, help="seconds of each idle window")
    parser.add_argument("--plan-budget", type=float, default=3.0, help="planning budget [s]")
    parser.add_argument(
        "--settle-s", type=float, default=0.5, help="seconds to wait before each measurement"
    )
    parser.add_argument(
        "--screenshots",
        type=Path,
        default=None,
        metavar="DIR",
        help="also save screenshots of the page there (docs/images for docs/console.md)",
    )
    parser.add_argument(
        "--camera-shot",
        action="store_true",
        help="with --screenshots, also the camera's frame under the drawing (a second console "
        "with the rendered camera: about 10 s more)",
    )
    args = parser.parse_args(argv)
    rows = measure(args, browser)
    if args.screenshots is not None and args.camera_shot:
        camera_shot(args, browser)
    print(f"load average at the end: {os.getloadavg()[0]:.1f} ({os.cpu_count()} cores)")
    print("| what | measured | target | peer in the same run |")
    print("|---|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
