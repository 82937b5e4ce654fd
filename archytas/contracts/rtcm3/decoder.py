"""The RTCM 3 decoder the nav computer and the tests use: framing, CRC-24Q and per-type length
checks here, field parsing by pyrtcm (``RTCMReader.parse``), mapped to ``messages``.
``RtcmDecoder.feed`` never raises: every rejected frame is counted by reason in ``.rejected``."""

from __future__ import annotations

from collections import Counter

from archytas.contracts.rtcm3.framing import PREAMBLE, crc24q
from archytas.contracts.rtcm3.legacy import LIGHT_MS_M, PHASE_LSB_M, lock_time_min_s
from archytas.contracts.rtcm3.messages import (
    GpsEphemerisMsg,
    RtcmMessage,
    RtcmObservations,
    RtcmSatObs,
    StationDescriptor,
    StationPosition,
)
from archytas.contracts.rtcm3.msm import (
    GPS_L1CA_SIGNAL_ID,
    MSM_GPS_TYPES,
    MSM_MAX_CELLS,
    msm4_lock_time_min_ms,
    msm7_lock_time_min_ms,
    msm_payload_bits,
)
from archytas.gnss.ephemeris import PI_GPS

_PAYLOAD_BYTES = {1005: 19, 1006: 21, 1019: 61}  # fixed-length messages (152, 168, 488 bits)


def _msm_len_ok(msg_type: int, payload: bytes) -> bool:
    if len(payload) * 8 < 169:
        return False
    v = int.from_bytes(payload, "big")
    nbits = len(payload) * 8
    sat_mask = (v >> (nbits - 137)) & ((1 << 64) - 1)
    sig_mask = (v >> (nbits - 169)) & ((1 << 32) - 1)
    n_sat, n_sig = sat_mask.bit_count(), sig_mask.bit_count()
    if n_sat * n_sig > MSM_MAX_CELLS or n_sat == 0 or n_sig == 0:
        return False
    if nbits < 169 + n_sat * n_sig:
        return False
    cells = (v >> (nbits - 169 - n_sat * n_sig)) & ((1 << (n_sat * n_sig)) - 1)
    bits = msm_payload_bits(msg_type, n_sat, n_sig, cells.bit_count())
    return len(payload) == (bits + 7) // 8


def _1033_len_ok(payload: bytes) -> bool:
    pos = 3  # after DF002, DF003: byte aligned from here (counts and characters are 8 bits)
    try:
        pos += 1 + payload[pos]  # DF029 + DF030
        pos += 1  # DF031
        for _ in range(4):  # DF032/033, DF227/228, DF229/230, DF231/232
            pos += 1 + payload[pos]
    except IndexError:
        return False
    return len(payload) == pos


def _payload_len_ok(msg_type: int, payload: bytes) -> bool:
    if msg_type in _PAYLOAD_BYTES:
        return len(payload) == _PAYLOAD_BYTES[msg_type]
    if msg_type == 1004:
        if len(payload) < 8:
            return False
        nsat = (int.from_bytes(payload[:8], "big") >> 4) & 0x1F  # header bits 55..59
        return len(payload) == (64 + 125 * nsat + 7) // 8
    if msg_type in MSM_GPS_TYPES:
        return _msm_len_ok(msg_type, payload)
    if msg_type == 1033:
        return _1033_len_ok(payload)
    return True


