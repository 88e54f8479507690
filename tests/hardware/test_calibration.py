"""Servo calibration: curves, conversions, the TOML format, the fit and the interactive dialog."""

from __future__ import annotations

import functools
import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from synthetic_servos import (
    NOISY_MAX_ERR_RAD_S,
    NOISY_RMS_ERR_RAD_S,
    STOP_TOL_US,
    TRUE_SERVOS,
    TrueServo,
    curve_errors,
    synthetic_measurements,
)

from mobipulator.errors import InvalidValueError
from mobipulator.hardware.calibration import (
    Calibration,
    ServoCalibration,
    SpeedCurve,
    calibration_from_dict,
    calibration_to_toml,
    load_calibration,
    nominal_calibration,
    pchip_eval,
    pchip_slopes,
    pulses_to_wheel_speeds,
    saturated_wheels,
    save_calibration,
    wheel_speeds_to_pulses,
)
from mobipulator.hardware.calibration_fit import (
    Measurement,
    fit_calibration,
    isotonic_increasing,
    rate_from_timings,
    read_measurements_csv,
    write_measurements_csv,
)
from mobipulator.hardware.calibration_procedure import (
    MOTION_PROMPT_SUFFIX,
    CalibrationAborted,
    ProcedureSettings,
    run_calibration_procedure,
)

# Without noise, only the interpolation between the measured pulse widths is left (rad/s).
EXACT_MAX_ERR_RAD_S = 0.1
EXACT_RMS_ERR_RAD_S = 0.02


# --------------------------------------------------------------------------- PCHIP, isotonic


def test_pchip_reproduces_cubic_free_data_exactly_at_knots_and_lines_everywhere() -> None:
    x = np.array([0.0, 1.0, 3.0, 4.0, 7.0])
    y = 2.0 * x + 1.0
    m = pchip_slopes(x, y)
    np.testing.assert_allclose(m, 2.0)
    xq = np.linspace(0.0, 7.0, 50)
    np.testing.assert_allclose(pchip_eval(x, y, m, xq), 2.0 * xq + 1.0, atol=1e-12)


def test_pchip_slopes_match_fritsch_carlson_by_hand() -> None:
    # Interior slope = weighted harmonic mean of the secants 1 and 3 with h = 1, 2.
    x = np.array([0.0, 1.0, 3.0])
    y = np.array([0.0, 1.0, 7.0])
    m = pchip_slopes(x, y)
    w1, w2 = 2 * 2 + 1, 2 + 2 * 1
    assert m[1] == pytest.approx((w1 + w2) / (w1 / 1.0 + w2 / 3.0))
    # End slopes by the non-centred three-point formula (no clipping needed here).
    assert m[0] == pytest.approx(((2 * 1 + 2) * 1.0 - 1 * 3.0) / 3.0)
    assert m[2] == pytest.approx(((2 * 2 + 1) * 3.0 - 2 * 1.0) / 3.0)
    # Clipping: an end slope against the secant's sign becomes 0, beyond 3x the secant 3x.
    m = pchip_slopes(np.array([0.0, 1.0, 2.0]), np.array([0.0, 0.1, 2.0]))
    assert m[0] == 0.0
    m = pchip_slopes(np.array([0.0, 1.0, 1.1]), np.array([0.0, 1.0, 0.0]))
    assert m[0] == pytest.approx(3.0)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(0.1, 50.0), min_size=1, max_size=8),
    st.lists(st.floats(0.0, 2.0), min_size=8, max_size=8),
)
def test_speed_curve_is_monotone_and_inverse_is_consistent(
    dx: list[float], dy: list[float]
) -> None:
    offsets = np.concatenate([[0.0], np.cumsum(dx)])
    speeds = np.concatenate([[0.0], np.cumsum(dy[: len(dx)])])
    if speeds[-1] <= 0.0:
        speeds[-1] = 1.0
    curve = SpeedCurve(tuple(offsets), tuple(speeds))
    q = np.linspace(-5.0, offsets[-1] + 5.0, 800)
    v = curve.speed(q)
    assert np.all(np.diff(v) >= -1e-12)
    np.testing.assert_allclose(curve.speed(offsets), speeds, atol=1e-12)
    targets = np.linspace(0.0, speeds[-1], 37)
    inv = curve.offset_for_speed(targets)
    np.testing.assert_allclose(curve.speed(inv), targets, atol=1e-9)
    # The inverse picks the smallest offset reaching the speed.
    assert np.all(curve.speed(np.maximum(inv - 1e-6, 0.0)) <= targets + 1e-9)


