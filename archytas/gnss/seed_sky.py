"""The seed's six-satellite sky (Appendix A): its data, shared by the complementary filter's design
(``nav_computer.estimators.complementary.design``, the seed's gains) and the ``seed-appendix-a``
constellation (``archytas.gnss.constellation.seed_sky_ephemerides``, the seed's sky flown on real
orbits).

The seed verified its filter (IV.C, Table 4.2) in "a single, hypothetical case of space vehicle
constellation to aircraft geometry" (its V.B) with six stationary satellites.  Appendix A prints
that geometry as the six line-of-sight rows of its measurement matrix (d range / d position in the
tangent plane: x east, y north, z up, at the seed's origin 45 deg N 45 deg E, III.B).  Its DOPs per
axis are 1.15 / 1.28 / 4.31 (east / north / up): every satellite is between 29 and 69 deg of
elevation, so the vertical is poorly observed.  The nominal 24-slot constellation over the same
origin has nothing near it on the day: at the seed's 13:00 local the closest six of the eight in
view give 0.85 / 1.82 / 2.78, and over the day (2 min steps) the closest sky with exactly six
above a 5-25 deg mask gives 0.78 / 1.50 / 3.38 (closest: least squares of the log DOP ratios).

``constellation.seed_sky_ephemerides`` puts one GPS satellite on each of those lines of sight at a given epoch:
a circular orbit of the nominal semi-major axis (26 559.7 km, SPS PS 2001 Table 3-1) with the
nominal 55 deg inclination, or, where the line of sight meets the orbit sphere above 55 deg of
latitude (the seed's satellite 3, to the north-north-west at 56 deg of elevation, lies in GPS's
"north hole" as seen from 45 N), the smallest inclination that reaches it plus 0.5 deg.  The
satellites move as GPS satellites do (about 0.5 deg of their line of sight in a 60 s run) where the
seed's stood still; everything downstream (broadcast ephemeris, ranges, Sagnac, atmosphere) is the
regular GPS path.
"""

from __future__ import annotations

import numpy as np

# Appendix A line-of-sight rows (d range / d position) of the seed's six satellites.  The third
# row as printed (0.15274, -0.54389, -0.98683) is not a unit vector (norm 1.137) while the other
# five are unit to 5 digits; it is an OCR/typesetting casualty.  SEED_LOS_ROWS keeps it as printed;
# seed_los_rows(normalised=True) renormalises its z component (the tests of the complementary
# design show which reproduces Table 4.1).
SEED_LOS_ROWS = np.array(
    [
        [0.86203, 0.14603, -0.48541],
        [0.53793, -0.29281, -0.79051],
        [0.15274, -0.54389, -0.98683],
        [-0.34384, -0.12182, -0.93095],
        [-0.56140, 0.44964, -0.69477],
        [0.25146, 0.57295, -0.78008],
    ]
)
SEED_ORIGIN_DEG = (45.0, 45.0)  # seed III.B: the tangent plane's origin, on the Earth's surface
SEED_SKY_PRNS = (1, 2, 3, 4, 5, 6)  # seed satellite k flies as PRN k


def seed_los_rows(normalised: bool = True) -> np.ndarray:
    rows = SEED_LOS_ROWS.copy()
    if normalised:
        x, y = rows[2, 0], rows[2, 1]
        rows[2, 2] = -np.sqrt(1.0 - x * x - y * y)
    return rows


def seed_sky_enu() -> np.ndarray:
    """Unit vectors receiver -> satellite (ENU) of the seed's sky: minus the rows, each scaled to
    unit length (five of them are unit to the 5 printed digits only)."""
    u = -seed_los_rows(True)
    return u / np.linalg.norm(u, axis=1, keepdims=True)


__all__ = ["SEED_LOS_ROWS", "SEED_ORIGIN_DEG", "SEED_SKY_PRNS", "seed_los_rows", "seed_sky_enu"]
