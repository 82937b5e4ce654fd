"""The navigation computer's run report (``reports/nav_computer.json``, ``nav_replay_<tag>.json``):
what it received, fused, rejected and flagged, its cost and whether a replay reproduces it."""

from __future__ import annotations

import resource
import time
from dataclasses import asdict
from typing import TYPE_CHECKING, Any

import numpy as np

from nav_computer.integrity import K_H_PA, K_V_PA, P_FA, P_MD

if TYPE_CHECKING:
    from nav_computer.core import NavComputer


def integrity(nc: NavComputer) -> dict[str, Any]:
    al = nc.integrity.limits
    rows = nc.pl_rows
    n = rows["rows"]
    return {"operation": al.operation, "hal_m": al.hal_m, "val_m": al.val_m,
            "limits_source": al.source, "p_fa": P_FA, "p_md": P_MD, "k_h": K_H_PA,
            "k_v": K_V_PA, "rows": n,
            "h_availability": rows["h_available"] / n if n else None,
            "v_availability": rows["v_available"] / n if n else None,
            "alarms": sum(1 for e in nc.events
                          if e["kind"].startswith("integrity:") and "pl_alarm:on" in e["kind"])}


def not_reproducible_because(nc: NavComputer) -> list[str]:
    reasons = []
    if sum(nc.horizon.late.values()):
        reasons.append("items arrived behind the fusion horizon")
    if nc.param_changes:
        reasons.append("parameters changed at run time")
    if nc.restart:
        reasons.append(f"process restarted ({nc.restart}): warm start from the wires at an "
                       "arbitrary point, the killed process's state is lost")
    return reasons


def build(nc: NavComputer) -> dict[str, Any]:
    h = nc.horizon
    wall = ((nc.wall1 if nc.wall1 is not None else time.perf_counter()) - nc.wall0
            if nc.wall0 else 0.0)
    span = (h.newest_imu_s - nc.t_first_imu
            if h.newest_imu_s is not None and nc.t_first_imu is not None else 0.0)
    cost = np.array(nc.imu_cost_ns, dtype=float) / 1e3
    reasons = not_reproducible_because(nc)
    mav = nc.mav
    prop = nc.prop
    return {
        "estimator": nc.name,
        "tag": nc.tag,
        "estimator_config": {k: (list(v) if isinstance(v, tuple) else v)
                             for k, v in asdict(nc.params.est).items()},
        "wires": {"can": nc.imu_drv.report(), "ubx": nc.ubx_drv.report(),
                  "rtcm": nc.rtcm_drv.report()},
        "horizon": {"delay_s": h.delay_s, "late": dict(h.late), "late_examples": h.late_examples,
                    "overflow": dict(h.overflow), "released": dict(h.released),
                    "pushed": dict(h.pushed)},
        "fusions": dict(nc.fusion),
        "exclusions": dict(nc.modes.exclusions),
        "dgps": {**nc.dgps.stats.__dict__},
        "mode_changes": [e for e in nc.events if e["kind"].startswith("mode:")],
        "events": nc.events,
        "final_mode": nc.mode,
        "nav_rows": nc.files.nav_rows,
        "write_error": nc.files.write_error,
        "innovation_rows": nc.files.innovation_rows,
        "sim_span_s": span,
        "wall_s": wall,
        "real_time_factor": (span / wall) if wall > 0 else None,
        "imu_sample_cost_us": {
            "p50": float(np.percentile(cost, 50)) if cost.size else None,
            "p99": float(np.percentile(cost, 99)) if cost.size else None,
        },
        "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "mavlink_sent": dict(mav.counts) if mav else {},
        "mavlink_links": mav.link_report() if mav else [],
        "mavlink_received": dict(mav.rx_counts) if mav else {},
        "mavlink_gcs": mav.gcs_report() if mav else {},
        "param_changes": [list(c) for c in nc.param_changes],
        "reproducible_by_replay": not reasons,
        "not_reproducible_because": reasons,
        "restart": nc.restart,
        "wire_state": dict(nc.watchdog.state),
        "mavlink_auth": mav.auth.stats() if mav else {},
        "fault_commands": dict(nc.fault_commands),
        "integrity": integrity(nc),
        "imu_checks": {**nc.imu_checks.report(), "gaps_spanned": prop.gaps,
                       "gap_max_s": prop.gap_max_s,
                       "bias_track_t_ba_bg": nc.bias_watch.track,
                       "unmeasured_s": nc.estimator.unmeasured_s()},
        **nc.estimator.report_extra(nc.start_gps_s),
    }
