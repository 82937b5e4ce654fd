"""The IMU bias watch: after each fused GNSS epoch, innovations consistently beyond
``BIAS_WATCH_RATIO`` of the gate (``BIAS_WATCH_EPOCHS`` epochs) mean the IMU error model is
contradicted (a bias or scale step the bias states were too sure to learn): the estimator raises
its bias uncertainty (PX4 EKF2 habit, ``ekf_predict.CovariancePredictor.inflate_biases``), at
most once per ``BIAS_WATCH_HOLD_S``.  Also keeps the bias estimates once per fused epoch for the
report."""

from __future__ import annotations

from collections import Counter

from nav_computer.types import Estimator

BIAS_WATCH_RATIO = 0.3  # test ratio (nu^2 / (gate^2 S)): 0.3 = 2.7 sigma at a 5-sigma gate
BIAS_WATCH_EPOCHS = 2
BIAS_WATCH_HOLD_S = 5.0
BIAS_WATCH_INFLATE = (0.3, 5.0e-3)  # added bias 1-sigma: m/s^2, rad/s
BIAS_TRACK_MAX = 4000  # epochs of bias estimates kept for the report


class BiasWatch:
    def __init__(self, fusion: Counter[str], start_gps_s: float) -> None:
        self.fusion = fusion  # the node's fusion counters (read only)
        self.start_gps_s = start_gps_s
        self.epochs = 0
        self.fused = 0
        self.rejected = 0
        self.offered = 0
        self.run = 0  # consecutive bad DGPS epochs
        self.last_t = -1e18  # when the bias uncertainty was last raised (GPS s)
        self.track: list[list[float]] = []  # [t, ba xyz, bg xyz] once per fused epoch

    def after_predict(self, t_s: float, est: Estimator, dgps_mode: bool) -> bool:
        """Judge the epochs fused since the last call; True when the bias uncertainty was
        raised now (``dgps_mode``: only DGPS innovations judge the IMU -- standalone ones are
        large from the GNSS errors themselves: SA, broadcast orbits; measured: inflating then
        worsened a later 30 s coast from 6.5 to 11.5 m)."""
        fz = self.fusion
        if fz["gnss_epochs_fused"] == self.epochs:
            return False
        self.epochs = fz["gnss_epochs_fused"]
        biases = est.bias_estimates()
        if biases is not None and len(self.track) < BIAS_TRACK_MAX:
            ba, bg = biases
            self.track.append([round(t_s - self.start_gps_s, 3)]
                              + [float(x) for x in ba] + [float(x) for x in bg])
        d_fused = fz["innovations_fused"] - self.fused
        d_rej = fz["innovations_rejected"] - self.rejected
        d_off = fz["pseudoranges_offered"] - self.offered
        self.fused, self.rejected, self.offered = (fz["innovations_fused"],
                                                   fz["innovations_rejected"],
                                                   fz["pseudoranges_offered"])
        # an IMU error shows on most ranges at once (a satellite fault on one: RAIM's business):
        # the epoch refused whole, or at least half of its innovations rejected
        bad = d_off > 0 and (d_fused == 0 or d_rej >= 0.5 * d_off)
        self.run = self.run + 1 if bad and dgps_mode else 0
        if (self.run >= BIAS_WATCH_EPOCHS and t_s - self.last_t >= BIAS_WATCH_HOLD_S
                and est.raise_bias_uncertainty(*BIAS_WATCH_INFLATE)):
            self.last_t = t_s
            self.run = 0
            return True
        return False
