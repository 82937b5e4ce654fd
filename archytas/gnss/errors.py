"""Error processes of the GNSS model.

Common errors (SA, ephemeris, atmospheric random parts, satellite clock residual) must be the
same realisation in every receiver process run from the same scenario seed.  They are therefore
drawn from *counter-based* streams: the normal deviate for (seed, stream, grid step k, PRN) is a
pure function of those numbers (a numpy PCG64 generator seeded by ``SeedSequence([seed, stream,
k // BLOCK])`` fills a block of BLOCK steps x 33 PRN columns), and Gauss-Markov processes step
on a fixed time grid anchored at the scenario start.  Two receivers, in one process or in two,
see identical values at the same GPS time whatever their rates or the order of their calls.

Receiver-local errors (noise, multipath, clock, ambiguities, C/N0 jitter) come from streams that
also include the receiver role, so they are independent between the rover and the reference.
"""

from __future__ import annotations

import math

import numpy as np

BLOCK = 256
NCOL = 33  # PRN 1..32 (column 0 unused / scalar processes)


class CounterNormals:
    """N(0,1) deviates addressed by (grid step k, column): pure functions of (key, k, col)."""

    def __init__(self, *key: int):
        self.key = tuple(int(k) for k in key)
        self._cache: dict[int, np.ndarray] = {}

    def row(self, k: int) -> np.ndarray:
        b, i = divmod(int(k), BLOCK)
        return self.block(b)[i]

    def block(self, b: int) -> np.ndarray:
        """Deviates of grid steps b*BLOCK .. b*BLOCK + BLOCK - 1, shape (BLOCK, NCOL)."""
        blk = self._cache.get(b)
        if blk is None:
            ss = np.random.SeedSequence([*self.key, b & 0xFFFFFFFF, (b >> 32) & 0xFFFFFFFF])
            blk = np.random.Generator(np.random.PCG64(ss)).standard_normal((BLOCK, NCOL))
            if len(self._cache) > 4:
                self._cache.clear()
            self._cache[b] = blk
        return blk


