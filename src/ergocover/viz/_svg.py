"""A very small SVG chart kit for self-contained HTML pages (no plotting library, no network).

Charts are strings of inline SVG: axes with linear or logarithmic ticks, lines, shaded bands,
violins with a box inside, and bars, each element carrying ``data-*`` attributes so that pages
and tests can find them.
"""

from __future__ import annotations

import html
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

METHOD_COLORS = {
    "ergodic": "#1f77b4",
    "hedac": "#d62728",
    "mezic2011": "#2ca02c",
    "lawnmower": "#9467bd",
    "random-walk": "#ff7f0e",
}
#: Below this many values a violin shows the values as points, not a smoothed density.
POINTS_BELOW = 10
_FALLBACK = ("#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")


def color_of(name: str, index: int = 0) -> str:
    """A stable colour per method name."""
    return METHOD_COLORS.get(name, _FALLBACK[index % len(_FALLBACK)])


def esc(text: object) -> str:
    """HTML-escape ``text``."""
    return html.escape(str(text), quote=True)


def fmt(value: float, digits: int = 3) -> str:
    """A short number: ``1.23e-04``, ``0.456``, ``12.3``; ``n/a`` for NaN."""
    if value is None or not math.isfinite(value):
        return "n/a"
    if value == 0:
        return "0"
    a = abs(value)
    if a < 1e-2 or a >= 1e5:
        return f"{value:.{digits - 1}e}"
    if a >= 10**digits:
        return f"{value:.0f}"
    return f"{value:.{digits}g}"


def fmt_share(value: float, scale: float = 1.0, digits: int = 4) -> str:
    """A share in ``[0, 1]`` (times ``scale``: 100 for a percentage) that never rounds to its
    ends: ``"1"`` (``"100"``) only when the share is exactly 1, ``"0"`` only when it is 0.

    Parameters
    ----------
    value
        The share.
    scale
        What a share of 1 shows as (1, or 100 for a percentage).
    digits
        Significant digits; a share just below 1 is cut (floored) at this many instead of
        rounded up: 0.99996 shows as ``0.9999``.

    Returns
    -------
    str
        The number, or ``n/a`` for NaN.
    """
    if value is None or not math.isfinite(value):
        return "n/a"
    if value == 0 or value == 1:
        return f"{value * scale:g}"
    v = value * scale
    text = f"{v:.{digits}g}"
    if 0 < value < 1 and float(text) >= scale:  # would show the full share
        decimals = digits - math.floor(math.log10(scale))
        cut = math.floor(v * 10**decimals) / 10**decimals
        text = f"{cut:.{decimals}f}"
    return text


