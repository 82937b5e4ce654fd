"""Thermal-noise jitter of a receiver's tracking loops, from the carrier-to-noise density.

Kaplan & Hegarty, Understanding GPS: Principles and Applications, 2nd ed., ch. 5 (after Betz &
Kolodziejski 2000, noncoherent early-minus-late power discriminator, wide front end):

    DLL:  sigma_code = lambda_c sqrt( B_L D / (2 c/n0) (1 + 2 / (T c/n0 (2 - D))) )      (m)
    PLL:  sigma_phase = lambda / (2 pi) sqrt( B_P / c/n0 (1 + 1 / (2 T c/n0)) )          (m)

c/n0 linear (Hz), B_L / B_P the code / carrier loop noise bandwidths (Hz), D the early-late
correlator spacing (chips), T the predetection integration time (s), lambda_c the C/A chip
length (c / 1.023 MHz) and lambda the L1 wavelength.  The emulator uses the true C/N0 for the
error it draws and the measured C/N0 for the sigma the receiver reports (RXM-RAWX prStdev /
cpStdev): a receiver knows its noise, not its multipath.

Interference (the ``jamming`` fault): the effective carrier-to-noise density of a signal under
a jammer of power ratio J/S is (Kaplan & Hegarty ch. 9, after Betz)

    (C/N0)_eff = 1 / ( 1 / (C/N0) + (J/S) / (Q Rc) )

Rc the C/A chipping rate (1.023e6 chip/s), Q the spectral separation coefficient (1 narrowband
at the carrier, 1.5 matched spread spectrum, 2 broadband noise).  The carrier loop holds lock
while its 1-sigma thermal jitter is below 15 deg: the rule of thumb 3 sigma <= 45 deg, a
quarter of the Costas discriminator's 180 deg pull-in range (Kaplan & Hegarty ch. 5); with
B_P 15 Hz and T 20 ms that is 23.8 dB-Hz.  A receiver reacquires 7 dB above where it tracks:
the u-blox M8's reacquisition sensitivity (-160 dBm) over its tracking sensitivity (-167 dBm)
(NEO-M8 data sheet, UBX-15031086).
"""

from __future__ import annotations

import numpy as np

from archytas.frames import C_MPS
from archytas.gnss.ephemeris import L1_WAVELENGTH_M

CA_CHIP_M = C_MPS / 1.023e6  # lambda_c, 293.05 m


def cn0_linear(cn0_dbhz) -> np.ndarray:
    return 10.0 ** (np.asarray(cn0_dbhz, dtype=float) / 10.0)


def dll_sigma_m(cn0_dbhz, bandwidth_hz: float, spacing_chips: float, integration_s: float) -> np.ndarray:
    """DLL thermal-noise code jitter (m), Kaplan & Hegarty ch. 5 (module docstring)."""
    c = cn0_linear(cn0_dbhz)
    d = spacing_chips
    return CA_CHIP_M * np.sqrt(bandwidth_hz * d / (2.0 * c)
                               * (1.0 + 2.0 / (integration_s * c * (2.0 - d))))


def pll_sigma_m(cn0_dbhz, bandwidth_hz: float, integration_s: float) -> np.ndarray:
    """PLL thermal-noise carrier jitter (m), Kaplan & Hegarty ch. 5 (module docstring)."""
    c = cn0_linear(cn0_dbhz)
    return L1_WAVELENGTH_M / (2.0 * np.pi) * np.sqrt(bandwidth_hz / c
                                                     * (1.0 + 1.0 / (2.0 * integration_s * c)))


CA_CHIP_RATE_HZ = 1.023e6  # Rc
PLL_LOCK_MAX_SIGMA_DEG = 15.0  # 3 sigma <= 45 deg (module docstring)
REACQUISITION_MARGIN_DB = 7.0  # u-blox M8: reacquisition -160 dBm, tracking -167 dBm


def jammed_cn0_dbhz(cn0_dbhz, jam_term: float) -> np.ndarray:
    """(C/N0)_eff under interference; ``jam_term`` the sum of (J/S) / Q, linear (module
    docstring).  0 leaves the C/N0 as it is."""
    cn0 = np.asarray(cn0_dbhz, dtype=float)
    if jam_term <= 0.0:
        return cn0
    return -10.0 * np.log10(1.0 / cn0_linear(cn0) + jam_term / CA_CHIP_RATE_HZ)


def pll_lock_threshold_dbhz(bandwidth_hz: float, integration_s: float,
                            max_sigma_deg: float = PLL_LOCK_MAX_SIGMA_DEG) -> float:
    """The C/N0 at which the PLL's thermal jitter reaches ``max_sigma_deg``: the root of
    s c^2 - B c - B / (2 T) = 0 with s = (max sigma in rad)^2 (``pll_sigma_m``'s formula)."""
    s = np.radians(max_sigma_deg) ** 2
    b = bandwidth_hz
    c = (b + np.sqrt(b * b + 4.0 * s * b / (2.0 * integration_s))) / (2.0 * s)
    return float(10.0 * np.log10(c))