def test_isotonic_regression_against_brute_force() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        y = rng.normal(size=6)
        w = rng.uniform(0.5, 3.0, size=6)
        fit = isotonic_increasing(y, w)
        assert np.all(np.diff(fit) >= -1e-12)
        # Any non-decreasing competitor (a sorted random vector) has a weighted error as big or more
        best = float(np.sum(w * (fit - y) ** 2))
        for _ in range(200):
            other = np.sort(rng.normal(size=6) + rng.normal())
            assert np.sum(w * (other - y) ** 2) >= best - 1e-12


def test_rate_from_timings_ignores_a_missed_keystroke() -> None:
    angles = np.radians([30, 45, 60, 90, 180, 360])
    times = angles / 2.5
    times[2] += 3.0  # the person pressed Enter three seconds late once
    assert rate_from_timings(angles, times) == pytest.approx(2.5, rel=1e-12)


# --------------------------------------------------------------------------- conversions


def test_nominal_calibration_mirrors_the_right_side() -> None:
    cal = nominal_calibration()
    p = wheel_speeds_to_pulses(cal, [2.0, 2.0, 2.0, 2.0])
    assert p[0] > 1500 and p[2] > 1500
    assert p[1] < 1500 and p[3] < 1500
    assert p[0] - 1500 == 1500 - p[1]
    np.testing.assert_array_equal(wheel_speeds_to_pulses(cal, [0.0] * 4), [1500] * 4)
    back = pulses_to_wheel_speeds(cal, p)
    np.testing.assert_allclose(back, 2.0, atol=0.04)
    assert np.all(back > 0)


def test_mounting_sign_flips_the_pulse_side() -> None:
    cal = nominal_calibration()
    servo = cal.servo(1)
    flipped = ServoCalibration(1, servo.stop_pulse_us, -1, servo.above_stop, servo.below_stop)
    for w in (-3.0, -0.5, 0.7, 4.0):
        assert servo.integer_pulse_for_speed(w) - 1500 == -(
            flipped.integer_pulse_for_speed(w) - 1500
        )
        assert float(flipped.wheel_speed(servo.integer_pulse_for_speed(w))) == pytest.approx(
            -float(servo.wheel_speed(servo.integer_pulse_for_speed(w)))
        )


@functools.cache
def _fitted_calibration() -> Calibration:
    return fit_calibration(synthetic_measurements(np.random.default_rng(0))).calibration


@settings(max_examples=150, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4))
def test_pulses_are_the_best_integers_and_speeds_invert(fractions: list[float]) -> None:
    cal = _fitted_calibration()
    vmax = cal.max_wheel_speeds_rad_s()
    w = np.array([f * (vmax[0, i] if f >= 0 else vmax[1, i]) for i, f in enumerate(fractions)])
    p = wheel_speeds_to_pulses(cal, w)
    assert p.dtype == np.int64
    achieved = pulses_to_wheel_speeds(cal, p)
    for i, servo in enumerate(cal.servos):
        lo, hi = servo.pulse_range_us
        assert lo <= p[i] <= hi
        err = abs(achieved[i] - w[i])
        for q in (p[i] - 1, p[i] + 1):
            if lo <= q <= hi:
                assert err <= abs(float(servo.wheel_speed(q)) - w[i]) + 1e-12
        # Continuous inverse is exact.
        assert float(servo.wheel_speed(servo.pulse_for_speed(w[i]))) == pytest.approx(
            w[i], abs=1e-9
        )
    # Forward then inverse on integer pulses returns the same pulses where the curve is strictly
    # increasing (outside the dead band).
    again = wheel_speeds_to_pulses(cal, achieved)
    moving = np.abs(achieved) > 1e-9
    np.testing.assert_array_equal(again[moving], p[moving])


