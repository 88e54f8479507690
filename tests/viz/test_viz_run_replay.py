"""The replay page of a closed-loop run: in Chromium it draws what the executor recorded."""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from viz_support import ROOT, Page

from mobipulator import se2
from mobipulator.cli import main
from mobipulator.control.executor import ExecutorOptions, run_closed_loop
from mobipulator.control.result import MEASUREMENT_FATES, RunResult
from mobipulator.control.sensor import SimulatedCamera
from mobipulator.control.tracking import PlanReference
from mobipulator.scenario import Scenario, load_scenario
from mobipulator.sim import KinematicPhysics
from mobipulator.sim.servo_mismatch import ServoMismatchPhysics
from mobipulator.state import State
from mobipulator.viz import scene
from mobipulator.viz.run_replay import replans_of, run_replay_data, save_run_replay

A5 = ROOT / "scenarios" / "a5-open.toml"


class OutlierCamera(SimulatedCamera):
    """The simulated camera with the sheet 36 mm off in frames 20 and 45 (gated outliers)."""

    def measure(self, now, state, noise):  # type: ignore[no-untyped-def]
        m = super().measure(now, state, noise)
        if m is not None and m.sheet is not None and self.frames_taken in (20, 45):
            m = replace(m, sheet=m.sheet + np.array([0.03, -0.02, 0.2]))
        return m


@pytest.fixture(scope="module")
def run() -> tuple[RunResult, Scenario, OutlierCamera]:
    """a5-open with servo mismatch, a tight tube (replans), 15 % frames lost, two outliers."""
    sc = load_scenario(A5)
    sc = replace(sc, sensing=replace(sc.sensing, dropout=0.15, seed=3))
    start = State(np.asarray(sc.robot_start, float), sc.shape_start)
    world = ServoMismatchPhysics(
        KinematicPhysics(sc.robot, start), [1.1, 0.9, 0.9, 1.1], [-0.178, -0.047, -0.037, -0.182]
    )
    cam = OutlierCamera(world, sc.sensing)
    options = ExecutorOptions(tube_position_m=0.0025, replan_budget_s=1.0)
    return run_closed_loop(sc, world, cam, options), sc, cam


@pytest.fixture(scope="module")
def page(browser, run, tmp_path_factory):  # type: ignore[no-untyped-def]
    result, sc, _ = run
    p = Page(browser, save_run_replay(result, sc, tmp_path_factory.mktemp("run") / "run.html"))
    yield p
    p.close()


def test_the_trace_keeps_what_the_page_needs(run) -> None:  # type: ignore[no-untyped-def]
    result, _, cam = run
    tr = result.trace
    assert result.replans >= 1
    assert (
        len(result.plan_starts)
        == len(result.plans)
        == 1 + sum(e.kind == "replan" for e in result.events)
    )
    # every measurement has a fate; the two outliers were refused by the gate
    assert tr.measurement_fates.shape == (len(tr.measurements), 2)
    gated = MEASUREMENT_FATES.index("gated")
    assert (
        int((tr.measurement_fates[:, 1] == gated).sum())
        == sum(e.kind == "outlier" for e in result.events)
        == 2
    )
    np.testing.assert_array_equal(tr.lost_frames, cam.lost_frame_times)
    assert len(tr.lost_frames) == cam.frames_lost > 0
    # a plan's start is the estimate the executor planned from
    for (t, _), start in zip(result.plans, result.plan_starts, strict=True):
        k = int(np.searchsorted(tr.times, t - 1e-12))
        np.testing.assert_allclose(start.T_desk_robot, tr.est_robot[k], atol=1e-12)