class GaussMarkov:
    """First-order Gauss-Markov process per column, x_{k+1} = phi x_k + sqrt(1 - phi^2) sigma w,
    phi = exp(-h / tau), stationary start at the anchor step, sampled on a grid of step h and
    linearly interpolated between grid points (SA's spectrum, cut off at 1/180 Hz, is smooth at
    1 s).  ``tau_s = 0`` gives white noise: sigma * w at the nearest grid step.

    The grid values are computed a whole block of BLOCK steps at a time (``scipy.signal.lfilter``
    over the block's deviates, from the last value of the previous block), so they depend only
    on (key, anchor, k) -- bit-identical in every receiver whatever its epochs."""

    def __init__(self, normals: CounterNormals, sigma, tau_s: float, anchor_gps_s: float,
                 step_s: float = 1.0):
        # scipy.signal is imported here, not at the first epoch: it costs seconds (4 s on a loaded
        # 2-core host, 12-30 s in the one-CPU vcan-uml guest), and a node builds its processes
        # before it says READY, so the cost falls in the clock's ready wait instead of stalling
        # the running lockstep (whose stall limit is 30 s)
        from scipy.signal import lfilter

        self._lfilter = lfilter
        self.normals = normals
        self.sigma = np.broadcast_to(np.asarray(sigma, dtype=float), (NCOL,)).copy()
        self.tau_s = float(tau_s)
        self.h = float(step_s)
        self.k0 = int(math.floor(anchor_gps_s / self.h))
        self.phi = math.exp(-self.h / self.tau_s) if self.tau_s > 0 else 0.0
        self.qs = math.sqrt(1.0 - self.phi**2) * self.sigma
        self._blocks: dict[int, np.ndarray] = {}
        self._last_block: tuple[int, np.ndarray] | None = None  # (index, last row)

    def _block(self, b: int) -> np.ndarray:
        """Grid values of absolute block b (rows k = b*BLOCK ...), computed in order from the
        anchor's block."""
        got = self._blocks.get(b)
        if got is not None:
            return got
        lfilter = self._lfilter
        b0 = self.k0 // BLOCK
        if self._last_block is None or self._last_block[0] >= b:
            cur, prev_last = b0, None
        else:
            cur, prev_last = self._last_block[0] + 1, self._last_block[1]
        while True:
            w = self.normals.block(cur)
            if cur == b0:  # stationary start at k0; rows before the anchor hold x_k0
                i0 = self.k0 - cur * BLOCK
                x0 = self.sigma * w[i0]
                vals = np.empty_like(w)
                vals[: i0 + 1] = x0
                if i0 + 1 < BLOCK:
                    vals[i0 + 1:] = lfilter([1.0], [1.0, -self.phi], w[i0 + 1:] * self.qs,
                                            axis=0, zi=(self.phi * x0)[None, :])[0]
            else:
                vals = lfilter([1.0], [1.0, -self.phi], w * self.qs, axis=0,
                               zi=(self.phi * prev_last)[None, :])[0]
            self._last_block = (cur, vals[-1].copy())
            prev_last = vals[-1]
            if cur >= b:
                break
            cur += 1
        if len(self._blocks) > 3:
            self._blocks.clear()
        self._blocks[b] = vals
        return vals

    def _at(self, k: int) -> np.ndarray:
        k = max(k, self.k0)
        return self._block(k // BLOCK)[k % BLOCK]

    def value(self, t_gps_s: float) -> np.ndarray:
        """All columns at time t (array of NCOL)."""
        if self.tau_s <= 0:
            return self.sigma * self.normals.row(int(round(t_gps_s / self.h)))
        s = max(t_gps_s / self.h, float(self.k0))
        k = int(math.floor(s + 1e-9))
        frac = s - k
        x = self._at(k)
        if frac < 1e-9:
            return x.copy()
        return x + frac * (self._at(k + 1) - x)

    def rate(self, t_gps_s: float) -> np.ndarray:
        """Time derivative of the interpolated process (per second), for Doppler consistency."""
        if self.tau_s <= 0:
            return np.zeros(NCOL)
        s = max(t_gps_s / self.h, float(self.k0))
        k = int(math.floor(s + 1e-9))
        return (self._at(k + 1) - self._at(k)) / self.h


# ------------------------------------------------------------------ stream identifiers
STREAM_SA = 1
STREAM_EPH_R = 2
STREAM_EPH_A = 3
STREAM_EPH_C = 4
STREAM_IONO = 5
STREAM_TROPO = 6
STREAM_SATCLK = 7
STREAM_IONO_SHAPE = 8
STREAM_IONO_GRAD = 9
STREAM_TROPO_N = 10
ROLE_IDS = {"rover": 101, "reference": 202}
SLOW_TAU_S = 1800.0  # processes this slow or slower go on the profile's slow grid


class CommonErrors:
    """The errors every receiver of the scenario shares (same seed -> same realisation)."""

    def __init__(self, seed: int, anchor_gps_s: float, profile):
        p = profile
        a = anchor_gps_s
        self.profile = p
        self.sa = GaussMarkov(CounterNormals(seed, STREAM_SA), p.sa_sigma_m, p.sa_tau_s, a)
        # the slow processes (tau of 30 min and more) on a grid of p.slow_grid_s, linearly
        # interpolated: the same sigma and correlation at the grid, and smooth within a few
        # seconds as the real atmosphere, orbits and clocks are (profiles.py); 1 s in the seed
        slow = p.slow_grid_s

        def grid(tau_s: float) -> float:
            if tau_s <= 0:
                return 0.1
            return slow if tau_s >= SLOW_TAU_S else 1.0

        eph_h = grid(p.eph_tau_s)
        self.eph = [
            GaussMarkov(CounterNormals(seed, STREAM_EPH_R), p.eph_radial_sigma_m, p.eph_tau_s, a, eph_h),
            GaussMarkov(CounterNormals(seed, STREAM_EPH_A), p.eph_along_sigma_m, p.eph_tau_s, a, eph_h),
            GaussMarkov(CounterNormals(seed, STREAM_EPH_C), p.eph_cross_sigma_m, p.eph_tau_s, a, eph_h),
        ]
        self.iono = GaussMarkov(CounterNormals(seed, STREAM_IONO), p.iono_random_frac,
                                p.iono_random_tau_s, a, grid(p.iono_random_tau_s))
        self.tropo = GaussMarkov(CounterNormals(seed, STREAM_TROPO), p.tropo_random_frac,
                                 p.tropo_random_tau_s, a, grid(p.tropo_random_tau_s))
        self.satclk = GaussMarkov(CounterNormals(seed, STREAM_SATCLK), p.satclk_sigma_m,
                                  p.satclk_tau_s, a, grid(p.satclk_tau_s) if slow != 1.0 else 1.0)
        # modern-profile processes (absent, hence never drawn, in the thesis profile)
        self.iono_shape = (GaussMarkov(CounterNormals(seed, STREAM_IONO_SHAPE), p.iono_shape_frac,
                                       p.iono_shape_tau_s, a, grid(p.iono_shape_tau_s))
                           if p.iono_shape_frac > 0 else None)
        self.iono_grad = (GaussMarkov(CounterNormals(seed, STREAM_IONO_GRAD),
                                      p.iono_gradient_sigma_m_per_m, p.iono_gradient_tau_s, a,
                                      grid(p.iono_gradient_tau_s))
                          if p.iono_gradient_sigma_m_per_m > 0 else None)
        self.tropo_n = (GaussMarkov(CounterNormals(seed, STREAM_TROPO_N), p.tropo_refractivity_sigma,
                                    p.tropo_refractivity_tau_s, a, grid(p.tropo_refractivity_tau_s))
                        if p.tropo_refractivity_sigma > 0 else None)

    def iono_factor_rate(self, prn: np.ndarray, t: float) -> np.ndarray:
        """d/dt of (1 + scale + shape), per satellite (1/s): the carrier's ionospheric rate over
        the broadcast delay, for a Doppler consistent with the phase."""
        r = np.full(len(prn), float(self.iono.rate(t)[0]))
        if self.iono_shape is not None:
            r = r + self.iono_shape.rate(t)[prn]
        return r

    def satclk_rate_mps(self, prn: np.ndarray, t: float) -> np.ndarray:
        if self.profile.satclk_sigma_m <= 0:
            return np.zeros(len(prn))
        return self.satclk.rate(t)[prn]

    def sa_m(self, prn: np.ndarray, t: float, on: bool | None = None) -> np.ndarray:
        """SA range error per PRN; ``on`` overrides the profile (sa_toggle fault).  The process
        runs whether or not it is applied, so SA switched on mid-flight is the same realisation
        in every receiver (and a stationary value at once, as the real switch was a step)."""
        if not (self.profile.sa_on if on is None else on):
            return np.zeros(len(prn))
        return self.sa.value(t)[prn]

    def sa_rate_mps(self, prn: np.ndarray, t: float, on: bool | None = None) -> np.ndarray:
        if not (self.profile.sa_on if on is None else on):
            return np.zeros(len(prn))
        return self.sa.rate(t)[prn]

    def eph_rac_m(self, prn: np.ndarray, t: float) -> np.ndarray:
        """(n, 3) radial, along-track, cross-track offsets of the true orbit from the broadcast."""
        if not self.profile.eph_on:
            return np.zeros((len(prn), 3))
        return np.stack([g.value(t)[prn] for g in self.eph], axis=-1)

    def iono_factor(self, t: float) -> float:
        """Relative random part of the ionospheric delay (one value for all satellites, seed
        III.A.2: "this value applies to all six pseudoranges")."""
        return float(self.iono.value(t)[0])

    def tropo_factor(self, prn: np.ndarray, t: float) -> np.ndarray:
        """Relative random part of the tropospheric delay, per satellite (seed: element-by-element)."""
        return self.tropo.value(t)[prn]

    def iono_shape_factor(self, prn: np.ndarray, t: float) -> np.ndarray:
        """Per-satellite relative difference of the true ionosphere from the broadcast model (the
        shape the broadcast model misses, at each pierce point); zeros when off."""
        if self.iono_shape is None:
            return np.zeros(len(prn))
        return self.iono_shape.value(t)[prn]

    def iono_gradient_en(self, t: float) -> tuple[float, float]:
        """Horizontal gradient (east, north) of the vertical ionospheric delay, m per m."""
        if self.iono_grad is None:
            return 0.0, 0.0
        g = self.iono_grad.value(t)
        return float(g[1]), float(g[2])

    def refractivity_anomaly(self, t: float) -> float:
        """Refractivity of the true atmosphere minus the standard atmosphere's, N-units."""
        if self.tropo_n is None:
            return 0.0
        return float(self.tropo_n.value(t)[0])

    def satclk_m(self, prn: np.ndarray, t: float) -> np.ndarray:
        if self.profile.satclk_sigma_m <= 0:
            return np.zeros(len(prn))
        return self.satclk.value(t)[prn]


class ReceiverClock:
    """Two-state clock (seed eq. 2.26): x1' = x2 + w1, x2' = w2, E[w w^T] = diag(S1, S2) delta.
    Exact discretisation over dt: Phi = [[1, dt], [0, 1]],
    Q = [[S1 dt + S2 dt^3 / 3, S2 dt^2 / 2], [S2 dt^2 / 2, S2 dt]] (the seed's eq. 2.27 is
    Q[0, 0]).  States in seconds and s/s."""

    def __init__(self, s1: float, s2: float, rng: np.random.Generator, bias_s: float = 0.0,
                 drift: float = 0.0):
        self.s1, self.s2 = float(s1), float(s2)
        self.rng = rng
        self.bias_s = float(bias_s)
        self.drift = float(drift)

    def step(self, dt_s: float) -> None:
        if dt_s <= 0:
            return
        s1, s2 = self.s1, self.s2
        q11 = s1 * dt_s + s2 * dt_s**3 / 3.0
        q12 = s2 * dt_s**2 / 2.0
        q22 = s2 * dt_s
        w = self.rng.standard_normal(2)
        l11 = math.sqrt(q11) if q11 > 0 else 0.0
        l21 = q12 / l11 if l11 > 0 else 0.0
        l22 = math.sqrt(max(q22 - l21 * l21, 0.0))
        self.bias_s += self.drift * dt_s + l11 * w[0]
        self.drift += l21 * w[0] + l22 * w[1]


def cn0_dbhz(el_rad: np.ndarray, zenith_dbhz: float, horizon_drop_db: float) -> np.ndarray:
    """Nominal C/N0 by elevation (not in the seed): zenith value minus a drop that grows toward
    the horizon, C/N0 = C/N0_90 - drop (1 - sin el)^1.5 (antenna gain pattern + path)."""
    return zenith_dbhz - horizon_drop_db * (1.0 - np.sin(np.maximum(el_rad, 0.0))) ** 1.5


def multipath_sigma_m(el_rad: np.ndarray, mp0_m: float, el0_deg: float) -> np.ndarray:
    """Elevation-dependent multipath amplitude (not in the seed; the seed's II.D.5 explains why
    it omitted it): sigma = mp0 exp(-el / el0)."""
    return mp0_m * np.exp(-np.degrees(el_rad) / el0_deg)


def elevation_curve_sigma_m(el_rad: np.ndarray, a0_m: float, a1_m: float, el0_deg: float) -> np.ndarray:
    """sigma = a0 + a1 exp(-el / el0): RTCA DO-229 Appendix J's airborne multipath
    (a0 0.13 m, a1 0.53 m, el0 10 deg) and the DO-245A GAD-shaped ground curve."""
    return a0_m + a1_m * np.exp(-np.degrees(el_rad) / el0_deg)