def nice_ticks(lo: float, hi: float, count: int = 5) -> list[float]:
    """Round tick values covering ``[lo, hi]`` (1, 2, 5 times a power of ten apart)."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo]
    raw = (hi - lo) / max(count, 1)
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw)
    start = math.ceil(lo / step - 1e-9) * step
    ticks = []
    v = start
    while v <= hi + 1e-9 * step:
        ticks.append(round(v, 12))
        v += step
    return ticks


def log_ticks(lo: float, hi: float) -> list[float]:
    """Ticks of a log axis over ``[lo, hi]``: powers of ten, with 2 and 5 times them (or
    round linear ticks) when the range spans less than two decades."""
    a, b = math.floor(math.log10(lo)), math.ceil(math.log10(hi))
    step = max(1, (b - a) // 6)
    ticks = [10.0**e for e in range(a, b + 1, step)]
    inside = [t for t in ticks if lo <= t <= hi]
    if len(inside) >= 2:
        return ticks
    more = sorted(m * 10.0**e for e in range(a, b + 1) for m in (1, 2, 5))
    inside = [t for t in more if lo <= t <= hi]
    if len(inside) >= 2:
        return inside
    return [t for t in nice_ticks(lo, hi, 4) if t > 0]


@dataclass
class Axes:
    """A plot area mapping data to SVG pixels.

    Parameters
    ----------
    xlim, ylim
        Data ranges (positive for a log axis).
    xlog, ylog
        Logarithmic axes.
    categories
        Names of the ticks ``0, 1, ...`` of a categorical x axis.
    category_notes
        A second, smaller line under each category (e.g. the engine a method ran on).
    """

    xlim: tuple[float, float]
    ylim: tuple[float, float]
    width: int = 520
    height: int = 300
    xlog: bool = False
    ylog: bool = False
    title: str = ""
    xlabel: str = ""
    ylabel: str = ""
    categories: Sequence[str] = ()
    category_notes: Sequence[str] = ()
    margin: tuple[int, int, int, int] = (34, 16, 46, 64)  # top, right, bottom, left
    parts: list[str] = field(default_factory=list)

    def _t(self, v: float, lo: float, hi: float, log: bool) -> float:
        if log:
            v, lo, hi = (math.log10(max(x, 1e-300)) for x in (v, lo, hi))
        return 0.5 if hi == lo else (v - lo) / (hi - lo)

    def px(self, x: float) -> float:
        """Pixel abscissa of ``x``."""
        _, right, _, left = self.margin
        return left + self._t(x, *self.xlim, self.xlog) * (self.width - left - right)

    def py(self, y: float) -> float:
        """Pixel ordinate of ``y``."""
        top, _, bottom, _ = self.margin
        return top + (1 - self._t(y, *self.ylim, self.ylog)) * (self.height - top - bottom)

    def line(
        self, xs: ArrayLike, ys: ArrayLike, color: str, name: str = "", width: float = 2
    ) -> None:
        """A polyline; NaN points break it."""
        pts = [
            (self.px(float(x)), self.py(float(y)))
            for x, y in zip(np.asarray(xs, float), np.asarray(ys, float))
            if math.isfinite(x) and math.isfinite(y) and (not self.ylog or y > 0)
        ]
        if len(pts) < 2:
            return
        d = " ".join(f"{x:.1f},{y:.1f}" for x, y in pts)
        self.parts.append(
            f'<polyline class="series" data-name="{esc(name)}" fill="none" stroke="{color}" '
            f'stroke-width="{width}" points="{d}"/>'
        )

    def band(self, xs: ArrayLike, lo: ArrayLike, hi: ArrayLike, color: str, name: str = "") -> None:
        """A shaded band between ``lo`` and ``hi``."""
        x = np.asarray(xs, float)
        a, b = np.asarray(lo, float), np.asarray(hi, float)
        ok = np.isfinite(x) & np.isfinite(a) & np.isfinite(b)
        if self.ylog:
            ok &= (a > 0) & (b > 0)
        if ok.sum() < 2:
            return
        up = [f"{self.px(u):.1f},{self.py(v):.1f}" for u, v in zip(x[ok], b[ok])]
        down = [f"{self.px(u):.1f},{self.py(v):.1f}" for u, v in zip(x[ok][::-1], a[ok][::-1])]
        self.parts.append(
            f'<polygon class="band" data-name="{esc(name)}" fill="{color}" fill-opacity="0.18" '
            f'stroke="none" points="{" ".join(up + down)}"/>'
        )

    def violin(
        self,
        x: float,
        values: ArrayLike,
        color: str,
        name: str,
        half: float = 0.38,
        number: Callable[[float], str] = fmt,
    ) -> None:
        """A violin (Gaussian kernel density, in log space on a log axis) with a box inside;
        below :data:`POINTS_BELOW` values the values themselves as points instead of a density.

        The box marks the quartiles of the values (the table's); the density is smoothed in
        log space on a log axis. A density of a handful of runs would draw a shape the data do
        not have, so with fewer than :data:`POINTS_BELOW` values each one is a dot
        (``circle.point``, spread across the box's width in the values' order) over the box.
        ``number`` formats the values of the tooltips (:func:`fmt_share` for shares).
        """
        v = np.asarray(values, float)
        v = v[np.isfinite(v)]
        if self.ylog:
            v = v[v > 0]
        if v.size == 0:
            return
        s = np.log10(v) if self.ylog else v
        # the box's quartiles of the values themselves, as the report's table gives them (in
        # log space an even count's median would be the geometric mean of the middle two)
        vals = np.percentile(v, [0, 25, 50, 75, 100])
        lo, hi = float(s.min()), float(s.max())
        spread = hi - lo
        if v.size >= POINTS_BELOW and spread > 0:
            bw = 1.06 * max(float(np.std(s)), spread / 50) * v.size ** (-0.2)
            grid = np.linspace(lo, hi, 60)  # cut at the data, as the box whiskers
            dens = np.exp(-0.5 * ((grid[:, None] - s[None]) / bw) ** 2).sum(axis=1)
            dens = dens / dens.max() * half
            ys = 10.0**grid if self.ylog else grid
            left = [f"{self.px(x - d):.1f},{self.py(g):.1f}" for g, d in zip(ys, dens)]
            right = [f"{self.px(x + d):.1f},{self.py(g):.1f}" for g, d in zip(ys[::-1], dens[::-1])]
            self.parts.append(
                f'<polygon class="violin" data-name="{esc(name)}" fill="{color}" '
                f'fill-opacity="0.25" stroke="{color}" points="{" ".join(left + right)}"/>'
            )
        w = half * 0.35
        x0, x1 = self.px(x - w), self.px(x + w)
        y25, y50, y75 = self.py(vals[1]), self.py(vals[2]), self.py(vals[3])
        xc = self.px(x)
        self.parts.append(
            f'<g class="box" data-name="{esc(name)}" data-median="{float(vals[2])!r}" '
            f'data-n="{v.size}"><line x1="{xc:.1f}" x2="{xc:.1f}" y1="{self.py(vals[0]):.1f}" '
            f'y2="{self.py(vals[4]):.1f}" stroke="{color}"/><rect x="{x0:.1f}" '
            f'y="{min(y25, y75):.1f}" width="{x1 - x0:.1f}" height="{abs(y25 - y75):.1f}" '
            f'fill="white" stroke="{color}" stroke-width="1.5"/><line x1="{x0:.1f}" '
            f'x2="{x1:.1f}" y1="{y50:.1f}" y2="{y50:.1f}" stroke="{color}" stroke-width="2.5"/>'
            f"<title>{esc(name)}: median {number(vals[2])}, IQR {number(vals[1])} to "
            f"{number(vals[3])}"
            f", n = {v.size}</title></g>"
        )
        if v.size < POINTS_BELOW:
            offsets = np.linspace(-w, w, v.size + 2)[1:-1]
            self.parts.extend(
                f'<circle class="point" data-name="{esc(name)}" data-value="{float(value)!r}" '
                f'cx="{self.px(x + dx):.1f}" cy="{self.py(float(value)):.1f}" r="3" '
                f'fill="{color}" stroke="white" stroke-width="0.8"><title>{esc(name)}: '
                f"{number(float(value))}</title></circle>"
                for dx, value in zip(offsets, v)
            )

    def bar(self, x: float, height: float, color: str, name: str, half: float = 0.3) -> None:
        """A bar from the axis floor to ``height``."""
        if not math.isfinite(height):
            return
        base = self.ylim[0]
        y0, y1 = self.py(base), self.py(max(height, base))
        self.parts.append(
            f'<rect class="bar" data-name="{esc(name)}" data-value="{height:.6g}" '
            f'x="{self.px(x - half):.1f}" y="{min(y0, y1):.1f}" '
            f'width="{self.px(x + half) - self.px(x - half):.1f}" height="{abs(y0 - y1):.1f}" '
            f'fill="{color}" fill-opacity="0.8"><title>{esc(name)}: {fmt(height)}</title></rect>'
        )

    def note(self, text: str) -> None:
        """A message in the middle of the plot area (e.g. when there is nothing to draw)."""
        top, right, bottom, left = self.margin
        self.parts.append(
            f'<text class="note" x="{(left + self.width - right) / 2:.0f}" '
            f'y="{(top + self.height - bottom) / 2:.0f}" text-anchor="middle">{esc(text)}</text>'
        )

    def svg(self, fig_id: str) -> str:
        """The chart as an ``<svg>`` element with axes, ticks and labels."""
        top, right, bottom, left = self.margin
        w, h = self.width, self.height
        out = [
            f'<svg id="{esc(fig_id)}" class="chart" xmlns="http://www.w3.org/2000/svg" '
            f'viewBox="0 0 {w} {h}" width="{w}" height="{h}" role="img" '
            f'aria-label="{esc(self.title)}">',
            f'<text x="{w / 2:.0f}" y="18" text-anchor="middle" class="title">{esc(self.title)}'
            "</text>",
            f'<rect x="{left}" y="{top}" width="{w - left - right}" height="{h - top - bottom}" '
            'fill="none" stroke="#999"/>',
        ]
        if self.categories:
            for i, c in enumerate(self.categories):
                out.append(
                    f'<text x="{self.px(i):.1f}" y="{h - bottom + 16}" text-anchor="middle" '
                    f'class="tick">{esc(c)}</text>'
                )
            for i, note in enumerate(self.category_notes):
                out.append(
                    f'<text x="{self.px(i):.1f}" y="{h - bottom + 29}" text-anchor="middle" '
                    f'class="tick category-note" data-index="{i}">{esc(note)}</text>'
                )
        else:
            xt = log_ticks(*self.xlim) if self.xlog else nice_ticks(*self.xlim)
            for t in xt:
                if self.xlim[0] - 1e-12 <= t <= self.xlim[1] + 1e-12:
                    x = self.px(t)
                    out.append(
                        f'<line x1="{x:.1f}" x2="{x:.1f}" y1="{h - bottom}" y2="{h - bottom + 4}" '
                        f'stroke="#666"/><text x="{x:.1f}" y="{h - bottom + 16}" '
                        f'text-anchor="middle" class="tick">{fmt(t, 2)}</text>'
                    )
        yt = log_ticks(*self.ylim) if self.ylog else nice_ticks(*self.ylim)
        for t in yt:
            if self.ylim[0] * (1 - 1e-9) <= t <= self.ylim[1] * (1 + 1e-9) + 1e-12:
                y = self.py(t)
                out.append(
                    f'<line x1="{left - 4}" x2="{w - right}" y1="{y:.1f}" y2="{y:.1f}" '
                    f'stroke="#eee"/><text x="{left - 6}" y="{y + 4:.1f}" text-anchor="end" '
                    f'class="tick">{fmt(t, 2)}</text>'
                )
        clip = f"clip-{esc(fig_id)}"
        out.append(
            f'<clipPath id="{clip}"><rect x="{left}" y="{top}" width="{w - left - right}" '
            f'height="{h - top - bottom}"/></clipPath><g clip-path="url(#{clip})">'
        )
        out.extend(self.parts)
        out.append("</g>")
        out.append(
            f'<text x="{(left + w - right) / 2:.0f}" y="{h - 8}" text-anchor="middle" '
            f'class="label">{esc(self.xlabel)}</text>'
            f'<text transform="translate(14,{(top + h - bottom) / 2:.0f}) rotate(-90)" '
            f'text-anchor="middle" class="label">{esc(self.ylabel)}</text></svg>'
        )
        return "".join(out)


def data_range(values: ArrayLike, log: bool = False, pad: float = 0.05) -> tuple[float, float]:
    """A padded ``(lo, hi)`` of the finite (positive, for ``log``) values; ``(0, 1)`` if none."""
    v = np.asarray(values, float).ravel()
    v = v[np.isfinite(v)]
    if log:
        v = v[v > 0]
        if v.size == 0:
            return (1e-3, 1.0)
        lo, hi = float(v.min()), float(v.max())
        if hi <= lo:
            return (lo / 2, hi * 2)
        f = (hi / lo) ** pad
        return (lo / f, hi * f)
    if v.size == 0:
        return (0.0, 1.0)
    lo, hi = float(v.min()), float(v.max())
    if hi <= lo:
        return (lo - 0.5, hi + 0.5)
    d = (hi - lo) * pad
    return (lo - d, hi + d)


def legend(names: Sequence[str]) -> str:
    """A colour legend as HTML."""
    items = "".join(
        f'<span class="legend-item" data-name="{esc(n)}"><span class="swatch" '
        f'style="background:{color_of(n, i)}"></span>{esc(n)}</span>'
        for i, n in enumerate(names)
    )
    return f'<div class="legend">{items}</div>'
