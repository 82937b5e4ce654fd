"""Text, Markdown and HTML renderings of an evaluation (``evaluate.evaluate_run``'s dict).

``report.md`` references the PNGs beside it; ``report.html`` embeds them (base64) so that the one
file opens anywhere, offline.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

from archytas.runio import write_atomic
from ground_station import metrics


def _f(x, nd: int = 3) -> str:
    if x is None:
        return "-"
    try:
        return f"{float(x):.{nd}f}"
    except (TypeError, ValueError):
        return str(x)


def table_4_2_lines(res: dict) -> list[str]:
    t = res["tables"]["table_4_2"]
    lines = ["Mean (mu) and standard deviation (sigma) of x, y and z estimated position errors [m]",
             "(seed Table 4.2 layout; x = east, y = north, z = up)",
             f"{'':28s}{'X error':>11s}{'Y error':>11s}{'Z error':>11s}"]
    for r in t["rows"]:
        lines.append(f"{r['label']:28s}" + "".join(f"{_f(v, 4):>11s}" for v in r["values"]))
    return lines


def accuracy_lines(res: dict) -> list[str]:
    reqs = metrics.REQUIREMENTS
    head = f"{'estimator':16s}{'window':20s}{'H95 [m]':>9s}{'V95 [m]':>9s}{'NEES':>8s}"
    head += "".join(f"{r.name:>12s}" for r in reqs)
    lines = ["Navigation system error, 95 % (ICAO accuracy: " + "; ".join(
        f"{r.name} H {r.horizontal_95_m:g} m / V {r.vertical_95_m:g} m" for r in reqs) + ")", head]
    for a in res["tables"]["accuracy"]:
        row = (f"{a['estimator']:16s}{a['window']!s:20s}{_f(a['horizontal_95_m'], 2):>9s}"
               f"{_f(a['vertical_95_m'], 2):>9s}{_f(a['nees_mean'], 2):>8s}")
        row += "".join(f"{('meets' if a['meets_' + r.name] else 'fails'):>12s}" for r in reqs)
        lines.append(row)
    return lines


INTEGRITY_HEADER = ["estimator", "axis", "AL [m]", "samples", "nominal", "misleading",
                    "hazardously misleading", "unavailable", "availability", "median PL [m]",
                    "max PL [m]"]


def _integrity_cells(r: dict) -> list[str]:
    return [r["estimator"], r["axis"], _f(r["alert_limit_m"], 0), str(r["samples"]),
            str(r["nominal"]), str(r["misleading"]), str(r["hazardously_misleading"]),
            str(r["unavailable"]), _f(r["availability"], 4), _f(r["pl_median_m"], 2),
            _f(r["pl_max_m"], 2)]


def integrity_lines(res: dict) -> list[str]:
    rows = res["tables"].get("integrity") or []
    if not rows:
        return []
    title = (f"Integrity (Stanford diagram counts, operation {rows[0]['operation']}; "
             "PL = the nav computer's protection level, error = true error)")
    lines = [title, "".join(f"{h[:13]:>14s}" for h in INTEGRITY_HEADER)]
    lines += ["".join(f"{c:>14s}" for c in _integrity_cells(r)) for r in rows]
    return lines


def text_tables(res: dict) -> str:
    if not res["estimators"]:
        return "no nav_<estimator>.csv in the run folder: nothing to evaluate"
    return "\n".join(table_4_2_lines(res) + [""] + accuracy_lines(res) + [""]
                     + integrity_lines(res))


def _md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out


def markdown(res: dict, run_dir: Path) -> str:
    L = [f"# Navigation evaluation: {run_dir.name}", ""]
    w = res["evaluation_window"]
    L.append(f"Evaluated window: {w['kind']}"
             + (f" ({_f(w['start_s'], 1)} s to {_f(w['end_s'], 1)} s)" if "start_s" in w else "")
             + ". Errors are estimate minus truth in the scenario tangent plane (x = E, y = N, "
               "z = U).")
    L.append("")
    if not res["estimators"]:
        L.append("No `nav_<estimator>.csv` in this run folder.")
    L += ["## Mean and standard deviation per axis (seed Table 4.2 layout)", ""]
    L += _md_table(["", "X error [m]", "Y error [m]", "Z error [m]"],
                   [[r["label"].replace("mu", "μ").replace("sigma", "σ")]
                    + [_f(v, 4) for v in r["values"]] for r in res["tables"]["table_4_2"]["rows"]])
    L += ["", "## Accuracy against ICAO requirements (95 %)", ""]
    reqs = metrics.REQUIREMENTS
    L += _md_table(["estimator", "H95 [m]", "V95 [m]", "NEES mean"] + [r.name for r in reqs],
                   [[a["estimator"], _f(a["horizontal_95_m"], 2), _f(a["vertical_95_m"], 2),
                     _f(a["nees_mean"], 2)] + ["meets" if a["meets_" + r.name] else "fails"
                                               for r in reqs]
                    for a in res["tables"]["accuracy"]])
    L += [""] + [f"- {r.name}: horizontal {r.horizontal_95_m:g} m, vertical {r.vertical_95_m:g} m "
                 f"(95 %); alert limits HAL {r.hal_m:g} m, VAL {r.val_m:g} m. Source: {r.source}."
                 + (f" {r.note}." if r.note else "") for r in reqs]
    irows = res["tables"].get("integrity") or []
    if irows:
        L += ["",
              f"## Integrity: protection levels against the true error ({irows[0]['operation']})",
              ""]
        L += _md_table(INTEGRITY_HEADER, [_integrity_cells(r) for r in irows])
        legend = ("- nominal: error ≤ PL ≤ AL; misleading: PL < error ≤ AL with PL ≤ AL; "
                  "hazardously misleading: error > AL while PL ≤ AL; unavailable: PL > AL "
                  "(availability = share with PL ≤ AL). PL = max(snapshot slope RAIM, filter "
                  "K·σ), the one the nav computer's alarm uses.")
        L += ["", legend]
    for name, e in res["estimators"].items():
        L += ["", f"## {name}", ""]
        if "accuracy_within_alert_limits" in e:
            L += [("Accuracy (not integrity): time the true error stays within each "
                   "requirement's alert limits."), ""]
            L += _md_table(["requirement", "HAL [m]", "VAL [m]", "error within [s]", "fraction"],
                           [[k, _f(v["hal_m"], 1), _f(v["val_m"], 1),
                             _f(v["time_error_within_al_s"], 1),
                             _f(v["fraction_error_within_al"], 4)]
                            for k, v in e["accuracy_within_alert_limits"].items()])
        n = e.get("nees")
        if n and n.get("samples"):
            L += ["", f"3-D position NEES: mean {_f(n['mean'], 2)} over {n['samples']} samples "
                      f"(chi-square 95 % bounds of the mean for independent samples "
                      f"[{_f(n['bounds_95_mean_independent'][0], 2)}, "
                      f"{_f(n['bounds_95_mean_independent'][1], 2)}]); "
                      f"{_f(100 * n['fraction_in_per_sample_95'], 1)} % of samples inside the "
                      f"per-sample chi2(3) 95 % interval."]
        if "within_3sigma_fraction_enu" in e:
            L.append("Share of errors inside the nav computer's ±3σ (E, N, U): "
                     + ", ".join(_f(x, 4) for x in e["within_3sigma_fraction_enu"]) + ".")
        inn = e.get("innovations")
        if inn:
            L += ["", f"Innovations: {inn.get('records', 0)} records, {inn.get('fused', 0)} fused, "
                      f"{inn.get('rejected', 0)} rejected, mean test ratio "
                      f"{_f(inn.get('mean_test_ratio'))}."]
            per = inn.get("per_source") or {}
            if per:
                L += ["", "Innovations per source (seed Table 3.1 layout: μ and σ, metres):", ""]
                L += _md_table(
                    [""] + list(per),
                    [
                        ["μ"] + [_f(v["mean_m"], 4) for v in per.values()],
                        ["σ"] + [_f(v["std_m"], 3) for v in per.values()],
                    ],
                )
        if e.get("flags_seen"):
            L.append("")
            L.append("Estimator flags seen: " + ", ".join(f"`{f}`" for f in e["flags_seen"]) + ".")
        if "plots" in e:
            L += ["", f"![{name} position error]({e['plots']['error']})"]
            if "stanford" in e["plots"]:
                L += ["", f"![{name} Stanford diagrams]({e['plots']['stanford']})"]
    g = res.get("gnss") or {}
    if g.get("rover") or g.get("base"):
        L += ["", "## GNSS wires", ""]
        if g.get("rover"):
            L.append(f"Rover UBX frames: {g['rover']['frames']}; summary "
                     f"{g['rover'].get('summary')}.")
        if g.get("base"):
            L.append(f"Base RTCM 3 frames: {g['base']['frames']}.")
    L += ["", "## Figures", ""]
    for k, f in res.get("figures", {}).items():
        L.append(f"![{k}]({f})")
        L.append("")
    return "\n".join(L) + "\n"


def _md_to_html(md: str, run_dir: Path) -> str:
    """A small converter for the subset ``markdown()`` writes (headings, tables, images, lists)."""
    out, in_table = [], False
    for line in md.splitlines():
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if all(set(c) <= {"-"} for c in cells):
                continue
            if not in_table:
                out.append("<table>")
                in_table = True
                out.append("<tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in cells) + "</tr>")
            else:
                out.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
            continue
        if in_table:
            out.append("</table>")
            in_table = False
        if line.startswith("!["):
            alt, src = line[2:].split("](", 1)
            src = src.rstrip(")")
            p = run_dir / src
            if p.exists():
                b64 = base64.b64encode(p.read_bytes()).decode()
                out.append(f'<p><img alt="{html.escape(alt)}" '
                           f'src="data:image/png;base64,{b64}"></p>')
        elif line.startswith("#"):
            lvl = len(line) - len(line.lstrip("#"))
            out.append(f"<h{lvl}>{html.escape(line[lvl:].strip())}</h{lvl}>")
        elif line.startswith("- "):
            out.append(f"<li>{html.escape(line[2:])}</li>")
        elif line.strip():
            out.append(f"<p>{html.escape(line).replace('`', '')}</p>")
    if in_table:
        out.append("</table>")
    style = ("body{font-family:sans-serif;max-width:60em;margin:2em auto;color:#222}"
             "table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #bbb;"
             "padding:.2em .6em;text-align:right}th{background:#eee}img{max-width:100%}")
    return (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(run_dir.name)}"
        f"</title><style>{style}</style></head><body>\n" + "\n".join(out) + "\n</body></html>\n"
    )


def write_reports(run_dir: Path, res: dict) -> tuple[Path, Path]:
    md = markdown(res, run_dir)
    p_md, p_html = run_dir / "report.md", run_dir / "report.html"
    write_atomic(p_md, md)
    write_atomic(p_html, _md_to_html(md, run_dir))
    return p_md, p_html