class RtcmDecoder:
    """``feed(frame)`` -> decoded message or None.  Never raises.  ``accepted`` counts good
    frames; ``rejected`` counts bad ones by reason: garbage (no preamble), truncated,
    bad_length, bad_checksum, unknown (valid frame of a type we do not decode), bad_field (a
    field value the message cannot carry, e.g. an MSM satellite mask bit for a satellite ID
    with no GPS PRN), parse_error."""

    TYPES = (1004, 1005, 1006, 1019, 1033, *MSM_GPS_TYPES)

    def __init__(self) -> None:
        self.accepted = 0
        self.rejected: Counter[str] = Counter()
        self.by_type: Counter[int] = Counter()

    def _reject(self, reason: str) -> None:
        self.rejected[reason] += 1

    def feed(self, data: bytes) -> RtcmMessage | None:
        try:
            return self._feed(bytes(data))
        except Exception:  # noqa: BLE001 -- the decoder's contract: never raise
            self._reject("parse_error")
            return None

    def _feed(self, data: bytes) -> RtcmMessage | None:
        if len(data) == 0:
            self._reject("truncated")
            return None
        if data[0] != PREAMBLE:
            self._reject("garbage")
            return None
        if len(data) < 6:
            self._reject("truncated")
            return None
        if data[1] & 0xFC:
            self._reject("bad_length")  # reserved bits must be zero
            return None
        length = ((data[1] & 0x03) << 8) | data[2]
        if len(data) < length + 6:
            self._reject("truncated")
            return None
        if len(data) > length + 6:
            self._reject("bad_length")
            return None
        if crc24q(data[:-3]) != int.from_bytes(data[-3:], "big"):
            self._reject("bad_checksum")
            return None
        payload = data[3:-3]
        if len(payload) < 2:
            self._reject("bad_length")
            return None
        msg_type = int.from_bytes(payload[:2], "big") >> 4
        if msg_type not in self.TYPES:
            self._reject("unknown")
            return None
        if not _payload_len_ok(msg_type, payload):
            self._reject("bad_length")
            return None
        from pyrtcm import RTCMReader  # imported lazily: pyrtcm's import is not free

        m = RTCMReader.parse(data)
        try:
            out = _from_pyrtcm(msg_type, m)
        except BadField:
            self._reject("bad_field")
            return None
        self.accepted += 1
        self.by_type[msg_type] += 1
        return out

    def feed_stream(self, data: bytes) -> list[RtcmMessage]:
        """Split a byte stream (e.g. a ``base.rtcm3`` file) into frames, resynchronising on the
        preamble; bytes between frames are counted once per run as ``garbage``."""
        out: list[RtcmMessage] = []
        i, n = 0, len(data)
        in_garbage = False
        while i < n:
            if data[i] != PREAMBLE or i + 3 > n or data[i + 1] & 0xFC:
                if not in_garbage:
                    self._reject("garbage")
                    in_garbage = True
                i += 1
                continue
            length = ((data[i + 1] & 0x03) << 8) | data[i + 2]
            end = i + length + 6
            if end > n:
                if data.find(bytes([PREAMBLE]), i + 1) < 0:
                    self._reject("truncated")  # a frame cut off at the end of the stream
                    break
                if not in_garbage:
                    self._reject("garbage")
                    in_garbage = True
                i += 1
                continue
            cand = data[i:end]
            if crc24q(cand[:-3]) != int.from_bytes(cand[-3:], "big"):
                if not in_garbage:
                    self._reject("garbage")
                    in_garbage = True
                i += 1
                continue
            in_garbage = False
            msg = self.feed(cand)
            if msg is not None:
                out.append(msg)
            i = end
        return out


class BadField(ValueError):
    """A well-framed message with a field value its definition does not allow."""


def _prn(v) -> int:
    """pyrtcm's PRN / CELLPRN ("007"); "N/A" for an MSM satellite mask bit that names no GPS
    satellite (found by fuzzing: int("N/A") escaped as a ValueError)."""
    s = str(v)
    if not s.isdigit():
        raise BadField(f"MSM satellite ID without a GPS PRN ({s!r})")
    return int(s)


def _from_pyrtcm(msg_type: int, m) -> RtcmMessage:
    g = lambda name: getattr(m, name)  # noqa: E731
    if msg_type in (1005, 1006):
        return StationPosition(
            station_id=g("DF003"), arp_ecef_m=(g("DF025"), g("DF026"), g("DF027")),
            itrf_year=g("DF021"), gps=bool(g("DF022")), glonass=bool(g("DF023")),
            galileo=bool(g("DF024")), reference_station=bool(g("DF141")),
            single_oscillator=bool(g("DF142")), quarter_cycle=g("DF364"),
            antenna_height_m=float(g("DF028")) if msg_type == 1006 else None,
        )
    if msg_type == 1004:
        sats = []
        for k in range(1, g("DF006") + 1):
            s = lambda name: getattr(m, f"{name}_{k:02d}")  # noqa: E731, B023 -- used in this pass
            # pyrtcm applies DF011's 0.02 m and DF012's 0.0005 m scale factors
            pr = s("DF014") * LIGHT_MS_M + s("DF011")
            raw12 = round(s("DF012") / PHASE_LSB_M)
            phase = None if raw12 == -(1 << 19) else pr + s("DF012")
            sats.append(RtcmSatObs(s("DF009"), pr, phase, s("DF013"), s("DF015"),
                                   lock_time_s=lock_time_min_s(s("DF013"))))
        return RtcmObservations(
            station_id=g("DF003"), tow_s=g("DF004") / 1000.0, sats=tuple(sats),
            synchronous=bool(g("DF005")), smoothing=bool(g("DF007")),
            smoothing_interval=g("DF008"),
        )
    if msg_type in MSM_GPS_TYPES:
        return _msm_from_pyrtcm(msg_type, m)
    if msg_type == 1033:
        def text(count: str, field: str) -> str:
            return "".join(str(getattr(m, f"{field}_{i:02d}")) for i in range(1, g(count) + 1))

        return StationDescriptor(
            station_id=g("DF003"), antenna=text("DF029", "DF030"), antenna_setup_id=g("DF031"),
            antenna_serial=text("DF032", "DF033"), receiver=text("DF227", "DF228"),
            firmware=text("DF229", "DF230"), receiver_serial=text("DF231", "DF232"))
    # 1019: pyrtcm applies the scale factors (angles stay in semicircles)
    sc = PI_GPS
    return GpsEphemerisMsg(
        prn=g("DF009"), week_mod1024=g("DF076"), ura_index=g("DF077"), l2_code=g("DF078"),
        idot_radps=g("DF079") * sc, iode=g("DF071"), toc_s=float(g("DF081")),
        af2_sps2=g("DF082"), af1_sps=g("DF083"), af0_s=g("DF084"), iodc=g("DF085"),
        crs_m=g("DF086"), delta_n_radps=g("DF087") * sc, m0_rad=g("DF088") * sc,
        cuc_rad=g("DF089"), e=g("DF090"), cus_rad=g("DF091"), sqrt_a_sqrtm=g("DF092"),
        toe_s=float(g("DF093")), cic_rad=g("DF094"), omega0_rad=g("DF095") * sc,
        cis_rad=g("DF096"), i0_rad=g("DF097") * sc, crc_m=g("DF098"), omega_rad=g("DF099") * sc,
        omega_dot_radps=g("DF100") * sc, tgd_s=g("DF101"), health=g("DF102"),
        l2p_flag=g("DF103"), fit_interval_flag=g("DF137"),
    )


