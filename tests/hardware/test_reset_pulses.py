"""A reset never lengthens a servo pulse: the virtual robot's wheel-speed glitch, found and kept.

The glitch (a wheel reading 3.15-3.58 rad/s where its pulse gave 1.59, one pulse of about
1609 us after stop pulses of 1500) came from the simulator harness, not the firmware: simavr's
reset clears the port registers without telling the pin's listeners, so a pulse in progress at a
reset stayed high on the recorded pins until the rebooted firmware wrote PORTB (about 340 us
later). A reset (the DTR reset each time a client opens the port, a fault) that landed in the last
340 us of a pulse made that pulse up to 340 us too long; the model servo read it as a wheel at up
to its speed cap. On the chip, reset tri-states the pins at once: the pulse is cut, never
lengthened. This test resets the board inside pulses of every channel at seeded random instants
(lock-step, deterministic) and audits every edge against the commanded widths.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from mobipulator.hardware import protocol as p
from mobipulator.hardware.simavr import (
    F_CPU_HZ,
    RESET_BROWN_OUT,
    RESET_EXTERNAL,
    SimulatedUno,
    audit_pulses,
)
from mobipulator.hardware.virtual_robot import load_trace

#: The inputs (219 bytes, 6 DTR resets, with their cycles) of a `robot sim --trace` run of
#: `robot set-stop`, then `robot status` and `robot jog --wheel 3 --pulse-us 1557` in turns,
#: recorded through the pty bridge with the old harness: its sixth reset, 1477.5 us into a
#: 1500 us stop pulse of wheel 1, made that pulse 1818.0 us long.
GLITCH_SCHEDULE = Path(__file__).parent / "data" / "reset-glitch-schedule.jsonl"
GLITCH_RISE_CYCLE = 30_673_614

STOPS = (1494, 1507, 1500, 1497)
CYCLES_PER_US = F_CPU_HZ // 1_000_000


def run_until_rise(uno: SimulatedUno, channel: int) -> int:
    """Run until ``channel`` rises; returns the rising edge's cycle."""
    seen = len(uno.edges)
    deadline = uno.cycle + 2 * 20_000 * CYCLES_PER_US
    while uno.cycle < deadline:
        uno.run_until(uno.cycle + 50 * CYCLES_PER_US)
        for e in uno.edges[seen:]:
            if e.channel == channel and e.level:
                return e.cycle
        seen = len(uno.edges)
    raise AssertionError(f"channel {channel} never rose")


def test_resets_inside_pulses_cut_them_at_the_reset_and_never_lengthen_them(fresh_uno) -> None:
    uno = fresh_uno
    uno.record_inputs = True
    rng = np.random.default_rng(25)
    assert isinstance(uno.request(p.StoreStopPulses(STOPS), 1), p.Ack)
    resets_in_a_pulse = []
    for k in range(48):
        channel = k % 4
        # The jog's switch from the stop pulses: one wheel on another width, then the reset.
        jog = list(STOPS)
        jog[int(rng.integers(4))] = int(rng.integers(1300, 1701))
        assert isinstance(uno.request(p.SetPulses(tuple(jog)), 2 + k % 200), p.Ack)  # type: ignore[arg-type]
        uno.run_for(0.021)  # the new widths are on from the next frame
        rise = run_until_rise(uno, channel)
        width_us = jog[channel]
        offset = int(rng.integers(1, int(min(width_us, 1300) * CYCLES_PER_US)))
        # The last 340 us of a pulse is where the old harness lengthened it: half the resets.
        if k % 2:
            offset = int((width_us - rng.uniform(5, 330)) * CYCLES_PER_US)
        target = rise + offset
        if uno.cycle < target:
            uno.run_until(target)
        if uno.levels()[channel]:
            resets_in_a_pulse.append((channel, uno.cycle))
        uno.reset(RESET_BROWN_OUT if k % 3 == 0 else RESET_EXTERNAL)
        uno.run_until_message(lambda r: isinstance(r.message, p.Ready), timeout_s=0.05)

    assert len(resets_in_a_pulse) >= 40
    anomalies = audit_pulses(uno.edges, uno.inputs)
    widths = [(a.pulse.channel, round(a.pulse.width_us, 1)) for a in anomalies]
    assert widths == [], f"pulses no command explains (channel, us): {widths}"
    falls = {(e.channel, e.cycle) for e in uno.edges if not e.level}
    # Each pulse a reset caught ends exactly at the reset's cycle, as on the chip.
    assert [r for r in resets_in_a_pulse if r not in falls] == []
    # Nothing longer than commanded anywhere: the old harness gave 1500 us stops up to 1840 us.
    longest = max(q.width_us for q in uno.pulses())
    assert longest <= 1700 + 3


