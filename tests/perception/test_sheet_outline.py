"""The sheet by its outline (no tags on it): accuracy against the rendered truth, the half-turn
choice, ink parallel to an edge, refusals (null sheet and a reason), the layout rule, the closed
loop with a plain sheet.

Frames are the synthetic camera's (1280 x 960, the example layout's camera 1 m up) with a
wood-grain desk, light objects on it, a lighting gradient and the robot standing on the sheet;
the goals asserted are the issue's, at the 95th percentile: 0.5 mm / 0.2 deg at moderate blur and
noise, 1 mm / 0.4 deg at heavy blur (where the 40 mm sheet tags fail), the sheet found in every
frame. benchmarks/camera.py measures more frames, and the speed.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from camera_support import example_layout, pose_errors, require_camera_stack

from mobipulator import se2
from mobipulator.errors import InvalidValueError
from mobipulator.perception.camera import overhead_camera
from mobipulator.perception.layout import Layout, layout_from_dict
from mobipulator.perception.render import RenderOptions, SyntheticCamera, random_state
from mobipulator.perception.sheet_outline import OutlineFitter, choose_heading, symmetry_of
from mobipulator.perception.tracker import Tracker
from mobipulator.state import State

DESK = np.array([1.2, 0.8])
MODERATE = {"blur_sigma_px": 1.0, "noise_sigma": 4.0}
HEAVY = {"blur_sigma_px": 1.5, "noise_sigma": 4.0, "motion_blur_px": 3.0, "motion_blur_angle": 0.7}


_PLAIN: list[Layout] = []


@pytest.fixture
def plain() -> Layout:
    """The example layout without its sheet tags: the sheet is tracked by its outline."""
    require_camera_stack()
    if not _PLAIN:
        _PLAIN.append(replace(example_layout(), sheet=()))
    return _PLAIN[0]


_PAINTED: dict[tuple[int, float, str, float], SyntheticCamera] = {}


def _synth(
    layout: Layout,
    tilt: float,
    sheet_print: str = "none",
    desk_gray: float = 150.0,
    **blur: float,
) -> SyntheticCamera:
    """A synthetic camera; its textures are kept for the module (building a camera undoes
    the lens for every pixel and paints the desk), only the blur and noise change."""
    key = (id(layout), tilt, sheet_print, desk_gray)
    if key not in _PAINTED:
        assert layout.camera is not None
        opts = RenderOptions(
            wood_grain=12.0, desk_objects=4, sheet_print=sheet_print, desk_gray=desk_gray
        )
        camera = overhead_camera(layout.camera, DESK / 2, 1.0, tilt=tilt)
        _PAINTED[key] = SyntheticCamera(layout, camera, opts)
    painted = _PAINTED[key]
    return painted.degraded(replace(painted.options, **blur))  # type: ignore[arg-type]


def _heading_error_mod_half_turn(measured: float, truth: float) -> float:
    d = float(se2.wrap_angle(measured - truth))
    return math.degrees(abs((d + math.pi / 2) % math.pi - math.pi / 2))


@pytest.mark.parametrize(
    ("printed", "tilt", "blur", "goal"),
    [
        ("none", 0.0, MODERATE, (0.5, 0.2)),
        ("text", 0.3, MODERATE, (0.5, 0.2)),
        ("drawing", 0.15, MODERATE, (0.5, 0.2)),
        ("none", 0.3, HEAVY, (1.0, 0.4)),
        ("text", 0.0, HEAVY, (1.0, 0.4)),
    ],
)
def test_accuracy_over_seeded_frames(
    plain: Layout, printed: str, tilt: float, blur: dict[str, float], goal: tuple[float, float]
) -> None:
    synth = _synth(plain, tilt, sheet_print=printed, **blur)
    tracker = Tracker(plain)
    rng = np.random.default_rng(int(100 * tilt) + len(printed))
    errors = []
    for _ in range(4):
        state = random_state(rng, DESK, plain.scene.sheet_size)
        tracker.previous_sheet = None  # unrelated frames: no prior
        r = tracker.track(synth.render(state, rng))
        assert r.sheet is not None, r.reason
        assert r.sheet_source == "outline" and r.sheet_symmetry == "half-turn"
        # without a prior: the candidate with its heading in (-pi/2, pi/2]
        assert -math.pi / 2 < r.sheet[2] <= math.pi / 2
        dp, _ = pose_errors(r.sheet, state.T_desk_sheet)
        errors.append((dp, _heading_error_mod_half_turn(r.sheet[2], state.T_desk_sheet[2])))
    p95 = np.percentile(errors, 95, axis=0)
    assert p95[0] <= goal[0] and p95[1] <= goal[1], (printed, tilt, p95)


# The robot on the sheet's -x edge, the sheet turned by 2.5 rad: its heading is not in
# (-pi/2, pi/2], so without a prior the other candidate (2.5 - pi) is reported.
HALF_TURN = State(
    se2.compose(np.array([0.6, 0.4, 2.5]), np.array([-0.13, 0.02, 0.1])),
    np.array([-0.13, 0.02, 0.1]),
)


def test_half_turn_choice_with_and_without_prior(plain: Layout) -> None:
    img = _synth(plain, 0.0, **MODERATE).render(HALF_TURN, np.random.default_rng(3))
    truth = HALF_TURN.T_desk_sheet
    tracker = Tracker(plain)
    alone = tracker.track(img)
    assert alone.sheet is not None and alone.sheet_symmetry == "half-turn"
    assert alone.sheet[2] == pytest.approx(2.5 - math.pi, abs=0.005)
    assert pose_errors([*alone.sheet[:2].tolist(), truth[2]], truth)[0] < 0.5
    # a prior 0.5 rad off the truth still picks the true heading; one near the twin, the twin
    near = Tracker(plain).track(img, sheet_prior=np.array([0.5, 0.5, 2.0]))
    assert near.sheet is not None and near.sheet[2] == pytest.approx(2.5, abs=0.005)
    twin = Tracker(plain).track(img, sheet_prior=np.array([0.6, 0.4, -0.9]))
    assert twin.sheet is not None and twin.sheet[2] == pytest.approx(2.5 - math.pi, abs=0.005)
    # a stream: the first frame's prior, then the previous frame's sheet
    stream = Tracker(plain)
    stream.track(img, sheet_prior=np.array([0.6, 0.4, 2.4]))
    second = stream.track(img)
    assert second.sheet is not None and second.sheet[2] == pytest.approx(2.5, abs=0.005)
    # the closed loop's estimate, through prior_source, wins over the previous frame
    stream.prior_source = lambda: np.array([0.6, 0.4, -0.6])
    third = stream.track(img)
    assert third.sheet is not None and third.sheet[2] == pytest.approx(2.5 - math.pi, abs=0.005)
    assert third.to_dict()["sheet_symmetry"] == "half-turn"


def test_choose_heading_and_symmetry() -> None:
    assert symmetry_of(np.array([0.297, 0.21])) == "half-turn"
    assert symmetry_of(np.array([0.2, 0.2])) == "quarter-turn"
    assert choose_heading(2.5, "half-turn", None) == pytest.approx(2.5 - math.pi)
    assert choose_heading(-math.pi / 2, "half-turn", None) == pytest.approx(math.pi / 2)
    assert choose_heading(1.0, "quarter-turn", None) == pytest.approx(1.0 - math.pi / 2)
    assert choose_heading(0.1, "quarter-turn", 1.5) == pytest.approx(0.1 + math.pi / 2)
    assert choose_heading(0.1, "half-turn", 3.0) == pytest.approx(
        0.1 - math.pi
    )  # 0.1 + pi, wrapped
    assert choose_heading(3.1, "half-turn", -3.1) == pytest.approx(3.1)  # across +-pi


def test_text_lines_parallel_to_an_edge_are_not_the_edge(plain: Layout) -> None:
    """A letter's lines run parallel to its long edges, 15 mm in; a start pose 6 mm inward
    puts them in the middle of the first profiles: the fit still finds the paper's edge."""
    state = State(np.array([0.42, 0.42, 0.05]), np.array([-0.14, 0.0, 0.0]))
    state = State(se2.compose(np.array([0.6, 0.4, 0.05]), state.T_sheet_robot), state.T_sheet_robot)
    synth = _synth(plain, 0.1, sheet_print="text", **HEAVY)
    img = synth.render(state, np.random.default_rng(5))
    r = Tracker(plain).track(img)
    assert r.sheet is not None and r.camera_pose is not None and r.intrinsics is not None
    truth = state.T_desk_sheet
    assert pose_errors(r.sheet, truth)[0] < 0.5
    assert _heading_error_mod_half_turn(r.sheet[2], truth[2]) < 0.2
    fitter = OutlineFitter(plain.scene.sheet_size)
    inward = truth + np.array([0.0, -0.006, 0.0])  # the +y edge 6 mm inside: on the text
    fit = fitter.fit(img, r.intrinsics, r.camera_pose, (), prior=inward)
    assert fit.pose is not None, fit.reason
    assert pose_errors(fit.pose, truth)[0] < 0.5