def test_saturation_raises_naming_the_wheel_or_clamps() -> None:
    cal = nominal_calibration()
    top = cal.servo(3).max_wheel_speed_rad_s(forward=True)
    w = [0.0, 0.0, top * 1.01, 0.0]
    with pytest.raises(InvalidValueError, match=r"wheel 3") as info:
        wheel_speeds_to_pulses(cal, w)
    assert info.value.value == pytest.approx(top * 1.01)
    assert "4.55" in info.value.accepted
    np.testing.assert_array_equal(saturated_wheels(cal, w), [False, False, True, False])
    clamped = wheel_speeds_to_pulses(cal, w, clamp=True)
    assert clamped[2] == cal.servo(3).pulse_range_us[1]
    batch = np.array([[0.0, 0.0, 0.0, 0.0], [0.0, -top * 2, 0.0, 0.0]])
    with pytest.raises(InvalidValueError, match=r"wheel_speeds\[1\]\[1\] \(wheel 2\)"):
        wheel_speeds_to_pulses(cal, batch)
    with pytest.raises(InvalidValueError, match="shape"):
        wheel_speeds_to_pulses(cal, [1.0, 2.0])


# --------------------------------------------------------------------------- TOML


def test_toml_round_trip_is_exact(tmp_path: Path) -> None:
    fit = fit_calibration(synthetic_measurements(np.random.default_rng(5)), source='from "x"\tÿ')
    path = tmp_path / "servos.toml"
    save_calibration(fit.calibration, path)
    assert load_calibration(path) == fit.calibration
    assert load_calibration(path).source == 'from "x"\tÿ'


def _nominal_dict() -> dict:
    import tomllib

    return tomllib.loads(calibration_to_toml(nominal_calibration()))


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda d: d.update(format="other"), "format"),
        (lambda d: d.update(version=2), "version"),
        (lambda d: d["wheel"].pop("3"), "wheel"),
        (lambda d: d["wheel"]["2"].update(mounting_sign=0), "wheel.2.mounting_sign"),
        (lambda d: d["wheel"]["2"].pop("stop_pulse_us"), "wheel.2.stop_pulse_us"),
        (lambda d: d["wheel"]["1"].update(stop_pulse_us="1500"), "wheel.1.stop_pulse_us"),
        (lambda d: d["wheel"]["1"].update(stop_pulse_us=2400.0), "wheel.1.stop_pulse_us"),
        (lambda d: d["wheel"]["4"].update(colour="red"), "wheel.4.colour"),
        (
            lambda d: d["wheel"]["4"]["below_stop"]["speed_rad_s"].reverse(),
            "wheel.4.below_stop.speed_rad_s",
        ),
        (
            lambda d: d["wheel"]["4"]["above_stop"]["offset_us"].pop(),
            "wheel.4.above_stop.offset_us",
        ),
    ],
)
def test_bad_calibration_files_name_the_key(tmp_path: Path, edit, field: str) -> None:
    data = _nominal_dict()
    edit(data)
    with pytest.raises(InvalidValueError) as info:
        calibration_from_dict(data, source="servos.toml")
    assert info.value.field == field
    assert info.value.source == "servos.toml"
    assert info.value.accepted


