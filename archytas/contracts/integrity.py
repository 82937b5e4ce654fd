"""Alert limits per operation: the one table the scenario (``[nav] operation``), the nav
computer (availability, alarm) and the ground station (Stanford diagram) read.

| operation | HAL [m] | VAL [m] | source |
| --- | --- | --- | --- |
| ``LPV-200`` | 40 | 35 | [1] |
| ``GBAS-CAT-I`` | 40 | 10 | [2] |

[1] ICAO Annex 10 Vol I Table 3.7.2.4-1 (APV / LPV-200 row: HAL 40 m, VAL 35 m); RTCA DO-229D
[2] ICAO Annex 10 Vol I Table 3.7.2.4-1 (Category I, VAL 10 m at the strict end of 35-10 m);
    GBAS approach service type C (GAST-C), RTCA DO-253

The default is ``GBAS-CAT-I``: the bench flies a precision approach to a runway with a
differential reference station nearby, which is GBAS's case, and its 10 m VAL is the limit the
project's goal is stated against (VPL <= 10 m for 99.9 % of the approach).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class AlertLimits:
    operation: str
    hal_m: float  # horizontal alert limit
    val_m: float  # vertical alert limit
    source: str


OPERATIONS: dict[str, AlertLimits] = {
    "LPV-200": AlertLimits("LPV-200", 40.0, 35.0,
                           "ICAO Annex 10 Vol I Table 3.7.2.4-1; RTCA DO-229D"),
    "GBAS-CAT-I": AlertLimits("GBAS-CAT-I", 40.0, 10.0,
                              "ICAO Annex 10 Vol I Table 3.7.2.4-1 (CAT I, VAL 10 m); "
                              "GBAS GAST-C, RTCA DO-253"),
}
DEFAULT_OPERATION = "GBAS-CAT-I"


def alert_limits(operation: str) -> AlertLimits:
    """The limits of ``operation``; ``KeyError`` naming the allowed ones otherwise."""
    try:
        return OPERATIONS[operation]
    except KeyError:
        raise KeyError(f"operation {operation!r}: allowed {', '.join(OPERATIONS)}") from None
