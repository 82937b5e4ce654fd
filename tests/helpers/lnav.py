"""Reference tools for the LNAV / RXM-SFRBX tests (``tests/gnss/test_ubx_sfrbx.py``,
``tests/gnss/test_rover_sfrbx.py``), written from the documents, not from the encoder:

- IS-GPS-200 Table 20-XIV's parity equations, evaluated bit by bit (the encoder uses masks);
- a subframe decoder from the subframe bit numbers (1..300, parity positions skipped) of
  IS-GPS-200 Tables 20-I and 20-III and of subframe 4 page 18 (Figure 20-1 sheet 8, Table 20-V),
  with the scale factors of Tables 20-I, 20-III, 20-IX (UTC) and 20-X (ionosphere);
- Debian's RTKLIB ``convbin`` (2.4.3 b34) run on a UBX stream, and a reader of the RINEX 3.04
  GPS navigation records it writes.
"""

from __future__ import annotations

import shutil
import subprocess

import pytest

from archytas.gnss.ephemeris import PI_GPS, Ephemeris

# Table 20-XIV: D25..D30 = (D29* or D30*) + the listed source data bits d1..d24, modulo 2
TABLE_20_XIV = [
    ("D29*", [1, 2, 3, 5, 6, 10, 11, 12, 13, 14, 17, 18, 20, 23]),
    ("D30*", [2, 3, 4, 6, 7, 11, 12, 13, 14, 15, 18, 19, 21, 24]),
    ("D29*", [1, 3, 4, 5, 7, 8, 12, 13, 14, 15, 16, 19, 20, 22]),
    ("D30*", [2, 4, 5, 6, 8, 9, 13, 14, 15, 16, 17, 20, 21, 23]),
    ("D30*", [1, 3, 5, 6, 7, 9, 10, 14, 15, 16, 17, 18, 21, 22, 24]),
    ("D29*", [3, 5, 6, 8, 9, 10, 11, 13, 15, 19, 22, 23, 24]),
]


def parity_by_the_table(d: list[int], d29s: int, d30s: int) -> list[int]:
    """d: the 24 source bits d1..d24 (d[0] = d1) -> [D25, ..., D30]."""
    out = []
    for start, bits in TABLE_20_XIV:
        x = d29s if start == "D29*" else d30s
        for i in bits:
            x ^= d[i - 1]
        out.append(x)
    return out


def bits_of(v: int, n: int) -> list[int]:
    return [(v >> (n - 1 - k)) & 1 for k in range(n)]


def ublox_word_parity_ok(dwrds: list[int]) -> bool:
    """A receiver's check of a subframe in the u-blox form: the data bits are the source bits
    d1..d24; the transmitted parity is recomputed with the previous *transmitted* D29*, D30*,
    and u-blox reports it complemented after a D30* of 1 (the whole word is de-inverted)."""
    t29 = t30 = 0  # the previous subframe's word 10 ends in D29 = D30 = 0 (20.3.5.2)
    for w in dwrds:
        d = bits_of((w >> 6) & 0xFFFFFF, 24)
        transmitted = parity_by_the_table(d, t29, t30)
        reported = bits_of(w & 0x3F, 6)
        if reported != [p ^ t30 for p in transmitted]:
            return False
        t29, t30 = transmitted[4], transmitted[5]
    return True


def subframe_bits(dwrds: list[int], first: int, last: int) -> int:
    """Subframe bits first..last (IS-GPS-200 numbering 1..300, within data bits of a word)."""
    v = 0
    for b in range(first, last + 1):
        word, pos = divmod(b - 1, 30)
        assert pos < 24, f"bit {b} is a parity bit"
        v = (v << 1) | ((dwrds[word] >> (29 - pos)) & 1)
    return v


def field(dwrds, ranges, signed=False) -> int:
    v = n = 0
    for first, last in ranges:
        v = (v << (last - first + 1)) | subframe_bits(dwrds, first, last)
        n += last - first + 1
    if signed and v >> (n - 1):
        v -= 1 << n
    return v


