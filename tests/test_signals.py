"""SIGTERM and SIGINT half-way through every command that writes a file: status 130, one line,
the old output byte for byte as it was, no temporary file left.

"Half-way" is as soon as the command has begun to write its output (its temporary file or
staging folder has appeared next to the output) or, for a command that writes only at the end,
once it has worked for a while after start-up (CPU time). The commands run side by side, each
in its own process, so that the whole test takes a few seconds of wall-clock time.
"""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest

from support import ROOT, skip_or_fail

EXAMPLE_LAYOUT = ROOT / "examples" / "camera.toml"
SCENARIO = ROOT / "scenarios" / "a4-carry.toml"
PLAN = ROOT / "plans" / "parallel-park.json"
OLD = b"# the old output, which an interrupted command must leave alone\n"
#: A hard task (an A4 sheet turned 153 degrees on a 0.5 x 0.4 m desk): the planner works on.
HARD = (
    "[robot]\nstart = [0.198689, 0.199625, 0.214097]\n[desk]\nsize = [0.5, 0.4]\n"
    '[sheet]\npreset = "A4"\nstart = [0.335116, 0.213794, 2.96493]\n'
    "goal = [0.26949, 0.16504, 0.302441]\n"
)


@dataclass
class Job:
    """One command, the outputs it must leave alone, and when it is half-way.

    Attributes:
        argv: after ``mobipulator``; ``{d}`` is the job's folder, ``{i}`` the inputs'.
        outputs: files (in the folder) made with OLD content first; a name ending in ``/`` is
            a folder with one old file in it.
        cpu_s: signal once the process has used this much CPU time, if no temporary file
            has appeared before.
        kept_ok: instead of "old output intact", a check of what the command keeps on purpose
            (a campaign keeps the rows it finished).
    """

    name: str
    argv: list[str]
    outputs: list[str]
    cpu_s: float = 1.2
    kept_ok: Callable[[Path], None] | None = None


