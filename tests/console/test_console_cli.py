"""`mobipulator console` refuses bad flags with one line and exit status 2, before it serves."""

from __future__ import annotations

import socket

import pytest

from support import one_error_line, run_cli


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--calibration", "x.toml"], "--calibration = 'x.toml': expected only with --port"),
        (["--port", "/dev/ttyX"], "--port = '/dev/ttyX': expected --layout CAMERA.toml"),
        (["--port", "/dev/ttyX", "--sim"], "--sim = True: expected either --sim or --port"),
        (
            ["--port", "/dev/ttyX", "--open-loop", "--device", "0"],
            "--port = '/dev/ttyX': expected --layout CAMERA.toml and --device N together",
        ),
        (
            ["--port", "/dev/ttyX", "--layout", "no.toml", "--device", "0"],
            "--layout = 'no.toml': expected an existing camera layout TOML",
        ),
        (["--host", "0.0.0.0", "--token", "short"], "--token = '(hidden)': expected at least 8"),
        (
            ["--host", "no-such-host.invalid"],
            "--host = 'no-such-host.invalid': expected an address",
        ),
        (["--fast", "--speed", "2"], "--fast = True: expected either --fast or --speed X"),
        (["missing.toml"], "(file) = 'missing.toml': expected a readable scenario file"),
    ],
)
def test_bad_flags_are_one_line(capsys, args, says) -> None:
    code, out, err = run_cli(capsys, "console", *args, "--http-port", "0")
    assert code == 2 and out == ""
    assert says in one_error_line(err, "console")


@pytest.mark.parametrize(
    ("flag", "value"),
    [
        ("--speed", "0"),
        ("--http-port", "70000"),
        ("--rate-limit", "0.5"),
        ("--rate-limit", "nan"),
        ("--rate-limit", "10001"),
        ("--rate-limit", "inf"),
    ],
)
def test_out_of_range_numbers(capsys, flag, value) -> None:
    code, _, err = run_cli(capsys, "console", flag, value)
    assert code == 2 and f"argument {flag}: '{value}': expected" in err
    if flag == "--rate-limit":
        assert "expected requests a second per client in [1, 10000]" in err


def test_the_rate_limit_of_the_api_is_checked_too() -> None:
    import tomllib

    from mobipulator.console.app import create_app
    from mobipulator.console.session import Console
    from mobipulator.errors import InvalidValueError
    from mobipulator.scenario import default_scenario_text

    console = Console(tomllib.loads(default_scenario_text()), "default")
    for bad in (0.0, float("nan"), 2e4, True):
        with pytest.raises(InvalidValueError, match=r"--rate-limit = .*: expected requests a"):
            create_app(console, None, bad)  # type: ignore[arg-type]


def test_a_port_in_use_is_bad_input(capsys) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        code, out, err = run_cli(capsys, "console", "--http-port", str(port))
    assert code == 2 and out == ""
    assert f"--http-port = {port}: expected a free port on 127.0.0.1" in one_error_line(
        err, "console"
    )
