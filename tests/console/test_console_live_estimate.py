"""During a closed-loop run the page shows the executor's estimate (with its 2-sigma ellipse),
its replans (the new plan drawn when it is made) and its events as they happen, through the
executor's observer: a seeded servo-mismatch world with a tight tube replans twice on the small
task."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from console_support import InProcessServer, wait_js

#: Servos 10 % apart in a cross pattern with small offsets, and a 2.5 mm tube: the small task
#: replans (at 1.1 s and 4.9 s of world time) and ends within its tolerance.
GAIN = [1.1, 0.9, 0.9, 1.1]
OFFSET = [-0.178, -0.047, -0.037, -0.182]

#: Records, every 10 ms while the run-status badge says "running", what the page draws: the
#: estimate's ellipse (its data), whether the event log lists a replan, the drawn plan's status.
COLLECT = """() => {
  window.__seen = [];
  const q = (s) => document.querySelector(s);
  window.__collector = setInterval(() => {
    if (q('[data-testid=run-status]').textContent !== 'running') return;
    const e = q('[data-testid=estimate-ellipse]');
    window.__seen.push({
      live: q('#estimate-layer').getAttribute('data-live') === 'true',
      estimate: e ? e.getAttribute('data-estimate') : null,
      sheet: !!q('[data-testid=estimate-sheet]'),
      replan_logged: [...document.querySelectorAll('#event-log li')]
        .some((li) => / replan: /.test(li.textContent)),
      plan_status: q('#plan-layer').getAttribute('data-plan-status'),
    });
  }, 10);
}"""


@pytest.fixture(scope="module")
def mismatched(scenario_file: Path):
    from mobipulator.console.session import Console, ConsoleConfig
    from mobipulator.sim import physics_for
    from mobipulator.sim.servo_mismatch import ServoMismatchPhysics

    config = ConsoleConfig(
        speed=5.0,
        world=lambda sc: ServoMismatchPhysics(physics_for(sc, "ideal"), GAIN, OFFSET),
        executor={"tube_position_m": 0.0025, "replan_budget_s": 1.0},
    )
    data = tomllib.loads(scenario_file.read_text())
    server = InProcessServer(Console(data, str(scenario_file), config))
    yield server
    server.close()


def test_the_estimate_replans_and_events_are_shown_while_the_run_goes(mismatched, browser) -> None:
    server = mismatched
    page = browser.new_page(viewport={"width": 1200, "height": 800})
    try:
        page.goto(server.url)
        page.wait_for_selector("[data-testid=run-status]:text-is('idle')")
        wait_js(page, "document.querySelector('#control').textContent.startsWith('you')")
        page.evaluate(COLLECT)
        page.click("[data-testid=go-button]")
        st = server.wait_status("done", "failed", "stopped", timeout_s=60)
        page.evaluate("clearInterval(window.__collector)")
        seen = page.evaluate("window.__seen")
    finally:
        page.close()
    assert st["status"] == "done", st["message"]
    result = server.console.result
    assert result.replans == 2
    assert seen, "the page never showed the run as running"
    live = [s for s in seen if s["live"] and s["estimate"] is not None]
    # While running: the live estimate (ellipse and estimated sheet), a replan in the log and
    # the replan's plan drawn.
    assert len(live) >= 5 and all(s["sheet"] for s in live)
    assert any(s["replan_logged"] for s in seen)
    assert any(s["plan_status"] == "replan" for s in seen)
    # Each drawn estimate is the executor's at that step (its trace), to 1e-9; the ellipse's
    # axes rebuild the sheet position's covariance.
    tr = result.trace
    times = np.asarray(tr.times)
    drawn = {json.loads(s["estimate"])["time"]: json.loads(s["estimate"]) for s in live}
    assert len(drawn) >= 3
    for t, doc in drawn.items():
        assert t < result.time_s  # shown before the run ended
        k = int(np.argmin(np.abs(times - t)))
        assert times[k] == t
        e = doc["ellipse"]
        np.testing.assert_allclose(e["center"], tr.est_sheet[k][:2], rtol=0, atol=1e-9)
        c, s_ = np.cos(e["angle"]), np.sin(e["angle"])
        R = np.array([[c, -s_], [s_, c]])
        cov = R @ np.diag((np.asarray(e["radii"]) / 2.0) ** 2) @ R.T
        ref = np.asarray(tr.est_cov_sheet[k], dtype=float)
        np.testing.assert_allclose(cov, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
    # The log holds each event once (those logged live are not added again at the end), and
    # the plan drawn last is the executor's last replan.
    status = server.status()
    replans = [e for e in status["log"] if e["kind"] == "replan"]
    assert len(replans) == result.replans
    assert [e["world_time"] for e in replans] == [
        e.time for e in result.events if e.kind == "replan"
    ]
    code, doc, _ = server.request("GET", "/api/plan")
    assert code == 200 and doc["status"] == "replan"
    assert doc["plan"] == result.plans[-1][1].to_dict()
    assert doc["start_time_s"] == result.plans[-1][0]