def test_page_data(run) -> None:  # type: ignore[no-untyped-def]
    result, sc, _ = run
    d = run_replay_data(result, sc)
    json.dumps(d, allow_nan=False)
    R = d["run"]
    assert len(R["replan_list"]) == result.replans == len(replans_of(result))
    np.testing.assert_array_equal(R["estimate"]["robot"], result.trace.est_robot)
    cov = result.trace.est_cov_sheet
    np.testing.assert_array_equal(
        R["estimate"]["cov_sheet"], np.stack([cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]], -1)
    )
    # the planned path is the plan's kinematics from its start
    for i, p in enumerate(R["plans"]):
        ref = PlanReference(result.plans[i][1], result.plan_starts[i])
        np.testing.assert_allclose(p["sheet"][0], result.plan_starts[i].T_desk_sheet, atol=1e-12)
        np.testing.assert_allclose(p["sheet"][-1], ref.final.T_desk_sheet, atol=1e-12)
    # the true shape is recovered from the true poses
    np.testing.assert_allclose(
        se2.compose(np.array(d["samples"]["robot"]), se2.inverse(np.array(d["samples"]["shape"]))),
        result.trace.true_sheet,
        atol=1e-12,
    )


def _counts(result: RunResult, t: float) -> dict[str, int]:
    tr = result.trace
    upto = tr.measurements[:, 0] <= t + 1e-12
    n = dict.fromkeys(("fused", "gated", "reacquired", "late"), 0)
    for f in tr.measurement_fates[upto].ravel():
        name = MEASUREMENT_FATES[int(f)]
        if name != "unseen":
            n[name] += 1
    return n


