"""`genu doctor` against the simulated EPOS: every object read and compared, nothing written."""

from __future__ import annotations

from typing import Any

import can
import canopen
import pytest

from controller.device import doctor
from controller.device.drive_configuration import DriveConfiguration
from controller.device.drive_profile import CIA402, EPOS24, DriveProfile
from controller.device.epos_master import EposMaster
from controller.device.sim_node import NmtState, SimulatedEpos


def _count_writes(sim: SimulatedEpos) -> list[tuple[int, int]]:
    writes: list[tuple[int, int]] = []
    sim.node.add_write_callback(lambda index, subindex, od, data: writes.append((index, subindex)))
    return writes


def test_doctor_on_the_generic_cia402_drive(
    channel: str, clock: object, motor: object, capsys: pytest.CaptureFixture[str]
) -> None:
    drive = SimulatedEpos(can.Bus(interface="virtual", channel=channel), motor, profile=CIA402)  # type: ignore[arg-type]
    drive.start()
    try:
        writes = _count_writes(drive)
        code = doctor.main(["--interface", "virtual", "--channel", channel, "--drive", "cia402"])
        out = capsys.readouterr().out
    finally:
        drive.close()
    assert writes == []
    assert code == 0, out
    assert "verdict: ready" in out
    assert "0x60E4:01 knee encoder (additional position actual value)" in out
    assert "0x6075:00 motor rated current" in out and "0x6073:00 max current" in out
    assert "0x605A:00 quick stop option code" in out and "absent" not in out
    assert "quantised" not in out


def test_doctor_reads_everything_writes_nothing_and_gives_a_verdict(
    sim: SimulatedEpos, channel: str, capsys: pytest.CaptureFixture[str]
) -> None:
    writes = _count_writes(sim)
    code = doctor.main(["--interface", "virtual", "--channel", channel, "--rate-hz", "200"])
    out = capsys.readouterr().out
    assert writes == []
    assert sim.nmt_state is NmtState.PRE_OPERATIONAL  # no NMT command either
    assert code == 0, out
    assert "verdict: ready" in out
    assert "0x1018:01 vendor id" in out and "0x2003:01 software version" in out
    assert "0x2300:01 knee encoder" in out
    assert "0x605A:00 quick stop option code" in out and "absent (optional" in out
    # A fresh drive holds its defaults: the boot will write the protections.
    assert "0x607F:00 max profile velocity" in out and "will write" in out
    assert "quantised to 14.65 rpm" in out
    assert "bus load at the chosen rate" in out


def test_after_a_boot_every_value_matches(
    any_sim: SimulatedEpos, any_master: EposMaster, channel: str, profile: DriveProfile
) -> None:
    any_master.boot()  # the EPOS 24/5 and the generic CiA 402 drive
    report = _probe(channel, any_sim, profile)
    states = {check.label: check.state for check in report.checks}
    for address, _, name in DriveConfiguration().parameters(profile):
        label = f"0x{address[0]:04X}:{address[1]:02X} {name}"
        assert states[label] is doctor.CheckState.MATCH, label
    assert report.verdict is doctor.Verdict.READY


def test_the_other_drives_profile_is_not_ready_with_the_reason(
    any_sim: SimulatedEpos, channel: str, profile: DriveProfile
) -> None:
    # GENU_DRIVE naming the wrong drive: the doctor says so before anything is written.
    wrong = CIA402 if profile is EPOS24 else EPOS24
    report = _probe(channel, any_sim, wrong)
    assert report.verdict is doctor.Verdict.NOT_READY
    knee = f"0x{wrong.knee_encoder[0]:04X}:{wrong.knee_encoder[1]:02X}"
    assert any(line.startswith(knee) and "missing" in line for line in report.mismatches), report.mismatches


def test_mismatches_are_named(sim: SimulatedEpos, channel: str) -> None:
    sim.node.data_store.setdefault(0x2210, {})[1] = (500).to_bytes(2, "little")  # a 500-line encoder
    del sim.node.object_dictionary[0x2300]  # no digital position input: no knee encoder
    report = _probe(channel, sim)
    assert report.verdict is doctor.Verdict.NOT_READY
    text = "\n".join(report.mismatches)
    assert "0x2210:01 motor encoder pulses: 500 x 4 = 2000 qc/rev, the orthosis has 4096" in text
    assert "0x2300:01 knee encoder (digital position input): missing (SDO abort 0x06020000)" in text


def test_bus_load_is_the_frames_genu_sends_and_receives() -> None:
    assert doctor.frame_bits(8) == 135 and doctor.frame_bits(0) == 55  # Davis et al. 2007
    load = doctor.bus_load(DriveConfiguration(loop_period_s=0.001), 1_000_000)
    per_tick = doctor.frame_bits(6) + doctor.frame_bits(0) + 2 * doctor.frame_bits(8)
    assert load.bits_per_second == pytest.approx(per_tick * 1000 + doctor.frame_bits(1) * 150)
    assert 0.4 < load.fraction < 0.5  # 1 kHz on 1 Mbit/s: within the limit, not by much


def _probe(channel: str, sim: SimulatedEpos, profile: DriveProfile = EPOS24) -> Any:
    network: Any = canopen.Network()
    node: Any = canopen.RemoteNode(sim.node_id, str(profile.eds_path()))
    node.sdo.RESPONSE_TIMEOUT = 0.5
    network.add_node(node)
    network.connect(interface="virtual", channel=channel)
    try:
        return doctor.probe(node.sdo, node.object_dictionary, DriveConfiguration(), 1_000_000, profile)
    finally:
        network.disconnect()