# name: (bit ranges, signed, LSB, semicircles) -- Table 20-I (subframe 1), 20-III (2 and 3)
SF1 = {"week10": ([(61, 70)], False, 1, False), "l2_code": ([(71, 72)], False, 1, False),
       "ura_index": ([(73, 76)], False, 1, False), "health": ([(77, 82)], False, 1, False),
       "iodc": ([(83, 84), (211, 218)], False, 1, False), "l2p_flag": ([(91, 91)], False, 1, False),
       "tgd_s": ([(197, 204)], True, 2.0**-31, False), "toc_s": ([(219, 234)], False, 16.0, False),
       "af2_sps2": ([(241, 248)], True, 2.0**-55, False),
       "af1_sps": ([(249, 264)], True, 2.0**-43, False),
       "af0_s": ([(271, 292)], True, 2.0**-31, False)}
SF2 = {"iode": ([(61, 68)], False, 1, False), "crs_m": ([(69, 84)], True, 2.0**-5, False),
       "delta_n_radps": ([(91, 106)], True, 2.0**-43, True),
       "m0_rad": ([(107, 114), (121, 144)], True, 2.0**-31, True),
       "cuc_rad": ([(151, 166)], True, 2.0**-29, False),
       "e": ([(167, 174), (181, 204)], False, 2.0**-33, False),
       "cus_rad": ([(211, 226)], True, 2.0**-29, False),
       "sqrt_a_sqrtm": ([(227, 234), (241, 264)], False, 2.0**-19, False),
       "toe_s": ([(271, 286)], False, 16.0, False),
       "fit_interval_flag": ([(287, 287)], False, 1, False)}
SF3 = {"cic_rad": ([(61, 76)], True, 2.0**-29, False),
       "omega0_rad": ([(77, 84), (91, 114)], True, 2.0**-31, True),
       "cis_rad": ([(121, 136)], True, 2.0**-29, False),
       "i0_rad": ([(137, 144), (151, 174)], True, 2.0**-31, True),
       "crc_m": ([(181, 196)], True, 2.0**-5, False),
       "omega_rad": ([(197, 204), (211, 234)], True, 2.0**-31, True),
       "omega_dot_radps": ([(241, 264)], True, 2.0**-43, True),
       "iode3": ([(271, 278)], False, 1, False),
       "idot_radps": ([(279, 292)], True, 2.0**-43, True)}
# subframe 4 page 18 (Figure 20-1 sheet 8; scale factors Tables 20-IX and 20-X, 20.3.3.5.1.6-7)
SF4P18 = {"data_id": ([(61, 62)], False, 1, False), "sv_id": ([(63, 68)], False, 1, False),
          "a0": ([(69, 76)], True, 2.0**-30, False), "a1": ([(77, 84)], True, 2.0**-27, False),
          "a2": ([(91, 98)], True, 2.0**-24, False), "a3": ([(99, 106)], True, 2.0**-24, False),
          "b0": ([(107, 114)], True, 2.0**11, False), "b1": ([(121, 128)], True, 2.0**14, False),
          "b2": ([(129, 136)], True, 2.0**16, False), "b3": ([(137, 144)], True, 2.0**16, False),
          "utc_a1_sps": ([(151, 174)], True, 2.0**-50, False),
          "utc_a0_s": ([(181, 204), (211, 218)], True, 2.0**-30, False),
          "utc_tow_s": ([(219, 226)], False, 2.0**12, False),
          "utc_wnt": ([(227, 234)], False, 1, False), "leap_s": ([(241, 248)], True, 1, False),
          "utc_wnf": ([(249, 256)], False, 1, False), "utc_dn": ([(257, 264)], False, 1, False),
          "utc_lsf": ([(271, 278)], True, 1, False)}


def decode(dwrds, table) -> dict[str, float]:
    out = {}
    for name, (ranges, signed, lsb, semi) in table.items():
        v = field(dwrds, ranges, signed) * lsb
        out[name] = v * PI_GPS if semi else v
    return out


