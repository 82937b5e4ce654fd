"""The decoded RTCM 3 messages: frozen dataclasses in SI units, shared by the encoders (what the
station sends) and the decoder (what the nav computer gets)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from archytas.gnss.ephemeris import Ephemeris


@dataclass(frozen=True)
class StationPosition:
    """1005 / 1006: antenna reference point of the reference station, WGS-84 ECEF metres.
    ``antenna_height_m`` (1006, DF028): the height of the ARP above the survey marker (the
    measurements refer to the ARP either way); None for a 1005."""

    station_id: int
    arp_ecef_m: tuple[float, float, float]
    itrf_year: int = 0
    gps: bool = True
    glonass: bool = False
    galileo: bool = False
    reference_station: bool = False  # DF141: 0 = real, physical reference station
    single_oscillator: bool = True
    quarter_cycle: int = 0
    antenna_height_m: float | None = None


@dataclass(frozen=True)
class StationDescriptor:
    """1033: receiver and antenna descriptors (IGS antenna names, RINEX header fields).  The nav
    computer records it and does nothing else with it."""

    station_id: int
    antenna: str
    antenna_setup_id: int = 0
    antenna_serial: str = ""
    receiver: str = ""
    firmware: str = ""
    receiver_serial: str = ""


class RtcmSatObs(NamedTuple):
    """One GPS L1 C/A satellite of an observation message (1004, 1074, 1077).

    ``pr_m`` full pseudorange; ``phaserange_m`` carrier phase x L1 wavelength (None: invalid);
    ``lock_indicator`` the message's own lock-time field (DF013 for 1004, DF402 for 1074, DF407
    for 1077); ``cnr_dbhz`` (0 = not computed); ``half_cycle``: DF420, a half-cycle ambiguity is
    not yet resolved (MSM only: a 1004 carries resolved phase or none); ``lock_time_s``: the
    lock time -- what the encoder turns into the indicator, and on decoding the minimum the
    indicator guarantees; ``phaserange_rate_mps`` (MSM7 DF399 + DF404; None when not carried)."""

    prn: int
    pr_m: float
    phaserange_m: float | None
    lock_indicator: int
    cnr_dbhz: float
    half_cycle: bool = False
    lock_time_s: float = math.nan
    phaserange_rate_mps: float | None = None


@dataclass(frozen=True)
class RtcmObservations:
    """The GPS L1 observations of one epoch at GPS time of week ``tow_s`` (1004, or the MSM4 /
    MSM7 1074 / 1077: ``msg_type`` says which)."""

    station_id: int
    tow_s: float
    sats: tuple[RtcmSatObs, ...]
    synchronous: bool = False  # DF005 / DF393: more observation messages follow for this epoch
    smoothing: bool = False  # DF007 / DF417
    smoothing_interval: int = 0  # DF008 / DF418
    msg_type: int = 1004


@dataclass(frozen=True)
class GpsEphemerisMsg:
    """1019, values in SI units and radians (the message's semicircles times IS-GPS-200's pi).
    ``week_mod1024`` is DF076; ``to_ephemeris(ref_week)`` resolves the full week."""

    prn: int
    week_mod1024: int
    ura_index: int
    l2_code: int
    idot_radps: float
    iode: int
    toc_s: float
    af2_sps2: float
    af1_sps: float
    af0_s: float
    iodc: int
    crs_m: float
    delta_n_radps: float
    m0_rad: float
    cuc_rad: float
    e: float
    cus_rad: float
    sqrt_a_sqrtm: float
    toe_s: float
    cic_rad: float
    omega0_rad: float
    cis_rad: float
    i0_rad: float
    crc_m: float
    omega_rad: float
    omega_dot_radps: float
    tgd_s: float
    health: int
    l2p_flag: int
    fit_interval_flag: int

    def to_ephemeris(self, ref_week: int) -> Ephemeris:
        """The ephemeris dataclass, with the full week nearest ``ref_week`` (e.g. RAWX's week)."""
        week = self.week_mod1024 + 1024 * round((ref_week - self.week_mod1024) / 1024)
        kw = {k: getattr(self, k) for k in EPH_SHARED}
        return Ephemeris(week=int(week), **kw)

    @classmethod
    def from_ephemeris(cls, eph: Ephemeris) -> GpsEphemerisMsg:
        """The message as it will decode (fields quantized to the 1019 scale factors)."""
        q = eph.quantized()
        kw = {k: getattr(q, k) for k in EPH_SHARED}
        return cls(week_mod1024=eph.week % 1024, **kw)


EPH_SHARED = (
    "prn", "ura_index", "l2_code", "idot_radps", "iode", "toc_s", "af2_sps2", "af1_sps",
    "af0_s", "iodc", "crs_m", "delta_n_radps", "m0_rad", "cuc_rad", "e", "cus_rad",
    "sqrt_a_sqrtm", "toe_s", "cic_rad", "omega0_rad", "cis_rad", "i0_rad", "crc_m", "omega_rad",
    "omega_dot_radps", "tgd_s", "health", "l2p_flag", "fit_interval_flag",
)

RtcmMessage = StationPosition | StationDescriptor | RtcmObservations | GpsEphemerisMsg
