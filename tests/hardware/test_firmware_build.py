"""The firmware build (Makefile, Python API, CLI), the avrdude command, and the pty bridge."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from mobipulator.cli import main
from mobipulator.errors import HardwareError, InvalidValueError
from mobipulator.hardware import firmware
from mobipulator.hardware import protocol as p
from mobipulator.hardware.simavr import PtyBridge, SimulatedUno


def hex_data_bytes(path: Path) -> int:
    """Bytes of data in an Intel HEX file, checking every record's checksum on the way."""
    total = 0
    for line in path.read_text().splitlines():
        assert line.startswith(":")
        record = bytes.fromhex(line[1:])
        assert sum(record) % 256 == 0, f"bad checksum in {line}"
        assert record[0] == len(record) - 5
        if record[3] == 0x00:
            total += record[0]
    assert line == ":00000001FF"
    return total


def test_build_sizes_and_free_ram(firmware_build: firmware.BuildResult) -> None:
    assert firmware_build.elf_path.read_bytes()[:4] == b"\x7fELF"
    # The size the Makefile reports (text + data) is what the HEX file holds.
    assert hex_data_bytes(firmware_build.hex_path) == firmware_build.flash_bytes
    assert 2000 < firmware_build.flash_bytes < firmware.FLASH_BYTES
    assert firmware_build.ram_free_bytes >= 1024
    assert firmware_build.ram_bytes + firmware_build.ram_free_bytes == 2048


def test_cli_build_prints_hex_and_memory(
    firmware_build: firmware.BuildResult, capsys: pytest.CaptureFixture[str]
) -> None:
    out_dir = firmware_build.hex_path.parent
    assert main(["firmware", "build", "--output-dir", str(out_dir)]) == 0
    out = capsys.readouterr().out
    assert f"hex: {firmware_build.hex_path}" in out
    assert f"flash: {firmware_build.flash_bytes} of 32256 bytes" in out
    assert f"ram: {firmware_build.ram_bytes} of 2048 bytes static" in out


def test_flash_dry_run_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    hex_file = tmp_path / "fw.hex"
    hex_file.write_text(":00000001FF\n")
    cmd = firmware.flash("/dev/ttyACM0", hex_file, dry_run=True)
    assert cmd == [
        "avrdude", "-p", "atmega328p", "-c", "arduino", "-P", "/dev/ttyACM0",
        "-b", "115200", "-U", f"flash:w:{hex_file}:i",
    ]  # fmt: skip
    argv = ["firmware", "flash", "--port", "/dev/ttyUSB1", "--hex", str(hex_file), "--dry-run"]
    assert main(argv) == 0
    assert capsys.readouterr().out.strip() == (
        f"avrdude -p atmega328p -c arduino -P /dev/ttyUSB1 -b 115200 -U flash:w:{hex_file}:i"
    )


def test_flash_rejects_bad_port_and_missing_hex(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(InvalidValueError, match="port"):
        firmware.flash(" ", tmp_path / "x.hex", dry_run=True)
    with pytest.raises(InvalidValueError, match="hex_path"):
        firmware.flash("/dev/ttyACM0", tmp_path / "missing.hex", dry_run=True)
    argv = ["firmware", "flash", "--port", "/dev/x", "--hex", str(tmp_path / "no.hex"), "--dry-run"]
    assert main(argv) == 2
    assert "hex_path" in capsys.readouterr().err


def test_missing_toolchain_names_the_packages(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(HardwareError, match="gcc-avr"):
        firmware.build(tmp_path / "out")


def test_firmware_sources_found_from_environment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    repo_dir = firmware.firmware_source_dir()
    monkeypatch.setenv("MOBIPULATOR_FIRMWARE_DIR", str(tmp_path))
    assert firmware.firmware_source_dir() == repo_dir  # not a firmware folder: skipped
    (tmp_path / "src").mkdir()
    (tmp_path / "Makefile").write_text("")
    (tmp_path / "src" / "protocol_constants.h").write_text("")
    assert firmware.firmware_source_dir() == tmp_path


def test_pty_bridge_serves_pyserial_and_survives_a_pulled_link(
    firmware_build: firmware.BuildResult, simulator_library: Path
) -> None:
    serial = pytest.importorskip("serial")
    uno = SimulatedUno(firmware_build.elf_path, simulator_library)
    with PtyBridge(uno) as bridge:
        port = serial.Serial(bridge.port, 115200, timeout=0.02)
        decoder = p.MessageDecoder()

        def wait_for(pred, timeout_s: float = 3.0) -> p.Received:  # type: ignore[no-untyped-def]
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                for r in decoder.feed_bytes(port.read(256))[0]:
                    if pred(r):
                        return r
            raise AssertionError("no reply through the pty")

        ready = wait_for(lambda r: isinstance(r.message, p.Ready))
        assert ready.message.protocol_version == p.PROTOCOL_VERSION
        assert ready.message.reset_cause == 0x02  # external: the open reset it, as DTR does
        assert uno.resets == 1
        port.write(p.encode_set_stop_pulses(2, (1500, 1500, 1500, 1500)))
        assert wait_for(lambda r: r.tag == 2).message == p.Ack(0x0A, 0, 16)
        port.write(p.encode_set_pulses(3, (1800, 1200, 1800, 1200)))
        assert wait_for(lambda r: r.tag == 3).message == p.Ack(0x02, 0, 16)
        time.sleep(0.1)
        assert any(abs(q.width_us - 1800) <= 2 for q in uno.pulses(0))
        bridge.cut_link()
        cut_at = uno.cycle
        time.sleep(0.5)
        assert bridge.error is None
        port.close()
    widths = [q.width_us for q in uno.pulses(0, cut_at)]
    assert widths and abs(widths[-1] - 1500) <= 2  # the watchdog stopped it
    uno.close()