def test_corner_out_of_the_image_and_robot_unseen(plain: Layout) -> None:
    """A camera 0.7 m up sees less than the desk: the sheet's corner is out of the image, and so
    is part of the robot's tag (not read: its plate is not masked, the robust fit copes)."""
    assert plain.camera is not None
    camera = overhead_camera(plain.camera, DESK / 2, 0.7)
    opts = RenderOptions(wood_grain=12.0, desk_objects=4, sheet_print="text")
    T_sheet_robot = np.array([-0.13, 0.02, 0.1])
    T_desk_sheet = np.array([0.2, 0.12, -0.4])
    state = State(se2.compose(T_desk_sheet, T_sheet_robot), T_sheet_robot)
    img = SyntheticCamera(plain, camera, opts).render(state, np.random.default_rng(1))
    corners = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * 0.5 * plain.scene.sheet_size
    px = camera.project(
        np.column_stack([corners @ se2.rotation(T_desk_sheet[2]).T + T_desk_sheet[:2], np.zeros(4)])
    )
    assert np.sum((px[:, 0] > 1279) | (px[:, 1] > 959) | (px < 0).any(axis=1)) == 1
    r = Tracker(plain).track(img)
    assert r.robot is None and r.sheet is not None, r.reason
    assert pose_errors(r.sheet, T_desk_sheet)[0] < 0.5
    assert _heading_error_mod_half_turn(r.sheet[2], T_desk_sheet[2]) < 0.2