def _msm_from_pyrtcm(msg_type: int, m) -> RtcmObservations:
    """MSM4 / MSM7 -> the same ``RtcmObservations`` a 1004 gives: the L1 C/A cells only (other
    signals of a GPS MSM are skipped), invalid fields as None (phase) or dropped (code)."""
    ext = msg_type == 1077
    rough: dict[int, tuple[float | None, float | None]] = {}
    for i in range(1, m.NSat + 1):
        a = lambda name: getattr(m, f"{name}_{i:02d}")  # noqa: E731, B023 -- used in this pass
        ms = a("DF397")
        r_ms = None if ms == 255 else ms + a("DF398")  # pyrtcm scales DF398 to ms
        rate = None
        if ext and a("DF399") != -8192:
            rate = float(a("DF399"))
        rough[_prn(a("PRN"))] = (r_ms, rate)
    pr_f, cp_f, lock_f, cnr_f = (("DF405", "DF406", "DF407", "DF408") if ext
                                 else ("DF400", "DF401", "DF402", "DF403"))
    pr_inv, cp_inv = ((-(2.0**19) * 2.0**-29, -(2.0**23) * 2.0**-31) if ext
                      else (-(2.0**14) * 2.0**-24, -(2.0**21) * 2.0**-29))
    sats = []
    for i in range(1, m.NCell + 1):
        c = lambda name: getattr(m, f"{name}_{i:02d}")  # noqa: E731, B023 -- used in this pass
        if _signal_id(c("CELLSIG")) != GPS_L1CA_SIGNAL_ID:
            continue
        prn = _prn(c("CELLPRN"))
        r_ms, rate = rough[prn]
        fpr, fcp = c(pr_f), c(cp_f)
        if r_ms is None or fpr == pr_inv:
            continue  # no pseudorange: nothing a 1004 could carry either
        pr = (r_ms + fpr) * LIGHT_MS_M
        phase = None if fcp == cp_inv else (r_ms + fcp) * LIGHT_MS_M
        lock = int(c(lock_f))
        lock_s = (msm7_lock_time_min_ms(lock) if ext else msm4_lock_time_min_ms(lock)) / 1000.0
        if ext and rate is not None and c("DF404") != -16384 * 1e-4:
            rate = rate + c("DF404")
        else:
            rate = None
        sats.append(RtcmSatObs(prn, pr, phase, lock, float(c(cnr_f)),
                               half_cycle=bool(c("DF420")), lock_time_s=lock_s,
                               phaserange_rate_mps=rate))
    return RtcmObservations(
        station_id=m.DF003, tow_s=m.DF004 / 1000.0, sats=tuple(sats),
        synchronous=bool(m.DF393), smoothing=bool(m.DF417), smoothing_interval=int(m.DF418),
        msg_type=msg_type)


def _signal_id(cellsig) -> int | None:
    """pyrtcm's CELLSIG: the RINEX code ("1C") of the signal; GPS signal ID 2 is "1C"."""
    if isinstance(cellsig, int):
        return cellsig
    return {"1C": GPS_L1CA_SIGNAL_ID}.get(str(cellsig))
