"""GPS Multiple Signal Messages MSM4 (1074) and MSM7 (1077), RTCM 10403.3 §3.5.12, for the L1
C/A signal (signal ID 2, "1C", Table 3.5-91).

Layout (bits): header DF002 12, DF003 12, DF004 30 (GPS epoch time, ms), DF393 1 (multiple
message), DF409 3 (IODS), DF001 7 (reserved), DF411 2 (clock steering), DF412 2 (external clock),
DF417 1 (divergence-free smoothing), DF418 3 (smoothing interval), DF394 64 (satellite mask, bit
1 = PRN 1), DF395 32 (signal mask, bit 1 = signal ID 1), DF396 Nsat x Nsig (cell mask); then
per satellite, field by field (all satellites' DF397 first, ...):

- MSM4 satellite: DF397 8 (rough range, whole ms; 255 invalid), DF398 10 (rough range mod 1
  ms, 2^-10 ms);
- MSM4 signal: DF400 15 (fine pseudorange, 2^-24 ms), DF401 22 (fine phaserange, 2^-29 ms),
  DF402 4 (lock time), DF420 1 (half-cycle ambiguity), DF403 6 (CNR, 1 dB-Hz);
- MSM7 satellite: DF397 8, extended info 4, DF398 10, DF399 14 (rough phaserange rate, 1 m/s;
  -8192 invalid);
- MSM7 signal: DF405 20 (2^-29 ms), DF406 24 (2^-31 ms), DF407 10 (lock time, extended),
  DF420 1, DF408 10 (CNR, 2^-4 dB-Hz), DF404 15 (fine phaserange rate, 0.0001 m/s).

pseudorange = c 1 ms (DF397 + DF398 + fine pseudorange); phaserange (m) = c 1 ms (DF397 + DF398
+ fine phaserange), i.e. the carrier phase in cycles times the L1 wavelength; phaserange rate =
DF399 + DF404 (m/s, = -wavelength x Doppler).  Invalid fine values are the most negative ones
(DF400 -2^14, DF401 -2^21, DF405 -2^19, DF406 -2^23, DF404 -2^14).  A phaserange farther from
the rough range than the fine field holds (+-2^-8 ms, 1171 m) is sent as invalid -- the station
keeps its phase within metres of its code, as receivers initialise it.

Lock time indicators: DF402 (Table 3.5-74) i = 0 below 32 ms, else 2^(i+4) <= t < 2^(i+5) ms,
15 from 524 288 ms; DF407 (Table 3.5-75): i = t below 64 ms, then bands of 32 values whose step
doubles (2 ms from 64 ms, 4 ms from 128 ms, ..., 2^20 ms from 2^25 ms), 704 from 2^26 ms.
"""

from __future__ import annotations

import math

from archytas.contracts.rtcm3.framing import BitWriter, frame
from archytas.contracts.rtcm3.legacy import LIGHT_MS_M
from archytas.contracts.rtcm3.messages import RtcmObservations

MSM_GPS_TYPES = (1074, 1077)
GPS_L1CA_SIGNAL_ID = 2  # RTCM 10403.3 Table 3.5-91: "1C"
MSM_MAX_CELLS = 64

# (satellite bits, signal bits) per satellite / cell
MSM_BITS = {1074: (18, 48), 1077: (36, 80)}
MSM_HEADER_BITS = 169  # before the cell mask

_FINE = {  # type -> (pseudorange lsb ms, bits), (phaserange lsb ms, bits)
    1074: ((2.0**-24, 15), (2.0**-29, 22)),
    1077: ((2.0**-29, 20), (2.0**-31, 24)),
}
RATE_FINE_LSB_MPS = 1e-4  # DF404


def msm4_lock_indicator(lock_ms: float) -> int:
    """DF402 from the lock time in ms (Table 3.5-74)."""
    t = int(max(lock_ms, 0.0))
    if t < 32:
        return 0
    return min(15, t.bit_length() - 5)


def msm4_lock_time_min_ms(indicator: int) -> int:
    """The minimum lock time (ms) a DF402 indicator guarantees."""
    i = int(indicator)
    return 0 if i <= 0 else 1 << (min(i, 15) + 4)


def msm7_lock_indicator(lock_ms: float) -> int:
    """DF407 from the lock time in ms (Table 3.5-75)."""
    t = int(max(lock_ms, 0.0))
    if t < 64:
        return t
    k = t.bit_length() - 6  # t in [2^(k+5), 2^(k+6)), step 2^k
    if k > 20:
        return 704
    return 64 + 32 * (k - 1) + ((t - (1 << (k + 5))) >> k)


def msm7_lock_time_min_ms(indicator: int) -> int:
    """The minimum lock time (ms) a DF407 indicator guarantees."""
    i = int(indicator)
    if i < 64:
        return max(i, 0)
    if i >= 704:
        return 1 << 26
    k = (i - 64) // 32 + 1
    return (1 << (k + 5)) + (i - 64 - 32 * (k - 1)) * (1 << k)


def msm_payload_bits(msg_type: int, n_sat: int, n_sig: int, n_cell: int) -> int:
    sat_bits, cell_bits = MSM_BITS[msg_type]
    return MSM_HEADER_BITS + n_sat * n_sig + n_sat * sat_bits + n_cell * cell_bits