def test_refusals_name_the_reason(plain: Layout) -> None:
    rng = np.random.default_rng(6)
    state = random_state(rng, DESK, plain.scene.sheet_size)
    # a light desk: no contrast between paper and desk
    light = _synth(plain, 0.0, desk_gray=236.0, **MODERATE).render(state, rng)
    r = Tracker(plain).track(light)
    assert r.robot is not None and r.sheet is None and r.sheet_symmetry is None
    assert r.reason is not None and "sheet outline" in r.reason and "contrast" in r.reason
    # ... also when a prior says where it should be
    r = Tracker(plain).track(light, sheet_prior=state.T_desk_sheet)
    assert r.sheet is None and r.reason is not None and "sheet outline" in r.reason
    # the sheet mostly off the image (past the desk's right edge)
    off = State(np.array([1.33, 0.4, 0.0]), np.array([-0.13, 0.0, 0.0]))
    off = State(se2.compose(np.array([1.46, 0.4, 0.0]), off.T_sheet_robot), off.T_sheet_robot)
    r = Tracker(plain).track(_synth(plain, 0.0, **MODERATE).render(off, rng))
    assert r.sheet is None and r.reason is not None and "sheet outline" in r.reason
    # a layout that says A5 for an A4 page: no rectangle of that size fits
    a5 = replace(plain, scene=replace(plain.scene, sheet_size=np.array([0.21, 0.148])))
    r = Tracker(a5).track(_synth(plain, 0.0, **MODERATE).render(state, rng))
    assert r.sheet is None and r.reason is not None and "sheet outline" in r.reason


def test_tags_and_outline_together(plain: Layout) -> None:
    """A layout with sheet tags and ``sheet_outline``: both are used, the tags tell the
    heading; at heavy blur, where the tags are lost, the outline alone keeps the sheet."""
    tagged = replace(plain, sheet=example_layout().sheet)
    both = replace(tagged, sheet_outline=True)
    rng = np.random.default_rng(7)
    state = random_state(rng, DESK, tagged.scene.sheet_size)
    r = Tracker(both).track(_synth(tagged, 0.0, **MODERATE).render(state, rng))
    assert r.sheet is not None and r.sheet_source == "tags+outline"
    assert r.sheet_symmetry == "none" and pose_errors(r.sheet, state.T_desk_sheet)[0] < 0.3
    very = {
        "blur_sigma_px": 2.0,
        "noise_sigma": 4.0,
        "motion_blur_px": 4.0,
        "motion_blur_angle": 0.7,
    }
    img = _synth(tagged, 0.0, **very).render(state, rng)
    assert Tracker(tagged).track(img).sheet is None  # the tags alone: lost
    r = Tracker(both).track(img)
    assert r.sheet is not None and r.sheet_source == "outline"
    assert pose_errors([*r.sheet[:2].tolist(), state.T_desk_sheet[2]], state.T_desk_sheet)[0] < 1.0


def _layout_data(**scene: object) -> dict[str, object]:
    desk = [
        {"id": i, "center": c, "size": 0.05} for i, c in enumerate([[0, 0], [1, 0], [1, 1], [0, 1]])
    ]
    data: dict[str, object] = {
        "markers": {
            "desk": desk,
            "robot": {"id": 10, "center": [0, 0], "size": 0.04, "height": 0.05},
        }
    }
    if scene:
        data["scene"] = scene
    return data