def test_a_recorded_schedule_replays_cycle_for_cycle(fresh_uno, firmware_build, simulator_library):
    """The inputs a run recorded (bytes and resets with their cycles) give a fresh Uno the same
    pin edges: a glitch seen once through the host-timed bridge is reproduced exactly."""
    uno = fresh_uno
    uno.record_inputs = True
    start = uno.cycle
    assert isinstance(uno.request(p.SetStopPulses(STOPS), 1), p.Ack)
    assert isinstance(uno.request(p.SetPulses((1494, 1507, 1557, 1497)), 2), p.Ack)
    uno.run_for(0.0413)
    uno.reset(RESET_EXTERNAL)
    uno.run_for(0.0051)
    uno.write(p.encode_message(p.Heartbeat(), 3)[:3])  # half a frame, then a reset
    uno.reset(RESET_BROWN_OUT)
    uno.run_for(0.03)
    end = uno.cycle
    again = SimulatedUno(firmware_build.elf_path, simulator_library)
    try:
        again.replay([e for e in uno.inputs if e.cycle >= start], end)
        assert again.cycle == end
        assert again.edges == uno.edges
        assert [(o.cycle, o.value) for o in again.output] == [
            (o.cycle, o.value) for o in uno.output
        ]
    finally:
        again.close()


def test_the_recorded_glitch_schedule_gives_a_pulse_cut_at_the_reset(
    firmware_build, simulator_library
) -> None:
    inputs, _ = load_trace(GLITCH_SCHEDULE)
    resets = [e.cycle for e in inputs if e.kind == "reset"]
    uno = SimulatedUno(firmware_build.elf_path, simulator_library)
    try:
        uno.replay(inputs, GLITCH_RISE_CYCLE + 2_000 * CYCLES_PER_US)
        (pulse,) = [q for q in uno.pulses(0) if q.rise_cycle == GLITCH_RISE_CYCLE]
        # Old harness: fall at 30_702_702 (the rebooted firmware's first PORTB write), 1818.0 us.
        assert pulse.fall_cycle == resets[-1] == 30_697_254
        assert pulse.width_us == 1477.5
        assert audit_pulses(uno.edges, inputs) == []
    finally:
        uno.close()


def test_robot_sim_trace_holds_every_input_and_edge_and_replays(
    firmware_build, simulator_library, build_dir: Path, tmp_path: Path
) -> None:
    """`robot sim --trace`: the bytes the host sent through the pty and the DTR reset, with
    their cycles; replayed on a fresh Uno they give the recorded pin edges exactly."""
    from mobipulator.hardware.link import Link, open_serial_port
    from mobipulator.hardware.virtual_robot import VirtualRobotOptions, start_virtual_robot

    trace = tmp_path / "deep" / "trace.jsonl"
    sim, bridge = start_virtual_robot(
        VirtualRobotOptions(build_dir=build_dir, trace_path=trace), lambda line: None
    )
    try:
        bridge.start()
        link = Link(open_serial_port(bridge.port))
        try:
            link.connect()
            link.ack(p.SetStopPulses(STOPS))
            link.ack(p.SetPulses((1494, 1507, 1557, 1497)))
            # Three 20 ms servo frames on the board's clock before the stop (the host may be
            # quicker or slower than the simulated board: count the board's cycles).
            until = sim.cycle + 3 * F_CPU_HZ // 50
            deadline = time.monotonic() + 30.0
            while sim.cycle < until and time.monotonic() < deadline:
                time.sleep(0.002)
            link.ack(p.Stop())
        finally:
            link.close()
    finally:
        bridge.stop()
        sim.close()
    inputs, edges = load_trace(trace)
    assert [e.kind for e in inputs].count("reset") == 1  # the DTR reset of the opening
    assert len(edges) > 8 and edges == sorted(edges, key=lambda e: e.cycle)
    again = SimulatedUno(firmware_build.elf_path, simulator_library)
    try:
        again.replay(inputs, edges[-1].cycle + 1)
        assert again.edges == edges
    finally:
        again.close()


def test_robot_sim_refuses_a_trace_file_it_cannot_write(capsys) -> None:
    from mobipulator.cli import main

    assert main(["robot", "sim", "--trace", "/proc/mobipulator/trace.jsonl"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--trace" in err[0], err