def test_the_page_draws_the_estimate_and_its_ellipses(page, run) -> None:  # type: ignore[no-untyped-def]
    result, _, _ = run
    tr = result.trace
    assert page.problems == [] and page.requests == [page.url]
    for k in (0, 57, len(tr.times) // 2, len(tr.times) - 1):
        t = float(tr.times[k])
        page.js("t => window.mobipulatorReplay.setTime(t)", t)
        st = page.state()
        np.testing.assert_allclose(st["robot"], tr.true_robot[k], atol=1e-9)
        np.testing.assert_allclose(st["sheet"], tr.true_sheet[k], atol=1e-9)
        est = st["run"]["estimate"]
        np.testing.assert_allclose(est["robot"], tr.est_robot[k], atol=1e-12)
        np.testing.assert_allclose(est["sheet"], tr.est_sheet[k], atol=1e-12)
        np.testing.assert_allclose(
            est["sheet_corners"], scene.sheet_outline((0.210, 0.148), tr.est_sheet[k]), atol=1e-9
        )
        for part, cov in (("robot", tr.est_cov_robot[k]), ("sheet", tr.est_cov_sheet[k])):
            e = st["run"]["ellipses"][part]
            want = 2.0 * np.sqrt(np.sort(np.linalg.eigvalsh(cov))[::-1])
            np.testing.assert_allclose(e["axes"], want, rtol=1e-6, atol=1e-12)
        assert st["run"]["measurements"] == _counts(result, t)
        assert st["wheel_speeds"] == pytest.approx(tr.commands[k].tolist(), abs=1e-12)
    # between samples the estimate moves on the SE(2) geodesic, as the true poses do
    t = 0.5 * float(tr.times[100] + tr.times[101])
    page.js("t => window.mobipulatorReplay.setTime(t)", t)
    np.testing.assert_allclose(
        page.state()["run"]["estimate"]["robot"],
        scene.interpolate_poses(tr.times, tr.est_robot, t),
        atol=1e-9,
    )
    assert page.state()["run"]["measurements"]["gated"] == _counts(result, t)["gated"]


def test_replan_markers(page, run) -> None:  # type: ignore[no-untyped-def]
    result, _, _ = run
    marks = page.page.locator("#marks .replan-mark")
    assert marks.count() == result.replans >= 1
    assert page.page.locator("#marks .lost-mark").count() == len(result.trace.lost_frames)
    replans = [e for e in result.events if e.kind == "replan"]
    marks.nth(0).click()
    st = page.state()
    assert st["time"] == pytest.approx(replans[0].time, abs=1e-12)
    assert replans[0].detail in marks.nth(0).get_attribute("title")
    # in the scene: one marker per replan, at the estimated sheet it planned from
    drawn = st["run"]["replan_markers"]
    assert len(drawn) == result.replans
    np.testing.assert_allclose(drawn[0], result.plan_starts[1].T_desk_sheet[:2], atol=1e-12)
    assert st["run"]["plan"] == 1 and st["run"]["plan_drawn"]
    assert page.page.locator("#replans li").count() == result.replans
    assert replans[0].detail in page.page.inner_text("#replans")


def _pixel(page, world_xy, tmp_path: Path) -> np.ndarray:  # type: ignore[no-untyped-def]
    from PIL import Image

    path = tmp_path / "shot.png"
    page.page.locator("#view").screenshot(path=str(path))
    img = np.asarray(Image.open(path).convert("RGB"), dtype=float)
    x, y = page.js("q => window.mobipulatorReplay.toScreen(q)", list(world_xy))
    return img[int(y) - 1 : int(y) + 2, int(x) - 1 : int(x) + 2].mean((0, 1))


def test_layers_toggle(page, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    page.js("window.mobipulatorReplay.setTime(3.0)")
    page.js("window.mobipulatorReplay.setEllipseScale(100)")
    st = page.state()["run"]
    centre = st["ellipses"]["sheet"]["centre"]
    on = _pixel(page, centre, tmp_path)
    box = page.page.locator('#layers input[data-layer="ellipses"]')
    box.click()  # a real click on the check box
    st = page.state()["run"]
    assert st["layers"]["ellipses"] is False and st["ellipses"] is None
    off = _pixel(page, centre, tmp_path)
    assert np.abs(on - off).max() > 10  # the translucent purple fill is gone
    box.click()
    assert page.state()["run"]["ellipses"] is not None
    for name, key in (("estimate", "estimate"), ("replans", "replan_markers")):
        page.js(f"window.mobipulatorReplay.setLayer('{name}', false)")
        assert not page.state()["run"][key]
        page.js(f"window.mobipulatorReplay.setLayer('{name}', true)")
        assert page.state()["run"][key]
    page.js("window.mobipulatorReplay.setLayer('camera', false)")
    assert sum(page.state()["run"]["measurements"].values()) == 0
    page.js("window.mobipulatorReplay.setLayer('camera', true)")
    page.js("window.mobipulatorReplay.setLayer('true', false)")
    assert page.state()["run"]["true_drawn"] is False
    page.js("window.mobipulatorReplay.setLayer('true', true)")
    page.js("window.mobipulatorReplay.setEllipseScale(30)")
    assert page.page.locator("#ellipse-scale").input_value() == "30"
    page.page.select_option("#ellipse-scale", "10")
    assert page.state()["run"]["ellipse_scale"] == 10
    assert page.problems == []


def test_cli_run_writes_the_page(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run.html"
    assert main(["run", str(A5), "--html", str(out)]) == 0
    text = out.read_text()
    m = re.search(r'<script type="application/json" id="replay-data">(.*?)</script>', text, re.S)
    assert m is not None
    data = json.loads(m.group(1))
    assert data["run"]["mode"] == "closed" and len(data["run"]["plans"]) >= 1
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(["run", str(A5), "--html", str(tmp_path / "run.png")])
    assert exc.value.code == 2
    assert "--html" in capsys.readouterr().err


def test_run_plot_numbers_the_replans_and_states_the_ellipse_scale(run) -> None:  # type: ignore[no-untyped-def]
    import matplotlib.pyplot as plt

    from mobipulator.viz.run_plot import ellipse_scale, plot_run

    result, sc, _ = run
    fig = plot_run(result, sc)
    try:
        ax, ax_err = fig.axes[:2]
        numbers = [t.get_text() for t in ax.texts]
        assert numbers == [str(i + 1) for i in range(result.replans)]
        assert [t.get_text() for t in ax_err.texts] == numbers
        k = ellipse_scale(result, 0.2)
        assert k in (1, 2, 5, 10, 20, 50, 100, 200, 500)
        labels = ax.get_legend_handles_labels()[1]
        assert "camera pose refused by the gate" in labels
        assert any("2-sigma ellipse" in s for s in labels)
    finally:
        plt.close(fig)