def test_missing_sheet_size_is_named() -> None:
    with pytest.raises(InvalidValueError) as exc:
        layout_from_dict(_layout_data(desk_size=[1.0, 1.0]), "desk.toml")
    assert exc.value.field == "scene.sheet_size"
    assert "required: no [[markers.sheet]] tags" in str(exc.value)
    assert str(exc.value).startswith("desk.toml: scene.sheet_size")
    layout = layout_from_dict(_layout_data(sheet_size=[0.297, 0.21]))
    assert layout.tracks_outline and layout.sheet == ()
    from camera_support import ROOT

    from mobipulator.perception.layout import load_layout

    example = load_layout(ROOT / "examples" / "camera-plain.toml")
    assert example.tracks_outline and example.scene.sheet_size.tolist() == [0.297, 0.21]
    assert not example_layout().tracks_outline  # tags only, as before
    assert layout.scene.sheet_size.tolist() == [0.297, 0.21]
    tagged = _layout_data(sheet_outline=True)
    tagged["markers"]["sheet"] = [{"id": 20, "center": [0.1, 0.05], "size": 0.03}]  # type: ignore[index]
    with pytest.raises(InvalidValueError, match=r"scene\.sheet_size.*sheet_outline = true"):
        layout_from_dict(tagged)
    with pytest.raises(InvalidValueError, match=r"scene\.sheet_outline"):
        layout_from_dict(_layout_data(sheet_size=[0.297, 0.21], sheet_outline="yes"))


def test_sensing_sheet_look_is_checked() -> None:
    from mobipulator.sensing import SensingConfig

    assert SensingConfig(sheet="plain").sheet == "plain"
    with pytest.raises(InvalidValueError, match=r"sensing\.sheet"):
        SensingConfig(sheet="blank")


def test_closed_loop_with_a_plain_sheet_reaches_its_goal(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``run --camera render`` of the default scenario with a blank sheet (no tags on it)."""
    require_camera_stack()
    import json

    from mobipulator.cli import main
    from mobipulator.scenario import load_scenario

    root = Path(__file__).resolve().parents[2]
    text = (root / "scenarios" / "a4-carry.toml").read_text(encoding="utf-8")
    path = tmp_path / "plain.toml"
    path.write_text(text + '\n[sensing]\nsheet = "plain"\nrate_hz = 5\n', encoding="utf-8")
    sc = load_scenario(path)
    code = main(["run", str(path), "--camera", "render", "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert code == 0, (doc["status"], doc["reason"])
    assert doc["camera"] == "render"
    final = np.array(doc["final"]["sheet"])
    dp, da = pose_errors(final, sc.sheet_goal)
    assert dp <= 1000 * sc.tolerance[0] and math.radians(da) <= sc.tolerance[1]
    assert doc["goal_error"]["position_m"] <= sc.tolerance[0]


def test_track_command_with_a_sheet_prior(
    plain: Layout, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    """``track IMAGE --sheet-prior X,Y,THETA`` with examples/camera-plain.toml: the JSON names
    the symmetry, the prior picks the heading, the overlay is drawn; a bad prior exits 2."""
    import json

    import cv2
    from camera_support import ROOT

    from mobipulator.cli import main

    png, overlay = tmp_path / "page.png", tmp_path / "overlay.png"
    cv2.imwrite(
        str(png), _synth(plain, 0.0, **MODERATE).render(HALF_TURN, np.random.default_rng(3))
    )
    layout = str(ROOT / "examples" / "camera-plain.toml")
    argv = ["track", str(png), "--layout", layout, "--json"]
    assert main([*argv, "--sheet-prior", "0.6,0.4,2.4", "--overlay", str(overlay)]) == 0
    data = json.loads(capfd.readouterr().out)
    assert data["sheet_source"] == "outline" and data["sheet_symmetry"] == "half-turn"
    assert data["sheet"][2] == pytest.approx(2.5, abs=0.005)
    assert main(argv) == 0
    assert json.loads(capfd.readouterr().out)["sheet"][2] == pytest.approx(2.5 - math.pi, abs=0.005)
    drawn = cv2.imread(str(overlay))
    assert drawn is not None and drawn.shape == (960, 1280, 3)
    # the edge points are drawn in yellow (B 0, G 255, R 255)
    yellow = (drawn[..., 0] < 80) & (drawn[..., 1] > 200) & (drawn[..., 2] > 200)
    assert np.count_nonzero(yellow) > 200
    with pytest.raises(SystemExit) as exc:  # argparse's error: status 2, one line
        main([*argv, "--sheet-prior", "0.6,0.4"])
    assert exc.value.code == 2
    err = capfd.readouterr().err.strip()
    assert "--sheet-prior" in err and "X,Y,THETA" in err and len(err.splitlines()) == 1