def encode_msm(obs: RtcmObservations, msg_type: int) -> bytes:
    """1074 or 1077 of the observations (GPS L1 C/A only; one message per epoch, DF393 = 0).
    Satellites go in PRN order; a duplicate PRN, a PRN outside 1-32 or a pseudorange outside
    DF397's 0-254 ms is refused (ValueError)."""
    if msg_type not in MSM_GPS_TYPES:
        raise ValueError(f"MSM type {msg_type}; allowed: {', '.join(map(str, MSM_GPS_TYPES))}")
    sats = sorted(obs.sats, key=lambda s: s.prn)
    prns = [s.prn for s in sats]
    if len(set(prns)) != len(prns):
        raise ValueError(f"duplicate PRN in {prns}")
    if any(not 1 <= p <= 32 for p in prns):
        raise ValueError(f"GPS PRN outside 1-32 in {prns}")
    if len(sats) > MSM_MAX_CELLS:
        raise ValueError(f"{len(sats)} satellites > {MSM_MAX_CELLS} MSM cells")
    ext = msg_type == 1077
    (pr_lsb, pr_bits), (cp_lsb, cp_bits) = _FINE[msg_type]
    b = BitWriter()
    b.u(msg_type, 12)
    b.u(obs.station_id, 12)
    b.u(round(obs.tow_s * 1000.0) % 604_800_000, 30)
    b.u(obs.synchronous, 1)  # DF393
    b.u(0, 3)  # DF409 IODS
    b.u(0, 7)  # DF001 reserved
    b.u(0, 2)  # DF411: clock steering not applied (the receiver jumps its clock by 1 ms)
    b.u(0, 2)  # DF412: internal clock
    b.u(obs.smoothing, 1)  # DF417
    b.u(obs.smoothing_interval, 3)  # DF418
    sat_mask = 0
    for p in prns:
        sat_mask |= 1 << (64 - p)
    b.u(sat_mask, 64)
    b.u(1 << (32 - GPS_L1CA_SIGNAL_ID), 32)
    b.u((1 << len(sats)) - 1, len(sats))  # one signal per satellite: every cell present
    rough = []
    for s in sats:
        r = round(s.pr_m / LIGHT_MS_M * 1024.0)
        if not 0 <= r < 255 * 1024:
            raise ValueError(f"PRN {s.prn}: pseudorange {s.pr_m} m outside DF397's 0-254 ms")
        rough.append(r)
    rate_rough = [None if s.phaserange_rate_mps is None or not math.isfinite(s.phaserange_rate_mps)
                  else round(s.phaserange_rate_mps) for s in sats]
    for r in rough:
        b.u(r >> 10, 8)  # DF397
    if ext:
        for _ in sats:
            b.u(0, 4)  # extended satellite information (GPS: reserved)
    for r in rough:
        b.u(r & 0x3FF, 10)  # DF398
    if ext:
        for rr in rate_rough:
            b.s(-8192 if rr is None or not -8192 < rr < 8192 else rr, 14)  # DF399
    fine_pr, fine_cp = [], []
    for s, r in zip(sats, rough, strict=True):
        r_ms = r / 1024.0
        n_pr = round((s.pr_m / LIGHT_MS_M - r_ms) / pr_lsb)
        lim_pr = 1 << (pr_bits - 1)
        fine_pr.append(n_pr if -lim_pr < n_pr < lim_pr else -lim_pr)
        lim_cp = 1 << (cp_bits - 1)
        if s.phaserange_m is None or not math.isfinite(s.phaserange_m):
            fine_cp.append(-lim_cp)
        else:
            n_cp = round((s.phaserange_m / LIGHT_MS_M - r_ms) / cp_lsb)
            fine_cp.append(n_cp if -lim_cp < n_cp < lim_cp else -lim_cp)
    for v in fine_pr:
        b.s(v, pr_bits)
    for v in fine_cp:
        b.s(v, cp_bits)
    for s in sats:
        lock_ms = _lock_ms(s)
        if ext:
            b.u(msm7_lock_indicator(lock_ms), 10)  # DF407
        else:
            b.u(msm4_lock_indicator(lock_ms), 4)  # DF402
    for s in sats:
        b.u(bool(s.half_cycle), 1)  # DF420
    for s in sats:
        if ext:
            b.u(max(0, min(1023, round(s.cnr_dbhz * 16.0))), 10)  # DF408
        else:
            b.u(max(0, min(63, round(s.cnr_dbhz))), 6)  # DF403
    if ext:
        for s, rr in zip(sats, rate_rough, strict=True):
            if rr is None or not -8192 < rr < 8192:
                b.s(-16384, 15)
                continue
            n = round((float(s.phaserange_rate_mps or 0.0) - rr) / RATE_FINE_LSB_MPS)
            b.s(max(-16383, min(16383, n)), 15)  # DF404
    return frame(b.to_bytes())


def _lock_ms(s) -> float:
    if math.isfinite(s.lock_time_s):
        return s.lock_time_s * 1000.0
    raise ValueError(f"PRN {s.prn}: an MSM needs lock_time_s (got {s.lock_time_s})")


def encode_1074(obs: RtcmObservations) -> bytes:
    return encode_msm(obs, 1074)


def encode_1077(obs: RtcmObservations) -> bytes:
    return encode_msm(obs, 1077)