def _cpu_seconds(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _state(pid: int) -> str:
    """The process state letter of /proc/PID/stat ("T" stopped, "Z" ended), "" when gone."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return ""


def _fresh_signals() -> None:
    """In the child: SIGINT and SIGTERM as a shell gives them (not blocked, default action),
    whatever an earlier test left in this process (a blocked mask is inherited by exec)."""
    signal.pthread_sigmask(signal.SIG_SETMASK, [])
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_DFL)


def _writing(folder: Path) -> bool:
    return any(".tmp" in p.name or ".mobipulator-staging" in p.name for p in _walk(folder))


def _walk(folder: Path) -> list[Path]:
    out = []
    for p in folder.iterdir():
        out.append(p)
        if p.is_dir():
            out += list(p.iterdir())
    return out


def _many_tags_layout() -> str:
    lines = ['[markers]\nfamily = "tag36h10"\n']
    for i, (x, y) in enumerate([(0.05, 0.05), (1.15, 0.05), (1.15, 0.75), (0.05, 0.75)]):
        lines.append(f"[[markers.desk]]\nid = {i}\ncenter = [{x}, {y}]\nsize = 0.03\n")
    lines.append("[markers.robot]\nid = 4\ncenter = [0.0, 0.0]\nsize = 0.03\nheight = 0.05\n")
    for i in range(5, 1200):
        lines.append(f"[[markers.sheet]]\nid = {i}\ncenter = [0.0, 0.0]\nsize = 0.01\n")
    return "\n".join(lines)


def _campaign_kept(d: Path) -> None:
    from mobipulator.campaign import load

    out = d / "r.csv"
    if out.exists():  # the rows finished before the signal, a complete table
        assert load(out).num_rows < 40


def _inputs(d: Path) -> None:
    """The inputs every job reads: a video, ChArUco photos, layouts, a spec, a hard task."""
    import cv2

    from mobipulator.perception.calibrate import CharucoBoardSpec
    from mobipulator.perception.camera import overhead_camera
    from mobipulator.perception.layout import CameraIntrinsics, load_layout
    from mobipulator.perception.render import (
        RenderOptions,
        SyntheticCamera,
        random_state,
        render_plane,
    )

    layout = load_layout(EXAMPLE_LAYOUT)
    assert layout.camera is not None
    desk = np.array([1.2, 0.8])
    rng = np.random.default_rng(5)
    synth = SyntheticCamera(layout, overhead_camera(layout.camera, desk / 2, 1.0, tilt=0.2))
    img = cv2.cvtColor(synth.render(random_state(rng, desk, layout.scene.sheet_size), rng), 8)
    writer = cv2.VideoWriter(str(d / "in.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 10, (1280, 960))
    for _ in range(40):
        writer.write(img)
    writer.release()
    board = CharucoBoardSpec((7, 5), 0.04, 0.03, "DICT_5X5_100").image(120, 0.5)
    size_m = (8 * 0.04, 6 * 0.04)
    truth = CameraIntrinsics(
        (640, 480), np.array([[520.0, 0, 322], [0, 520.0, 236], [0, 0, 1]]), np.zeros(5)
    )
    views = [
        (0.45, 0.5, 0.0),
        (0.45, 0.5, 1.2),
        (0.5, 0.45, 2.5),
        (0.42, 0.35, 3.6),
        (0.5, 0.3, 4.8),
    ]
    for k, (h, tilt, az) in enumerate(views):
        cam = overhead_camera(truth, np.array(size_m) / 2, h, tilt=tilt, azimuth=az)
        photo = render_plane(board, size_m, cam, rng, RenderOptions(blur_sigma_px=0.8))
        for copy in range(4):  # the same views again (noise differs): more work for the fit
            noisy = np.clip(photo + rng.normal(0, 2.0, photo.shape), 0, 255).astype(np.uint8)
            cv2.imwrite(str(d / f"charuco-{k}-{copy}.png"), noisy)
    (d / "tags.toml").write_text(_many_tags_layout())
    (d / "hard.toml").write_text(HARD)
    from mobipulator.campaign import load_spec, run_campaign

    (d / "small.toml").write_text(
        f'name = "small"\nscenarios = ["{SCENARIO}"]\nruns = 2\nmode = ["ideal"]\n'
    )
    run_campaign(load_spec(d / "small.toml"), d / "results.csv", progress=False)
    (d / "spec.toml").write_text(
        f'name = "s"\nscenarios = ["{SCENARIO}"]\nruns = 20\nmode = ["ideal", "open-loop"]\n'
        '[vary]\n"robot.start" = { jitter = [0.002, 0.002, 0.01] }\n'
    )


def _jobs(d: Path) -> list[Job]:
    photos = sorted(str(p) for p in d.glob("charuco-*.png"))
    return [
        Job(
            "plan",
            ["plan", "{i}/hard.toml", "-o", "{d}/o.json", "--time-budget", "120"],
            ["o.json"],
            cpu_s=1.0,
        ),
        Job(
            "simulate --plot",
            ["simulate", str(SCENARIO), str(PLAN), "--physics", "friction", "--plot", "{d}/o.png"],
            ["o.png"],
            cpu_s=1.0,
        ),
        Job("view -o", ["view", str(SCENARIO), str(PLAN), "-o", "{d}/v/"], ["v/"]),
        Job("demo -o", ["demo", "-o", "{d}/v/", "--time-budget", "5"], ["v/"]),
        Job(
            "run --plot --html",
            ["run", str(SCENARIO), "--plot", "{d}/o.png", "--html", "{d}/o.html"],
            ["o.png", "o.html"],
            cpu_s=1.0,
        ),
        Job(
            "calibrate --from-csv",
            [
                "calibrate",
                "--from-csv",
                str(ROOT / "examples" / "servo-measurements.csv"),
                "-o",
                "{d}/o.toml",
                "--plot",
                "{d}/o.png",
            ],
            ["o.toml", "o.png"],
            cpu_s=1.1,
        ),
        Job(
            "track -o --overlay",
            [
                "track",
                "{i}/in.mp4",
                "--layout",
                str(EXAMPLE_LAYOUT),
                "-o",
                "{d}/o.jsonl",
                "--overlay",
                "{d}/o.mp4",
            ],
            ["o.jsonl", "o.mp4"],
        ),
        Job(
            "markers print",
            ["markers", "print", "-o", "{d}/o.pdf", "--layout", "{i}/tags.toml"],
            ["o.pdf"],
        ),
        Job(
            "camera board",
            ["camera", "board", "-o", "{d}/o.png", "--squares", "9x7", "--px-per-square", "700"],
            ["o.png"],
        ),
        Job(
            "camera calibrate",
            ["camera", "calibrate", *photos, "-o", "{d}/o.toml"],
            ["o.toml"],
            cpu_s=0.6,
        ),
        Job(
            "campaign",
            ["campaign", "{i}/spec.toml", "-o", "{d}/r.csv", "--serial", "-q"],
            [],
            kept_ok=_campaign_kept,
        ),
        Job(
            "campaign report",
            ["campaign", "report", "{i}/results.csv", "-o", "{d}/rep/"],
            ["rep/"],
            cpu_s=1.3,
        ),
    ]


def _start(
    job: Job, folder: Path, inputs: Path, sig: int
) -> tuple[Job, Path, int, subprocess.Popen[str]]:
    folder.mkdir()
    for name in job.outputs:
        if name.endswith("/"):
            (folder / name).mkdir()
            (folder / name / "summary.md").write_bytes(OLD)
        else:
            (folder / name).write_bytes(OLD)
    argv = [a.replace("{d}", str(folder)).replace("{i}", str(inputs)) for a in job.argv]
    proc = subprocess.Popen(
        [sys.executable, "-m", "mobipulator.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
        cwd=folder,
        preexec_fn=_fresh_signals,
    )
    return job, folder, sig, proc


def _old_files(folder: Path, job: Job) -> list[Path]:
    return [folder / n / "summary.md" if n.endswith("/") else folder / n for n in job.outputs]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    for module in ("cv2", "pupil_apriltags", "pyarrow", "tomlkit"):
        if importlib.util.find_spec(module) is None:
            skip_or_fail(f"missing {module} (pip install -e '.[test]')")
    d = tmp_path_factory.mktemp("signal-inputs")
    _inputs(d)
    return d


#: The commands also stopped with SIGINT (every one is stopped with SIGTERM): the main handler
#: is the same for both, so SIGINT is tried where an output is streamed or has many parts.
SIGINT_TOO = ("track -o --overlay", "markers print", "campaign")


def _signal_half_way(
    running: list[tuple[Job, Path, int, subprocess.Popen[str]]],
) -> list[Path]:
    """Signal each command once it is at work; the folders of those that ended before."""
    pending = list(running)
    t0 = time.monotonic()
    late = []
    while pending and time.monotonic() - t0 < 60:
        for item in list(pending):
            job, folder, s, proc = item
            if proc.poll() is not None:
                late.append(folder)  # it finished before it was half-way: too fast a job
                pending.remove(item)
            elif _writing(folder) or _cpu_seconds(proc.pid) >= job.cpu_s:
                # Stopped first, so the signal surely lands while the command is at work: a
                # job that ended meanwhile counts as "finished before the signal".
                os.kill(proc.pid, signal.SIGSTOP)
                while _state(proc.pid) not in ("T", "Z", ""):
                    time.sleep(0.001)
                if _state(proc.pid) == "T":
                    proc.send_signal(s)
                    os.kill(proc.pid, signal.SIGCONT)
                else:
                    late.append(folder)
                pending.remove(item)
        time.sleep(0.01)
    return late


#: A command that ended before the signal (a fast machine, or its temporary file lived between
#: two polls) is started again with a threshold this much earlier, up to ROUNDS times in all.
EARLIER = 0.6
ROUNDS = 3
#: Not earlier than this (CPU s): start-up (imports) takes about 0.3 s.
FLOOR_S = 0.45


def test_a_signal_half_way_leaves_every_old_output_intact(tmp_path: Path, inputs: Path) -> None:
    jobs = [(j, signal.SIGTERM) for j in _jobs(inputs)]
    jobs += [(j, signal.SIGINT) for j in _jobs(inputs) if j.name in SIGINT_TOO]
    problems: list[str] = []
    k = 0
    for round_ in range(ROUNDS):
        running = []
        for j, sig in jobs:
            running.append(_start(j, tmp_path / f"job{k}", inputs, sig))
            k += 1
        late = _signal_half_way(running)
        signalled = time.monotonic()
        again = []
        for job, folder, sig, proc in running:
            name = f"{job.name} ({signal.Signals(sig).name})"
            try:
                _out, err = proc.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()
                problems.append(f"{name}: did not stop")
                continue
            if folder in late or _done_before(job, folder, sig, proc.returncode):
                if round_ + 1 < ROUNDS and proc.returncode in (0, -sig):
                    again.append((replace(job, cpu_s=max(job.cpu_s * EARLIER, FLOOR_S)), sig))
                else:
                    problems.append(
                        f"{name}: finished (exit {proc.returncode}) before the signal "
                        f"in {round_ + 1} rounds: {err[-200:]}"
                    )
                continue
            if os.environ.get("SIGNAL_TEST_TIMES"):
                print(f"{name}: ended {time.monotonic() - signalled:.1f} s after the last signal")
            problems += _check_stopped(name, job, folder, proc.returncode, err)
        jobs = again
        if not jobs:
            break
    assert not problems, "\n".join(problems)


def _done_before(job: Job, folder: Path, sig: int, code: int) -> bool:
    """The signal landed after the command had finished its work: killed by the signal's
    default action (``main`` had returned and put the previous handlers back, the interpreter
    was shutting down) with every output written anew and no temporary file left."""
    if code != -sig:
        return False
    olds = _old_files(folder, job)
    new = all(p.exists() and p.read_bytes() != OLD for p in olds if p.name != "summary.md")
    return bool(olds) and new and not any(_leftover(p) for p in _walk(folder))


def _check_stopped(name: str, job: Job, folder: Path, code: int, err: str) -> list[str]:
    """What is wrong with a command that got its signal half-way (empty when nothing)."""
    problems = []
    if code != 130:
        problems.append(f"{name}: exit {code}, stderr {err[-300:]!r}")
    lines = err.strip().splitlines()
    if (
        "Traceback" in err
        or not lines
        or (lines[-1] not in ("interrupted",) and not (lines[-1].startswith("interrupted:")))
    ):
        problems.append(f"{name}: stderr {err[-300:]!r}")
    for p in _old_files(folder, job):
        if not p.exists() or p.read_bytes() != OLD:
            problems.append(f"{name}: {p.name} changed")
    if job.kept_ok is not None:
        job.kept_ok(folder)
    left = [str(p.relative_to(folder)) for p in _walk(folder) if _leftover(p)]
    if left:
        problems.append(f"{name}: left {left}")
    return problems


def _leftover(p: Path) -> bool:
    return ".tmp" in p.name or ".mobipulator-staging" in p.name


#: Run with ``python -m`` as the test above runs the commands: the parser's imports are replaced
#: by string-``exec``'d code (what dataclasses and namedtuple run while a module is imported)
#: in which the SIGTERM lands.
_STOP_IN_EXEC = """\
import os, signal, sys
from mobipulator import cli
def build_parser(command=None):
    exec("os.kill(os.getpid(), signal.SIGTERM)\\nfor _ in range(100):\\n    pass")
    raise AssertionError("the SIGTERM was not raised inside the exec'd code")
cli.build_parser = build_parser
sys.exit(cli.main(["plan"]))
"""


def test_a_signal_in_exec_d_code_still_ends_with_status_130(tmp_path: Path) -> None:
    # CPython marks a KeyboardInterrupt that leaves string-exec'd code as unhandled even when
    # main catches it, and under ``python -m`` then kills itself with SIGINT (status -2).
    (tmp_path / "stop_in_exec.py").write_text(_STOP_IN_EXEC)
    proc = subprocess.run(
        [sys.executable, "-m", "stop_in_exec"],
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
        cwd=tmp_path,
        preexec_fn=_fresh_signals,
        timeout=60,
    )
    assert (proc.returncode, proc.stderr) == (130, "interrupted\n")
