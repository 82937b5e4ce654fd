"""Record the GNSS wires of a run folder again from its own truth (``truth.bin``), in process:
the rover receiver and the reference station (``RoverEmulator`` / ``StationEmulator``, the
nodes' own objects) fed the recorded truth samples, their frames written as ``rover.ubx`` /
``base.rtcm3``.  The same flight with another emulator setting (profile overrides, the station's
message set) without flying it again; the RTKLIB check and the model experiments use it."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

from archytas.faults import rng_for
from archytas.gnss.receiver import Receiver
from archytas.scenario import load_scenario
from archytas.wirelog import read_truth_bin


class _ListPublisher:
    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def put(self, data: bytes) -> None:
        self.frames.append(bytes(data))


def rerecord(run: Path, out: Path, observations: str | None = None, **profile_overrides) -> Path:
    """``out``/rover.ubx, base.rtcm3, truth.csv and scenario.toml for the flight of ``run``."""
    from emulators.gps_receiver.node import RoverEmulator
    from emulators.reference_station.node import StationEmulator

    run, out = Path(run), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sc = load_scenario(str(run / "scenario.toml"))
    if observations is not None:
        sc = replace(sc, reference_station=replace(sc.reference_station,
                                                   observations=observations))
    rover_pub, base_pub = _ListPublisher(), _ListPublisher()
    rover = RoverEmulator(sc, rover_pub)
    station = StationEmulator(sc, base_pub)
    if profile_overrides:
        for emu, role, node in ((rover, "rover", "gps_receiver"),
                                (station, "reference", "reference_station")):
            emu.rx = Receiver.from_scenario(role, sc, **profile_overrides)
            emu.rx.attach_faults(emu.board, rng_for(sc, node, "gnss_faults"))
            emu.enc.rx = emu.rx
    for ts in read_truth_bin(run / "truth.bin"):
        rover.on_truth(ts)
        station.on_truth(ts)
    rover.finish()
    station.finish()
    (out / "rover.ubx").write_bytes(b"".join(rover_pub.frames))
    (out / "base.rtcm3").write_bytes(b"".join(base_pub.frames))
    for name in ("truth.csv", "scenario.toml"):
        if (run / name).resolve() != (out / name).resolve():
            shutil.copyfile(run / name, out / name)
    return out
