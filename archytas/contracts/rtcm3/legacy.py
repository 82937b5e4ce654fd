"""The legacy GPS messages: 1004 (extended L1&L2 RTK observables, RTCM 10403.3 §3.5.2) and 1019
(GPS broadcast ephemeris, §3.5.7), and the DF013 lock-time indicator (Table 3.4-2).

1004 carries the full L1 pseudorange with its millisecond ambiguity, the phaserange as a
difference from it, the lock time and the CNR in a fixed 125-bit-per-satellite layout; the L2
fields are sent as "invalid" (DF017 = 0x2000, DF018 = 0x80000, DF019 = 0, DF020 = 0): the
emulated receivers are single-frequency.  The phaserange is kept within DF012's +-262 m of the
pseudorange by the 1500-cycle roll-over §3.5 prescribes.  A 1004 has no half-cycle indicator,
so the station sends its phase as invalid until the half-cycle ambiguity is resolved
(``emulators.reference_station``)."""

from __future__ import annotations

from archytas.contracts.rtcm3.framing import BitWriter, frame
from archytas.contracts.rtcm3.messages import GpsEphemerisMsg, RtcmObservations
from archytas.frames import C_MPS
from archytas.gnss.ephemeris import L1_WAVELENGTH_M, PI_GPS, Ephemeris

LIGHT_MS_M = C_MPS * 1e-3  # 299 792.458 m, DF014's unit
PR_LSB_M = 0.02  # DF011
PHASE_LSB_M = 0.0005  # DF012
PHASE_ROLLOVER_M = 1500 * L1_WAVELENGTH_M  # RTCM 10403 §3.5 (1500 L1 cycles)
CNR_LSB_DBHZ = 0.25  # DF015


def lock_indicator(lock_time_s: float) -> int:
    """DF013 from the lock time (RTCM 10403 Table 3.4-2)."""
    t = int(max(lock_time_s, 0.0))
    if t < 24:
        return t
    if t < 72:
        return (t + 24) // 2
    if t < 168:
        return (t + 120) // 4
    if t < 360:
        return (t + 408) // 8
    if t < 744:
        return (t + 1176) // 16
    if t < 937:
        return (t + 3096) // 32
    return 127


def lock_time_min_s(indicator: int) -> float:
    """The minimum lock time (s) a DF013 indicator guarantees (inverse of ``lock_indicator``)."""
    i = int(indicator)
    if i < 24:
        return float(i)
    if i < 48:
        return 2.0 * i - 24
    if i < 72:
        return 4.0 * i - 120
    if i < 96:
        return 8.0 * i - 408
    if i < 120:
        return 16.0 * i - 1176
    if i < 127:
        return 32.0 * i - 3096
    return 937.0


def encode_1004(obs: RtcmObservations) -> bytes:
    if len(obs.sats) > 31:
        raise ValueError("1004 carries at most 31 satellites")
    b = BitWriter()
    b.u(1004, 12)
    b.u(obs.station_id, 12)
    b.u(round(obs.tow_s * 1000.0) % 604_800_000, 30)
    b.u(obs.synchronous, 1)
    b.u(len(obs.sats), 5)
    b.u(obs.smoothing, 1)
    b.u(obs.smoothing_interval, 3)
    for s in obs.sats:
        amb = int(s.pr_m // LIGHT_MS_M)
        n_pr = round((s.pr_m - amb * LIGHT_MS_M) / PR_LSB_M)
        if n_pr >= 1 << 24:
            amb, n_pr = amb + 1, round((s.pr_m - (amb + 1) * LIGHT_MS_M) / PR_LSB_M)
        pr_q = amb * LIGHT_MS_M + n_pr * PR_LSB_M
        b.u(s.prn, 6)
        b.u(0, 1)  # DF010 L1 C/A code
        b.u(n_pr, 24)
        if s.phaserange_m is None:
            b.u(0x80000, 20)
        else:
            diff = s.phaserange_m - pr_q
            diff -= round(diff / PHASE_ROLLOVER_M) * PHASE_ROLLOVER_M  # §3.5 roll-over
            b.s(round(diff / PHASE_LSB_M), 20)
        b.u(int(s.lock_indicator), 7)
        b.u(amb, 8)
        b.u(min(int(round(s.cnr_dbhz / CNR_LSB_DBHZ)), 255), 8)
        b.u(0, 2)  # DF016 L2 code: C/A (unused)
        b.u(0x2000, 14)  # DF017 invalid
        b.u(0x80000, 20)  # DF018 invalid
        b.u(0, 7)  # DF019
        b.u(0, 8)  # DF020 not computed
    return frame(b.to_bytes())


def _sc(v: float, lsb: float, semicircle: bool = False) -> int:
    return round((v / PI_GPS if semicircle else v) / lsb)


def encode_1019(eph: Ephemeris | GpsEphemerisMsg) -> bytes:
    m = eph if isinstance(eph, GpsEphemerisMsg) else GpsEphemerisMsg.from_ephemeris(eph)
    b = BitWriter()
    b.u(1019, 12)
    b.u(m.prn, 6)
    b.u(m.week_mod1024, 10)
    b.u(m.ura_index, 4)
    b.u(m.l2_code, 2)
    b.s(_sc(m.idot_radps, 2.0**-43, True), 14)
    b.u(m.iode, 8)
    b.u(_sc(m.toc_s, 16.0), 16)
    b.s(_sc(m.af2_sps2, 2.0**-55), 8)
    b.s(_sc(m.af1_sps, 2.0**-43), 16)
    b.s(_sc(m.af0_s, 2.0**-31), 22)
    b.u(m.iodc, 10)
    b.s(_sc(m.crs_m, 2.0**-5), 16)
    b.s(_sc(m.delta_n_radps, 2.0**-43, True), 16)
    b.s(_sc(m.m0_rad, 2.0**-31, True), 32)
    b.s(_sc(m.cuc_rad, 2.0**-29), 16)
    b.u(_sc(m.e, 2.0**-33), 32)
    b.s(_sc(m.cus_rad, 2.0**-29), 16)
    b.u(_sc(m.sqrt_a_sqrtm, 2.0**-19), 32)
    b.u(_sc(m.toe_s, 16.0), 16)
    b.s(_sc(m.cic_rad, 2.0**-29), 16)
    b.s(_sc(m.omega0_rad, 2.0**-31, True), 32)
    b.s(_sc(m.cis_rad, 2.0**-29), 16)
    b.s(_sc(m.i0_rad, 2.0**-31, True), 32)
    b.s(_sc(m.crc_m, 2.0**-5), 16)
    b.s(_sc(m.omega_rad, 2.0**-31, True), 32)
    b.s(_sc(m.omega_dot_radps, 2.0**-43, True), 24)
    b.s(_sc(m.tgd_s, 2.0**-31), 8)
    b.u(m.health, 6)
    b.u(m.l2p_flag, 1)
    b.u(m.fit_interval_flag, 1)
    return frame(b.to_bytes())