def how(dwrds) -> tuple[int, int, int]:
    """(preamble, TOW count, subframe ID): TLM bits 1-8, HOW bits 31-47 and 50-52."""
    return subframe_bits(dwrds, 1, 8), subframe_bits(dwrds, 31, 47), subframe_bits(dwrds, 50, 52)


def lsb_of(table, name) -> float:
    _, _, lsb, semi = table[name]
    return lsb * PI_GPS if semi else lsb


CONVBIN = shutil.which("convbin")
needs_convbin = pytest.mark.skipif(CONVBIN is None, reason="RTKLIB convbin not installed")


def convbin_nav(tmp_path, stream: bytes) -> tuple[list[str], dict[int, list[float]]]:
    """``convbin -r ubx`` -> (RINEX header lines, {prn: the 29 numbers of its first record})."""
    src = tmp_path / "rover.ubx"
    src.write_bytes(stream)
    nav = tmp_path / "out.nav"
    # -oi -ot -ol: the ionosphere, UTC and leap seconds of subframe 4 page 18 into the header
    subprocess.run([CONVBIN, "-r", "ubx", "-oi", "-ot", "-ol", str(src), "-n", str(nav),
                    "-o", str(tmp_path / "o")], check=True, capture_output=True, timeout=60)
    lines = nav.read_text().splitlines()
    end = next(i for i, s in enumerate(lines) if "END OF HEADER" in s)
    recs: dict[int, list[float]] = {}
    body = lines[end + 1:]
    for i, s in enumerate(body):
        if s[:1] == "G" and s[1:3].strip().isdigit():
            nums = [s[23 + 19 * k:42 + 19 * k] for k in range(3)]
            for cont in body[i + 1:i + 8]:
                nums += [cont[4 + 19 * k:23 + 19 * k] for k in range(4)]
            vals = [float(x.replace("D", "E")) for x in nums if x.strip()]
            recs.setdefault(int(s[1:3]), vals)
    return lines[:end], recs


# RINEX 3.04 GPS navigation record: SV/epoch (af0 af1 af2), then 7 "broadcast orbit" lines
RINEX = ["af0_s", "af1_sps", "af2_sps2", "iode", "crs_m", "delta_n_radps", "m0_rad", "cuc_rad",
         "e", "cus_rad", "sqrt_a_sqrtm", "toe_s", "cic_rad", "omega0_rad", "cis_rad", "i0_rad",
         "crc_m", "omega_rad", "omega_dot_radps", "idot_radps", "l2_code", "week", "l2p_flag",
         "ura_m", "health", "tgd_s", "iodc", "ttr", "fit_h"]
LSB = {"sqrt_a_sqrtm": 2.0**-19, "e": 2.0**-33, "i0_rad": 2.0**-31 * PI_GPS,
       "omega0_rad": 2.0**-31 * PI_GPS, "omega_rad": 2.0**-31 * PI_GPS,
       "m0_rad": 2.0**-31 * PI_GPS, "toe_s": 16.0, "af0_s": 2.0**-31, "af1_sps": 2.0**-43,
       "af2_sps2": 2.0**-55, "tgd_s": 2.0**-31, "crs_m": 2.0**-5, "crc_m": 2.0**-5,
       "cuc_rad": 2.0**-29, "cus_rad": 2.0**-29, "cic_rad": 2.0**-29, "cis_rad": 2.0**-29,
       "delta_n_radps": 2.0**-43 * PI_GPS, "idot_radps": 2.0**-43 * PI_GPS,
       "omega_dot_radps": 2.0**-43 * PI_GPS}


def assert_rinex_matches(rec: list[float], eph: Ephemeris, fields) -> None:
    got = dict(zip(RINEX, rec, strict=True))
    for name in fields:
        want = getattr(eph, name)
        lsb = LSB.get(name, 0.0)
        # RINEX prints 12 significant digits: far below every LSB here
        tol = lsb / 2 + 1e-11 * abs(want)
        assert abs(got[name] - want) <= tol, (eph.prn, name, got[name], want)
    assert int(got["iode"]) == eph.iode and int(got["iodc"]) == eph.iodc
    assert int(got["week"]) % 1024 == eph.week % 1024
