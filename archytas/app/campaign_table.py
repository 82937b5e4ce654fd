"""The campaign table (one row per run, every figure; ``campaign.parquet`` and ``campaign.csv``)
and the per-cell summary of a sweep (time to alert, maximum error, protection-level bounding,
misleading and hazardously misleading counts).

Column types: a column whose values are all integers is int64, all numbers float64 (``inf`` kept:
an unavailable protection level), all booleans bool, anything else strings; a missing figure is
null (Parquet) or empty (CSV).  Columns: ``cell``, ``seed``, ``p.*``, the figures sorted by name,
``meta.*`` last.
"""

from __future__ import annotations

import csv
import math
import statistics
from pathlib import Path
from typing import Any

ID_COLUMNS = ("cell", "seed")


def columns(rows: list[dict[str, Any]]) -> list[str]:
    keys = {k for r in rows for k in r}
    params = sorted(k for k in keys if k.startswith("p."))
    meta = sorted(k for k in keys if k.startswith("meta."))
    rest = sorted(keys - set(ID_COLUMNS) - set(params) - set(meta))
    return [k for k in ID_COLUMNS if k in keys] + params + rest + meta


def figure_columns(rows: list[dict[str, Any]]) -> list[str]:
    """Every column but ``meta.*``: what two runs of one seed must agree on."""
    return [c for c in columns(rows) if not c.startswith("meta.")]


def _kind(values: list[Any]) -> str:
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return "bool"
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return "int"
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return "float"
    return "str"


def typed_columns(rows: list[dict[str, Any]]) -> dict[str, tuple[str, list[Any]]]:
    out = {}
    for c in columns(rows):
        vals = [r.get(c) for r in rows]
        kind = _kind(vals)
        if kind == "float":
            vals = [None if v is None else float(v) for v in vals]
        elif kind == "str":
            vals = [None if v is None else str(v) for v in vals]
        out[c] = (kind, vals)
    return out


def write_table(rows: list[dict[str, Any]], out_dir: Path) -> dict[str, str]:
    """``campaign.parquet`` (pyarrow) and ``campaign.csv``; returns their paths."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = sorted(rows, key=lambda r: (r.get("cell", 0), r.get("seed", 0)))
    cols = typed_columns(rows)
    types = {"bool": pa.bool_(), "int": pa.int64(), "float": pa.float64(), "str": pa.string()}
    table = pa.table({c: pa.array(v, type=types[k]) for c, (k, v) in cols.items()})
    pq_path = out_dir / "campaign.parquet"
    pq.write_table(table, pq_path)
    csv_path = out_dir / "campaign.csv"
    with open(csv_path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(list(cols))
        for i in range(len(rows)):
            w.writerow(["" if v[i] is None else (repr(v[i]) if k == "float" else v[i])
                        for k, v in cols.values()])
    return {"parquet": str(pq_path), "csv": str(csv_path)}


def read_table(path: Path) -> list[dict[str, Any]]:
    """The Parquet table back as rows (for tests and for the report)."""
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


def _finite(xs: list[Any]) -> list[float]:
    return [float(x) for x in xs if isinstance(x, (int, float)) and not isinstance(x, bool)
            and math.isfinite(x)]


def _med(xs: list[float]) -> float | None:
    return statistics.median(xs) if xs else None


def _sum(rows: list[dict], col: str) -> int | None:
    v = [r[col] for r in rows if isinstance(r.get(col), int) and not isinstance(r.get(col), bool)]
    return sum(v) if v else None


def estimators_in(rows: list[dict[str, Any]]) -> list[str]:
    return sorted({k.split(".", 1)[0] for r in rows for k in r
                   if k.endswith(".horizontal_95_m") and not k.startswith("gnss.")})


def cell_summary(rows: list[dict[str, Any]], cells: list[dict[str, Any]]) -> list[dict]:
    """Per cell and estimator, over that cell's seeds: H95/V95 median and worst, the maximum
    horizontal/vertical error of any run, the time to alert (median, worst, runs alerted), the
    protection-level bounding (the smallest per-run share of samples with error <= PL, per
    axis), and the misleading / hazardously misleading sample counts summed over runs."""
    out = []
    for cell in cells:
        rs = [r for r in rows if r.get("cell") == cell["index"]]
        tta = [r.get("time_to_alert_s") for r in rs]
        tta_f = _finite(tta)
        base = {"cell": cell["index"], "name": cell["name"], "params": cell["params"],
                "runs": len(rs),
                "time_to_alert_s": {"median": _med(tta_f), "max": max(tta_f) if tta_f else None,
                                    "alerted": len(tta_f),
                                    "with_fault": sum(r.get("fault_onset_s") is not None
                                                      for r in rs)}}
        per = {}
        for est in estimators_in(rs):
            h95 = _finite([r.get(f"{est}.horizontal_95_m") for r in rs])
            v95 = _finite([r.get(f"{est}.vertical_95_m") for r in rs])
            hmax = _finite([r.get(f"{est}.horizontal_max_m") for r in rs])
            vmax = _finite([r.get(f"{est}.vertical_max_m") for r in rs])
            e: dict[str, Any] = {
                "runs": len(h95),
                "h95_median_m": _med(h95), "h95_max_m": max(h95) if h95 else None,
                "v95_median_m": _med(v95), "v95_max_m": max(v95) if v95 else None,
                "horizontal_max_m": max(hmax) if hmax else None,
                "vertical_max_m": max(vmax) if vmax else None}
            for ax in ("horizontal", "vertical"):
                pre = f"{est}.integrity.{ax}."
                bound = _finite([r.get(pre + "pl_bounds_error_fraction") for r in rs])
                avail = _finite([r.get(pre + "availability") for r in rs])
                e[ax] = {"pl_bounds_error_fraction_min": min(bound) if bound else None,
                         "availability_min": min(avail) if avail else None,
                         "misleading": _sum(rs, pre + "misleading"),
                         "hazardously_misleading": _sum(rs, pre + "hazardously_misleading"),
                         "samples": _sum(rs, pre + "samples")}
            per[est] = e
        base["estimators"] = per
        out.append(base)
    return out