def test_unreadable_toml_is_an_invalid_value(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("format = \n")
    with pytest.raises(InvalidValueError, match="valid TOML"):
        load_calibration(path)
    with pytest.raises(InvalidValueError, match="readable calibration file"):
        load_calibration(tmp_path / "missing.toml")


# --------------------------------------------------------------------------- fitting


@pytest.mark.parametrize("with_still", [True, False])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fit_recovers_known_curves_from_noisy_timings(seed: int, with_still: bool) -> None:
    fit = fit_calibration(
        synthetic_measurements(np.random.default_rng(seed), with_still=with_still)
    )
    for s, (max_err, rms_err) in zip(
        TRUE_SERVOS, curve_errors(fit.calibration, TRUE_SERVOS), strict=True
    ):
        servo = fit.calibration.servo(s.wheel)
        assert abs(servo.stop_pulse_us - s.stop_pulse_us) < STOP_TOL_US
        assert servo.mounting_sign == s.mounting_sign
        assert max_err < NOISY_MAX_ERR_RAD_S
        assert rms_err < NOISY_RMS_ERR_RAD_S
        for branch in ("above_stop", "below_stop"):
            curve = servo.curve(branch)
            assert np.all(np.diff(curve.speed(np.linspace(0, 300, 3001))) >= -1e-12)
    rms = fit.rms_rad_s()
    assert set(rms) == {(w, b) for w in (1, 2, 3, 4) for b in ("above_stop", "below_stop")}
    assert len(fit.residuals) == sum(
        1
        for m in synthetic_measurements(np.random.default_rng(seed), with_still=with_still)
        if m.direction != "still"
    )


def test_fit_without_noise_is_limited_by_interpolation_only() -> None:
    import synthetic_servos

    old = synthetic_servos.REACTION_SD_S
    synthetic_servos.REACTION_SD_S = 0.0
    try:
        fit = fit_calibration(synthetic_measurements(np.random.default_rng(0)))
    finally:
        synthetic_servos.REACTION_SD_S = old
    for max_err, rms_err in curve_errors(fit.calibration, TRUE_SERVOS):
        assert max_err < EXACT_MAX_ERR_RAD_S
        assert rms_err < EXACT_RMS_ERR_RAD_S
    assert max(fit.rms_rad_s().values()) < 1e-9  # timings exact: the knots are the data


def test_fit_rejects_rows_turning_the_wrong_way() -> None:
    rows = synthetic_measurements(np.random.default_rng(0))
    first = next(m for m in rows if m.wheel == 1 and m.direction == "forward")
    wrong = Measurement(1, first.pulse_us, "backward", 360.0, 2.0)
    with pytest.raises(InvalidValueError, match=r"wheel 1, pulse_us"):
        fit_calibration([*rows, Measurement(1, 1300.0, "forward", 360.0, 2.0), wrong])
    with pytest.raises(InvalidValueError, match="wheel 4"):
        fit_calibration([m for m in rows if m.wheel != 4])


def test_csv_round_trip_and_errors(tmp_path: Path) -> None:
    rows = synthetic_measurements(np.random.default_rng(0))
    path = tmp_path / "m.csv"
    write_measurements_csv(rows, path)
    back = read_measurements_csv(path)
    assert len(back) == len(rows)
    for a, b in zip(rows, back, strict=True):
        assert (a.wheel, a.pulse_us, a.direction, a.angle_deg) == (
            b.wheel,
            b.pulse_us,
            b.direction,
            b.angle_deg,
        )
        assert a.time_s == pytest.approx(b.time_s, abs=5e-5)
    bad = tmp_path / "bad.csv"
    bad.write_text("# comment\nwheel,pulse_us,direction,angle_deg,time_s\n1,1600,sideways,90,1\n")
    with pytest.raises(InvalidValueError) as info:
        read_measurements_csv(bad)
    assert info.value.field == "direction" and info.value.source == f"{bad}:3"
    bad.write_text("wheel,pulse,direction,angle_deg,time_s\n")
    with pytest.raises(InvalidValueError, match="header"):
        read_measurements_csv(bad)
    bad.write_text("wheel,pulse_us,direction,angle_deg,time_s\n5,1600,forward,90,1\n")
    with pytest.raises(InvalidValueError, match="wheel"):
        read_measurements_csv(bad)


def test_example_csv_fits() -> None:
    path = Path(__file__).parents[2] / "examples" / "servo-measurements.csv"
    fit = fit_calibration(read_measurements_csv(path))
    for servo in fit.calibration.servos:
        assert 1450 < servo.stop_pulse_us < 1550
        assert 3.0 < servo.above_stop.max_speed_rad_s < 6.0


# --------------------------------------------------------------------------- interactive dialog


class SimulatedServos:
    """Four true servos behind the PulseOutput interface: records what the dialog drives."""

    def __init__(self, truth: tuple[TrueServo, ...]) -> None:
        self.truth = truth
        self.pulses = [1500, 1500, 1500, 1500]
        self.stop_pulses = [1500, 1500, 1500, 1500]
        self.history: list[list[int]] = []

    def set_pulses(self, pulse_us) -> None:
        self.pulses = [int(p) for p in pulse_us]
        self.history.append(list(self.pulses))

    def stop(self, stop_pulse_us) -> None:
        self.stop_pulses = [int(p) for p in stop_pulse_us]
        self.set_pulses(self.stop_pulses)


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class FakeOperator:
    """A person watching the wheel named in the prompt: answers from the true servo motion and
    presses Enter when the mark passes, late by a random reaction time; time passes on the clock."""

    def __init__(
        self,
        servos: SimulatedServos,
        clock: FakeClock,
        rng: np.random.Generator,
        quit_after: int | None = None,
    ) -> None:
        self.servos, self.clock, self.rng = servos, clock, rng
        self.prompts: list[str] = []
        self.reaction = 0.0
        self.mark_t = 0.0
        self.quit_after = quit_after
        self.observed: list[list[int]] = []  # the four pulses at each prompt

    def __call__(self, prompt: str) -> str:
        self.prompts.append(prompt)
        if self.quit_after is not None and len(self.prompts) > self.quit_after:
            return "q"
        self.observed.append(list(self.servos.pulses))
        wheel = int(re.search(r"wheel (\d)", prompt).group(1))
        true = self.servos.truth[wheel - 1]
        w = float(true.wheel_speed(self.servos.pulses[wheel - 1]))
        self.clock.t += 0.5  # looking
        if prompt.endswith(MOTION_PROMPT_SUFFIX):
            if abs(w) < 1e-9:
                return "still"
            return "f" if w > 0 else "b"
        turned = re.search(r"turned ([0-9.]+) degrees", prompt)
        if turned is None:  # start: wait for the mark, then press
            self.mark_t = self.clock.t + self.rng.uniform(0.0, 2 * math.pi / abs(w))
            self.reaction = self.rng.normal(0.2, 0.03)
            self.clock.t = self.mark_t + self.reaction
            return ""
        angle = math.radians(float(turned.group(1)))
        self.clock.t = self.mark_t + angle / abs(w) + self.rng.normal(0.2, 0.03)
        return ""


def test_interactive_dialog_recovers_stop_pulses_and_curves() -> None:
    sim = SimulatedServos(TRUE_SERVOS)
    clock = FakeClock()
    operator = FakeOperator(sim, clock, np.random.default_rng(11))
    messages: list[str] = []
    settings_ = ProcedureSettings(
        offsets_us=(10, 20, 35, 60, 100, 150, 220), angles_deg=(90.0, 360.0), repeats=2
    )
    result = run_calibration_procedure(
        sim, settings_, ask=operator, clock=clock, say=messages.append
    )
    assert result.fit is not None
    for s, stop in zip(TRUE_SERVOS, result.stops, strict=True):
        # The bisection finds the integer edges of the dead band: centre within half a microsecond
        # of the true stop (the band's integer ends round inwards by up to 1 us each side).
        assert abs(stop.stop_pulse_us - s.stop_pulse_us) <= 0.5 + 1e-9
        assert stop.mounting_sign == s.mounting_sign
        assert stop.still_high_us - stop.still_low_us <= 2 * s.deadband_us
        assert result.fit.calibration.servo(s.wheel).stop_pulse_us == stop.stop_pulse_us
    for max_err, rms_err in curve_errors(result.fit.calibration, TRUE_SERVOS):
        assert max_err < NOISY_MAX_ERR_RAD_S
        assert rms_err < NOISY_RMS_ERR_RAD_S
    # Ends with every servo at its stop pulse, which is also the output's own stop pulse.
    assert sim.pulses == sim.stop_pulses == [round(s.stop_pulse_us) for s in result.stops]
    # Every rotation was timed with the three other wheels at their (found) stop pulses.
    stops = [round(s.stop_pulse_us) for s in result.stops]
    for prompt, pulses in zip(operator.prompts, operator.observed, strict=True):
        if "press Enter" in prompt:
            wheel = int(prompt.split()[1].rstrip(":"))
            assert [q for i, q in enumerate(pulses) if i != wheel - 1] == [
                q for i, q in enumerate(stops) if i != wheel - 1
            ]
    assert len(operator.prompts) < 4 * (2 + 3 * 8 + 7 * 2 * 2 * 2 * 2)


def test_dialog_quit_stops_the_servos() -> None:
    sim = SimulatedServos(TRUE_SERVOS)
    clock = FakeClock()
    operator = FakeOperator(sim, clock, np.random.default_rng(0), quit_after=30)
    with pytest.raises(CalibrationAborted):
        run_calibration_procedure(
            sim, ProcedureSettings(), ask=operator, clock=clock, say=lambda _m: None
        )
    # Quit during the stop search of a later wheel: the wheels before it end at their found stop
    # pulses, the others at the nominal one; the output falls back to the same.
    current = int(re.search(r"wheel (\d)", operator.prompts[-2]).group(1))
    assert current >= 2
    for s, pulse in zip(TRUE_SERVOS, sim.pulses, strict=True):
        if s.wheel < current:
            assert abs(pulse - s.stop_pulse_us) <= 1
        else:
            assert pulse == 1500
    assert sim.stop_pulses == sim.pulses


def test_quit_at_the_second_timing_prompt_ends_the_dialog() -> None:
    sim = SimulatedServos(TRUE_SERVOS)
    clock = FakeClock()
    operator = FakeOperator(sim, clock, np.random.default_rng(0))

    def ask(prompt: str) -> str:
        answer = operator(prompt)
        return "q" if "has turned" in prompt else answer

    with pytest.raises(CalibrationAborted):
        run_calibration_procedure(sim, ProcedureSettings(), ask=ask, clock=clock, say=print)
    assert "has turned" in operator.prompts[-1]
    assert sim.pulses == sim.stop_pulses
    assert all(abs(p - s.stop_pulse_us) <= 1 for p, s in zip(sim.pulses, TRUE_SERVOS, strict=True))


def test_dialog_rejects_a_search_range_that_does_not_bracket_the_stop() -> None:
    sim = SimulatedServos(TRUE_SERVOS)
    clock = FakeClock()
    operator = FakeOperator(sim, clock, np.random.default_rng(0))
    with pytest.raises(InvalidValueError, match="search range of wheel 1"):
        run_calibration_procedure(
            sim,
            ProcedureSettings(search_low_us=1520, search_high_us=1700),
            ask=operator,
            clock=clock,
            say=lambda _m: None,
        )


def test_calibrate_command_fits_the_example_csv(tmp_path: Path, capsys) -> None:
    from mobipulator.cli import main

    example = Path(__file__).parents[2] / "examples" / "servo-measurements.csv"
    out_toml, png = tmp_path / "servos.toml", tmp_path / "curves.png"
    assert (
        main(["calibrate", "--from-csv", str(example), "-o", str(out_toml), "--plot", str(png)])
        == 0
    )
    out = capsys.readouterr().out
    assert "rms_rad_s" in out and f"calibration written to {out_toml}" in out
    cal = load_calibration(out_toml)
    assert (
        cal
        == fit_calibration(read_measurements_csv(example), source=f"fit of {example}").calibration
    )
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    bad = tmp_path / "bad.csv"
    bad.write_text("wheel,pulse_us,direction,angle_deg,time_s\n1,1600,forward,90,-1\n")
    assert main(["calibrate", "--from-csv", str(bad), "-o", str(out_toml)]) == 2
    assert "time_s = -1.0" in capsys.readouterr().err
    assert (
        main(["calibrate", "--from-csv", str(example), "-o", str(out_toml), "--mounting", "1,1,1"])
        == 2
    )


def test_calibrate_interrupted_while_plotting_leaves_both_old_outputs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The calibration and its plot are one set of outputs: a Ctrl-C (or SIGTERM) while the
    plot renders leaves the old calibration as well as the old plot, and no temporary file."""
    import mobipulator.viz.calibration_plot as calibration_plot
    from mobipulator.cli import main

    def interrupted(*_args: object, **_kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(calibration_plot, "plot_calibration", interrupted)
    example = Path(__file__).parents[2] / "examples" / "servo-measurements.csv"
    out_toml, png = tmp_path / "servos.toml", tmp_path / "curves.png"
    out_toml.write_text("old calibration\n")
    png.write_bytes(b"old plot")
    argv = ["calibrate", "--from-csv", str(example), "-o", str(out_toml), "--plot", str(png)]
    try:
        code = main(argv)
    except KeyboardInterrupt:
        code = 130
    assert code == 130
    assert out_toml.read_text() == "old calibration\n" and png.read_bytes() == b"old plot"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["curves.png", "servos.toml"]
