"""``report.html``: one self-contained page summarising a sweep folder.

The page holds, per method: the distributions of ``phi(T)``, of the coverage share at ``T``, of
the time to 90 % coverage and of the time per step (violins with a box of the quartiles inside),
the median and interquartile band of ``phi(t)`` and ``coverage(t)``, the collision rates, and a
table of medians with interquartile ranges. Charts are inline SVG and the only script (method
toggles) is inline: the file opens offline, from anywhere.

The page does not mislead: with fewer than :data:`~ergocover.viz._svg.POINTS_BELOW` runs a
violin shows its runs as points; shares never round to 0 or 1; the table names each method's
step engine (``engine``) and the page says when the times per step mix engines; and it says
that the peer methods move behind ergocover's safety layer.
"""

from __future__ import annotations

import datetime as _dt
import math
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ergocover.core.errors import OutputError
from ergocover.io.study import read_sweep
from ergocover.sim.results import atomic_write
from ergocover.viz._svg import Axes, color_of, data_range, esc, fmt, fmt_share, legend

REPORT_FILE = "report.html"
METHOD_ORDER = ("ergodic", "hedac", "mezic2011", "lawnmower", "random-walk")

# (column, title, axis label, log axis)
DISTRIBUTIONS = (
    ("phi_final", "Ergodic metric at T", "phi(T)", True),
    ("coverage_final", "Coverage share at T", "share of the free area seen", False),
    ("t_cov90", "Time to 90 % coverage", "t (s)", False),
    ("time_per_step_us", "Time per step", "microseconds", True),
)
# columns that are shares in [0, 1]: shown so that they never round to 0 or 1
SHARES = frozenset({"coverage_final"})
# what a row without an ``engine`` column (a table of an older version) says
UNKNOWN_ENGINE = "unknown"

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:24px;color:#222}
h1{font-size:22px;margin:0 0 4px} h2{font-size:17px;margin:28px 0 8px}
.meta{color:#666;font-size:13px} .grid{display:flex;flex-wrap:wrap;gap:12px}
figure{margin:0;border:1px solid #ddd;border-radius:6px;padding:6px;background:#fff}
figcaption{font-size:12px;color:#555;max-width:520px}
svg text.title{font-size:14px;font-weight:600} svg text.tick{font-size:11px;fill:#444}
svg text.label{font-size:12px;fill:#333} .hidden{display:none}
table{border-collapse:collapse;font-size:13px} th,td{border:1px solid #ccc;padding:4px 8px}
th{background:#f4f4f4} td.num{text-align:right;font-variant-numeric:tabular-nums}
.legend{display:flex;gap:14px;margin:6px 0;font-size:13px;flex-wrap:wrap}
.legend-item{cursor:pointer;user-select:none;padding:2px 6px;border-radius:4px;
border:1px solid #ccc}
.legend-item.off{opacity:.35;text-decoration:line-through}
.swatch{display:inline-block;width:12px;height:12px;margin-right:5px;border-radius:2px;
vertical-align:-1px} pre{background:#f7f7f7;padding:8px;white-space:pre-wrap;font-size:12px}
"""

_JS = """
(function(){
  'use strict';
  var items = document.querySelectorAll('.legend-item');
  function apply(){
    var off = {};
    document.querySelectorAll('.legend-item.off').forEach(function(el){
      off[el.dataset.name] = true; });
    document.querySelectorAll('svg [data-name]').forEach(function(el){
      el.classList.toggle('hidden', !!off[el.dataset.name]); });
    document.querySelectorAll('tr[data-name]').forEach(function(el){
      el.classList.toggle('hidden', !!off[el.dataset.name]); });
  }
  items.forEach(function(el){
    el.addEventListener('click', function(){
      var name = el.dataset.name;
      document.querySelectorAll('.legend-item[data-name="' + name + '"]').forEach(function(o){
        o.classList.toggle('off'); });
      apply();
    });
  });
  window.ergocoverReport = {toggle: function(name){
    var el = document.querySelector('.legend-item[data-name="' + name + '"]');
    if (el) { el.click(); } }};
})();
"""


def _column(rows: Sequence[dict[str, Any]], name: str) -> NDArray[np.float64]:
    out = []
    for r in rows:
        v = r.get(name)
        out.append(float(v) if isinstance(v, (int, float)) and v is not None else math.nan)
    return np.asarray(out, dtype=float)


def _quartiles(v: NDArray[np.float64]) -> tuple[float, float, float, int]:
    v = v[np.isfinite(v)]
    if v.size == 0:
        return (math.nan, math.nan, math.nan, 0)
    q = np.percentile(v, [25, 50, 75])
    return (float(q[1]), float(q[0]), float(q[2]), int(v.size))


def method_summary(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per method: runs, failures, medians and quartiles of the main metrics, collision rate.

    Parameters
    ----------
    rows
        The sweep table's rows (:func:`~ergocover.io.study.read_rows`); only ``ok`` rows enter
        the figures.

    Returns
    -------
    list of dict
        One entry per method (in :data:`METHOD_ORDER`, then others), with keys ``method``,
        ``runs``, ``failed``, ``<metric>`` = ``(median, q25, q75, n)`` for the metrics of
        :data:`DISTRIBUTIONS`, ``t90_reached`` (share of runs reaching 90 %), ``collision_rate``
        (share of runs with a sample inside an obstacle or two agents closer than twice their
        radius), ``inside_samples``, ``min_clearance``, ``min_agent_distance`` and
        ``engines`` (the step engines its successful runs ran on, sorted: ``"numba"``, the
        compiled kernel, or ``"numpy"``; :data:`UNKNOWN_ENGINE` for rows that do not say).
    """
    names = _methods(rows)
    out = []
    for m in names:
        mine = [r for r in rows if r.get("method") == m]
        ok = [r for r in mine if r.get("status") == "ok"]
        entry: dict[str, Any] = {"method": m, "runs": len(mine), "failed": len(mine) - len(ok)}
        for col, *_ in DISTRIBUTIONS:
            entry[col] = _quartiles(_column(ok, col))
        t90 = _column(ok, "t_cov90")
        entry["t90_reached"] = float(np.isfinite(t90).mean()) if ok else math.nan
        entry["collision_rate"] = (
            float(np.mean([bool(r.get("collision")) for r in ok])) if ok else math.nan
        )
        entry["inside_samples"] = int(np.nansum(_column(ok, "samples_inside_obstacles")))
        clear = _column(ok, "min_obstacle_clearance")
        entry["min_clearance"] = float(np.nanmin(clear)) if np.isfinite(clear).any() else math.nan
        dmin = _column(ok, "min_agent_distance")
        entry["min_agent_distance"] = (
            float(np.nanmin(dmin)) if np.isfinite(dmin).any() else math.nan
        )
        entry["engines"] = _engines(ok)
        out.append(entry)
    return out


def _engines(rows: Sequence[dict[str, Any]]) -> list[str]:
    """The step engines the rows ran on, sorted (:data:`UNKNOWN_ENGINE` for a row without)."""
    return sorted({str(r.get("engine") or UNKNOWN_ENGINE) for r in rows})


def _methods(rows: Sequence[dict[str, Any]]) -> list[str]:
    present = {str(r.get("method")) for r in rows}
    # in METHOD_ORDER, each method's bases together ("ergodic (cosine)", "ergodic (free-space)")
    rank = {m: i for i, m in enumerate(METHOD_ORDER)}
    return sorted(present, key=lambda m: (rank.get(m.split(" (")[0], len(rank)), m))


def _curve_bands(
    curves: Sequence[dict[str, Any]], key: str
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Common time grid and the ``(runs, points)`` values of ``key`` (None if no curves)."""
    series = [c for c in curves if c.get("t")]
    if not series:
        return None
    t_end = max(float(c["t"][-1]) for c in series)
    points = max(len(c["t"]) for c in series)
    grid = np.linspace(0.0, t_end, points)
    vals = []
    for c in series:
        t = np.asarray(c["t"], dtype=float)
        y = np.asarray([math.nan if v is None else v for v in c[key]], dtype=float)
        vals.append(np.interp(grid, t, y, left=math.nan, right=math.nan) if t.size > 1 else y)
    return grid, np.asarray(vals)


def _distribution_figure(
    rows: Sequence[dict[str, Any]], names: list[str], col: str, title: str, label: str, log: bool
) -> str:
    ok = [r for r in rows if r.get("status") == "ok"]
    values = {m: _column([r for r in ok if r.get("method") == m], col) for m in names}
    allv = np.concatenate([v for v in values.values()] or [np.zeros(0)])
    lo, hi = data_range(allv, log=log)
    # a time is the time of an engine: say under each method which one ran
    notes = (
        [" + ".join(_engines([r for r in ok if r.get("method") == m])) for m in names]
        if col == "time_per_step_us"
        else []
    )
    ax = Axes(
        (-0.6, len(names) - 0.4),
        (lo, hi),
        ylog=log,
        title=title,
        ylabel=label,
        categories=names,
        category_notes=notes,
    )
    number = fmt_share if col in SHARES else fmt
    for i, m in enumerate(names):
        ax.violin(i, values[m], color_of(m, i), m, number=number)
    if not np.isfinite(allv).any():
        ax.note("no run has a value (e.g. none reached 90 %)")
    return ax.svg(f"fig-{col.replace('_', '-')}")


def _band_figure(
    curves_by: dict[str, list[dict[str, Any]]], names: list[str], key: str, title: str, log: bool
) -> str:
    bands = {m: _curve_bands(curves_by.get(m, []), key) for m in names}
    allv = np.concatenate([b[1].ravel() for b in bands.values() if b is not None] or [np.zeros(0)])
    t_end = max([float(b[0][-1]) for b in bands.values() if b is not None] or [1.0])
    lo, hi = data_range(allv, log=log, pad=0.02)
    if not log:
        lo, hi = min(lo, 0.0), max(hi, 1.0) if key == "coverage" else hi
    ax = Axes(
        (0.0, t_end or 1.0),
        (lo, hi),
        ylog=log,
        title=title,
        xlabel="t (s)",
        ylabel=key if key != "phi" else "phi(t)",
    )
    for i, m in enumerate(names):
        b = bands[m]
        if b is None:
            continue
        grid, v = b
        with warnings.catch_warnings():  # all-NaN columns (phi at t = 0) are expected
            warnings.simplefilter("ignore", RuntimeWarning)
            q25, q50, q75 = np.nanpercentile(v, [25, 50, 75], axis=0)
        ax.band(grid, q25, q75, color_of(m, i), m)
        ax.line(grid, q50, color_of(m, i), m)
    return ax.svg(f"fig-{key}-curve")


def _collision_figure(summary: list[dict[str, Any]], names: list[str]) -> str:
    rates = [s["collision_rate"] for s in summary]
    top = max([r for r in rates if math.isfinite(r)] or [0.0])
    ax = Axes(
        (-0.6, len(names) - 0.4),
        (0.0, max(0.05, min(1.0, top * 1.15 + 0.01))),
        title="Collision rate (share of runs)",
        ylabel="runs with a collision",
        categories=names,
    )
    for i, s in enumerate(summary):
        ax.bar(i, s["collision_rate"], color_of(s["method"], i), s["method"])
    return ax.svg("fig-collisions")


def _cell(q: tuple[float, float, float, int], share: bool = False) -> str:
    med, a, b, n = q
    if n == 0:
        return '<td class="num">n/a</td>'
    f = fmt_share if share else fmt
    return f'<td class="num">{f(med)} <small>[{f(a)}, {f(b)}]</small></td>'


def _percent(share: float) -> str:
    text = fmt_share(share, 100.0)
    return text if text == "n/a" else f"{text} %"


def _table(summary: list[dict[str, Any]]) -> str:
    head = (
        "<tr><th>method</th><th>runs</th><th>failed</th><th>phi(T)</th>"
        "<th>coverage at T</th><th>time to 90 % (s)</th><th>reached 90 %</th>"
        "<th>collision rate</th><th>min clearance</th><th>min agent distance</th>"
        "<th>engine</th><th>time per step (us)</th></tr>"
    )
    body = []
    for s in summary:
        body.append(
            f'<tr data-name="{esc(s["method"])}"><td>{esc(s["method"])}</td>'
            f'<td class="num">{s["runs"]}</td><td class="num">{s["failed"]}</td>'
            f"{_cell(s['phi_final'])}{_cell(s['coverage_final'], share=True)}"
            f"{_cell(s['t_cov90'])}"
            f'<td class="num">{_percent(s["t90_reached"])}</td>'
            f'<td class="num">{_percent(s["collision_rate"])}</td>'
            f'<td class="num">{fmt(s["min_clearance"])}</td>'
            f'<td class="num">{fmt(s["min_agent_distance"])}</td>'
            f'<td class="engine">{esc(" + ".join(s["engines"]))}</td>'
            f"{_cell(s['time_per_step_us'])}</tr>"
        )
    return (
        f'<table id="summary-table"><thead>{head}</thead><tbody>{"".join(body)}</tbody></table>'
        "<p class='meta'>Medians with the interquartile range [25 %, 75 %] over the successful "
        "runs; time to 90 % over the runs that reached it; shares are never rounded to 0 or 1 "
        "(0.99996 shows as 0.9999). The engine is the step kernel the runs ran on: numba, the "
        "compiled kernel, or numpy.</p>"
    )


def _engine_note(rows: Sequence[dict[str, Any]], names: list[str]) -> str:
    """What the time-per-step figures compare: one engine for all, or which ran on which."""
    ok = [r for r in rows if r.get("status") == "ok"]
    every = _engines(ok)
    if len(every) == 1:
        return (
            f"<p class='meta' id='engine-note'>Every run stepped on the same engine "
            f"({esc(every[0])}): the times per step compare the methods.</p>"
        )
    per = "; ".join(
        f"{esc(m)}: {esc(' + '.join(_engines([r for r in ok if r.get('method') == m])))}"
        for m in names
    )
    return (
        "<p class='meta' id='engine-note'><b>The times per step mix engines</b> ("
        f"{per}): numba is the compiled kernel, numpy the array code, so the times compare "
        "engines as well as methods. Set <code>simulation.engine: numpy</code> in the sweep's "
        "<code>set</code> to time every method on the same engine.</p>"
    )


def _peer_note(names: list[str]) -> str:
    """The peers move behind our safety layer: their safety figures are the layer's."""
    peers = [m for m in names if m.split(" (")[0] != "ergodic"]
    if not peers:
        return ""
    return (
        "<p class='meta' id='peer-note'><b>The peer methods run behind ergocover's safety "
        f"layer</b> ({esc(', '.join(peers))}): each proposes velocities, and the same "
        "obstacle, wall and pair filters as the ergodic controller's adjust them before they "
        "move. "
        "Their collision rates and clearances are those of the layer, not of the methods as "
        "published; their coverage and phi are those of the filtered motion.</p>"
    )


def _by_basis(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows whose sweep varied the basis, named ``method (basis)``: the bases are compared,
    not pooled (their phi are not even the same metric)."""
    kinds = {str(r.get("basis_kind")) for r in rows if r.get("basis_kind")}
    if len(kinds) < 2:
        return rows
    return [
        {**r, "method": f"{r['method']} ({r['basis_kind']})"} if r.get("basis_kind") else r
        for r in rows
    ]


def _sweep_name(out: Path) -> str:
    path = out / "sweep.yaml"
    if path.exists():
        first = path.read_text().split("\n", 1)[0]
        if first.startswith("name: "):
            return first.removeprefix("name: ").strip()
    return out.name


def build_report(out: Path, title: str | None = None) -> str:
    """The HTML of the report of sweep folder ``out``.

    Parameters
    ----------
    out
        The sweep folder (``runs.parquet`` and the curves).
    title
        The report's name; default the ``name`` of its ``sweep.yaml``, else the folder's name.

    Returns
    -------
    str
        A self-contained HTML page.

    Raises
    ------
    OutputError
        If the folder has no sweep table, or a damaged one (see
        :func:`~ergocover.io.study.read_sweep`).
    """
    out = Path(out)
    rows, curve_rows = read_sweep(out)
    rows = _by_basis(rows)
    curves = {c["run_id"]: c for c in curve_rows}
    names = _methods(rows)
    summary = method_summary(rows)
    ok = [r for r in rows if r.get("status") == "ok"]
    curves_by: dict[str, list[dict[str, Any]]] = {m: [] for m in names}
    for r in ok:
        c = curves.get(r["run_id"])
        if c is not None:
            curves_by[str(r["method"])].append(c)
    name = title or _sweep_name(out)
    figures = [
        _distribution_figure(rows, names, col, t, label, log)
        for col, t, label, log in DISTRIBUTIONS
    ]
    figures.insert(2, _band_figure(curves_by, names, "phi", "phi(t): median and quartiles", True))
    figures.insert(
        3, _band_figure(curves_by, names, "coverage", "coverage(t): median and quartiles", False)
    )
    figures.append(_collision_figure(summary, names))
    failed = [r for r in rows if r.get("status") != "ok"]
    fail_html = (
        "<p>None.</p>"
        if not failed
        else "<ul>"
        + "".join(
            f"<li><b>run {esc(r.get('index'))}</b> ({esc(r.get('method'))}): "
            f"<pre>{esc(r.get('error'))}</pre></li>"
            for r in failed[:200]
        )
        + "</ul>"
    )
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    figs = "".join(f'<figure class="figure">{f}</figure>' for f in figures)
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>ergocover report: {esc(name)}</title><style>{_CSS}</style></head><body>"
        f"<h1>Sweep report: {esc(name)}</h1>"
        f"<p class='meta'>{len(rows)} runs ({len(ok)} ok, {len(failed)} failed), "
        f"{len(names)} methods; folder {esc(out.resolve())}; written {stamp}.</p>"
        f"<div id='methods'>{legend(names)}</div>{_peer_note(names)}"
        f"<h2>Distributions and time courses</h2>{_engine_note(rows, names)}"
        f"<div class='grid'>{figs}</div>"
        f"<h2>Medians</h2>{_table(summary)}"
        f"<h2>Failed runs</h2><div id='failures'>{fail_html}</div>"
        f"<script>{_JS}</script></body></html>"
    )


def write_report(out: Path, path: Path | None = None) -> Path:
    """Write the report of the sweep folder ``out`` (see :func:`build_report`), atomically.

    Parameters
    ----------
    out
        The sweep folder.
    path
        The file to write; default ``out/report.html``.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    OutputError
        If the folder has no sweep table or the file cannot be written.
    """
    out = Path(out)
    text = build_report(out).encode()
    target = Path(path) if path is not None else out / REPORT_FILE

    def writer(fh: Any) -> None:
        fh.write(text)

    try:
        atomic_write(target, writer)
    except OSError as err:
        raise OutputError(f"{target}: cannot write the report ({err})") from None
    return target
