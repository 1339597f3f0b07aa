"""report.html and view.html in headless Chromium: every figure and control is present, the
slider moves the agents, clicks work, and the pages log no JavaScript error (and load nothing
from the network)."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ergocover.io.study import run_sweep
from ergocover.io.sweep import expand, load_sweep
from ergocover.viz.report import write_report
from ergocover.viz.view import write_view

NUMPY = "simulation.engine=numpy"

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
if CHROMIUM is None:
    pytest.skip(
        "headless Chromium is not installed (Debian: apt-get install chromium)",
        allow_module_level=True,
    )
playwright = pytest.importorskip(
    "playwright.sync_api", reason="the playwright package (dev extra) is not installed"
)

ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with playwright.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sweep")
    spec, base = load_sweep("tiny")
    run_sweep(expand(spec, base), out, workers=0, spec=spec, keep_results=True)
    return out


def _open(browser: Any, path: Path) -> tuple[Any, list[str], list[str]]:
    page = browser.new_page()
    errors: list[str] = []
    requests: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("request", lambda r: requests.append(r.url))
    page.goto(path.resolve().as_uri())
    page.wait_for_load_state("load")
    return page, errors, requests


def test_report_has_every_figure_and_no_js_error(browser: Any, sweep_dir: Path) -> None:
    path = write_report(sweep_dir)
    page, errors, requests = _open(browser, path)
    for fig in (
        "fig-phi-final",
        "fig-coverage-final",
        "fig-phi-curve",
        "fig-coverage-curve",
        "fig-t-cov90",
        "fig-time-per-step-us",
        "fig-collisions",
    ):
        assert page.locator(f"svg#{fig}").count() == 1, fig
        assert page.locator(f"svg#{fig}").bounding_box()["width"] > 100
    methods = ["ergodic", "hedac", "mezic2011", "lawnmower", "random-walk"]
    # one violin box per method in the phi(T) figure, one median line per method in phi(t)
    boxes = page.locator("svg#fig-phi-final g.box")
    assert sorted(boxes.evaluate_all("els => els.map(e => e.dataset.name)")) == sorted(methods)
    lines = page.locator("svg#fig-phi-curve polyline.series")
    assert lines.count() == 5
    assert page.locator("svg#fig-coverage-curve polygon.band").count() == 5
    assert page.locator("svg#fig-collisions rect.bar").count() == 5
    rows = page.locator("#summary-table tbody tr")
    assert rows.count() == 5
    assert "n/a" not in rows.nth(0).inner_text().split("\t")[3]  # phi(T) median is a number
    # the legend toggles hide a method everywhere, and bring it back
    page.click(".legend-item[data-name='hedac']")
    assert page.locator("svg#fig-phi-curve polyline.series.hidden").count() == 1
    assert page.locator("#summary-table tr[data-name='hedac']").is_hidden()
    page.click(".legend-item[data-name='hedac']")
    assert page.locator("svg .hidden").count() == 0
    assert errors == []
    assert all(u.startswith("file://") for u in requests), requests


@pytest.mark.long
def test_view_controls_move_the_agents(browser: Any, sweep_dir: Path, tmp_path: Path) -> None:
    path = write_view(sweep_dir, tmp_path / "view.html", run="1")
    page, errors, requests = _open(browser, path)
    for sel in (
        "canvas#domain",
        "input#time-slider",
        "button#play",
        "select#speed",
        "#time-readout",
        "svg#chart-phi",
        "svg#chart-coverage",
        "line#cursor-phi",
        "line#cursor-coverage",
    ):
        assert page.locator(sel).count() == 1, sel
    for layer in ("density", "obstacles", "trails", "agents", "coverage"):
        assert page.locator(f"input#layer-{layer}").is_checked(), layer
    frames = page.evaluate("window.ergocoverView.frames")
    assert frames > 10
    end = page.evaluate("window.ergocoverView.agentPixels()")
    assert len(end) == 3
    # moving the slider to the start moves the agents, the readout and the cursors
    cursor_end = page.get_attribute("line#cursor-phi", "x1")
    page.locator("input#time-slider").fill("0")
    start = page.evaluate("window.ergocoverView.agentPixels()")
    assert page.evaluate("window.ergocoverView.frame()") == 0
    moved = [abs(a[0] - b[0]) + abs(a[1] - b[1]) for a, b in zip(start, end)]
    assert min(moved) > 1.0, moved
    assert page.inner_text("#time-readout").startswith("t = 0.000 s")
    assert float(page.get_attribute("line#cursor-phi", "x1")) < float(cursor_end)
    pixels_a = page.evaluate("document.getElementById('domain').toDataURL()")
    page.locator("input#time-slider").fill(str(frames // 2))
    mid = page.evaluate("window.ergocoverView.agentPixels()")
    assert mid != start
    assert page.evaluate("document.getElementById('domain').toDataURL()") != pixels_a
    # a layer toggle redraws the canvas
    before = page.evaluate("document.getElementById('domain').toDataURL()")
    page.uncheck("input#layer-trails")
    assert page.evaluate("document.getElementById('domain').toDataURL()") != before
    page.check("input#layer-trails")
    # clicking a chart sets the time
    page.locator("svg#chart-coverage").scroll_into_view_if_needed()
    box = page.locator("svg#chart-coverage").bounding_box()
    page.mouse.click(box["x"] + 60, box["y"] + box["height"] / 2)
    assert page.evaluate("window.ergocoverView.frame()") < frames // 4
    # play advances time, pause stops it
    page.click("button#play")
    assert page.evaluate("window.ergocoverView.playing()")
    target = frames // 4 + 2
    page.wait_for_function(f"window.ergocoverView.frame() > {target}", timeout=10_000)
    page.click("button#play")
    assert not page.evaluate("window.ergocoverView.playing()")
    assert page.inner_text("button#play") == "Play"
    assert errors == []
    assert all(u.startswith("file://") for u in requests), requests


def test_view_of_moving_obstacles_moves_them(browser: Any, tmp_path: Path) -> None:
    from ergocover.api import prepare
    from ergocover.sim.engine import simulate
    from ergocover.sim.results import save_result

    problem = prepare(
        "dynamic-random", ["simulation.duration=0.3", "basis.modes=10", "target.resolution=20"]
    )
    save_result(simulate(problem), tmp_path / "run")
    path = write_view(tmp_path / "run")
    page, errors, _ = _open(browser, path)
    moving = page.evaluate("JSON.parse(document.getElementById('run-data').textContent).obstacles")
    assert moving["moving"] is True and len(moving["centers"]) > 10
    assert moving["centers"][0] != moving["centers"][-1]
    assert errors == []


@pytest.mark.parametrize(
    ("name", "overrides"),
    [
        ("map-office", ["simulation.duration=2", "simulation.record_every=10"]),
        ("shapes-mixed", ["simulation.duration=0.2", "basis.modes=10"]),
    ],
)
def test_view_draws_shapes_and_maps_in_the_page_frame(
    browser: Any, tmp_path: Path, name: str, overrides: list[str]
) -> None:
    """Shapes are drawn as their outlines and a map's blocked cells as an image, in the frame
    of the page's box (a map run's positions shifted back by its origin)."""
    from ergocover.api import run
    from ergocover.sim.results import save_result

    res = run(name, overrides)
    save_result(res, tmp_path / "run")
    path = write_view(tmp_path / "run")
    page, errors, requests = _open(browser, path)
    data = page.evaluate("JSON.parse(document.getElementById('run-data').textContent)")
    upper = np.asarray(data["upper"])
    pos = np.asarray(data["positions"], dtype=float)
    assert np.all(pos >= 0.0) and np.all(pos <= upper)
    shapes = data["shapes"]
    assert shapes is not None
    if name == "map-office":
        blocked = np.asarray(shapes["blocked"]["values"])
        assert blocked.shape == (400, 300) and 0.01 < blocked.mean() < 0.5
        assert shapes["blocked"]["lower"] == [0.0, 0.0]
    else:
        assert len(shapes["faces"]) == 6 and shapes["blocked"] is None  # six shapes, a circle
        faces = np.concatenate([np.asarray(f) for f in shapes["faces"]])
        assert np.all(faces >= 0.0) and np.all(faces <= upper)
    # what the canvas shows: grey pixels where the shapes are, with the layer on, none off
    grey = (
        "(() => { const c = document.getElementById('domain').getContext('2d');"
        " const d = c.getImageData(0, 0, 560, 560).data; let n = 0;"
        " for (let k = 0; k < d.length; k += 4) {"
        "   if (Math.abs(d[k] - d[k+1]) < 8 && Math.abs(d[k+1] - d[k+2]) < 8 && d[k] < 180"
        "       && d[k] > 60) n++; } return n; })()"
    )
    with_shapes = page.evaluate(grey)
    page.locator("#layer-obstacles").uncheck()
    without = page.evaluate(grey)
    assert with_shapes > 2000 and without < with_shapes / 4
    assert errors == [] and all(r.startswith("file:") for r in requests)


def test_the_box_of_a_violin_marks_the_tables_quartiles_on_a_log_axis() -> None:
    import re

    from ergocover.viz._svg import Axes

    values = [1e-4, 1e-3, 1e-2, 1e-1]  # an even count: the median is between the middle two
    ax = Axes(xlim=(0.0, 1.0), ylim=(1e-5, 1.0), ylog=True)
    ax.violin(0.5, values, "C0", "ergodic")
    svg = "".join(ax.parts)
    median = float(re.search(r'data-median="([^"]+)"', svg).group(1))  # type: ignore[union-attr]
    assert median == pytest.approx(float(np.median(values)))  # 0.0055, not the geometric 3.2e-3
    assert "median 5.50e-03, IQR 7.75e-04 to 0.0325, n = 4" in svg  # np.percentile's


def test_view_of_a_partial_run_says_partial(browser: Any, tmp_path: Path) -> None:
    from test_view import partial_run

    from ergocover.sim.results import save_result

    save_result(partial_run(), tmp_path / "run")
    page, errors, _ = _open(browser, write_view(tmp_path / "run"))
    banner = page.locator("#partial")
    assert banner.is_visible()
    assert banner.inner_text().startswith("PARTIAL RUN: 300 of 1000 steps (stopped at t = 0.3)")
    assert banner.evaluate("e => getComputedStyle(e).backgroundColor") == "rgb(192, 0, 0)"
    box = banner.bounding_box()
    assert box["y"] < page.locator("canvas#domain").bounding_box()["y"]  # above the domain
    assert "PARTIAL RUN" in page.title()
    assert errors == []


def test_view_of_a_3d_run_tints_the_seen_share_and_sizes_agents(
    browser: Any, tmp_path: Path
) -> None:
    """The page's tint of a 3-D run is each column's seen share (as the payload says), and the
    agents' disks follow their keep-out (0.02 across at 548 px per unit is 11 px: drawn at the
    largest size, 9 px)."""
    import ergocover
    from ergocover.sim.results import save_result

    res = ergocover.run("quadrotor-3d", overrides=["simulation.duration=0.3", NUMPY])
    save_result(res, tmp_path / "run")
    page, errors, _ = _open(browser, write_view(tmp_path / "run"))
    data = page.evaluate("JSON.parse(document.getElementById('run-data').textContent)")
    cov = data["coverage_grid"]
    frames = np.asarray(cov["first_frame"])
    last = len(data["t"]) - 1
    shown = ((frames >= 0) & (frames <= last)).sum(axis=2) / cov["levels"]
    for i, j in ((10, 10), (32, 20), (50, 60), *np.argwhere(shown > 0)[:3].tolist()):
        got = page.evaluate(f"window.ergocoverView.seenShare({i}, {j}, {last})")
        assert got == pytest.approx(shown[i, j]), (i, j)
    assert page.evaluate("window.ergocoverView.agentRadius") == pytest.approx(4.5)
    assert errors == []


@pytest.mark.parametrize(("keep", "radius"), [(0.0, 4.5), (0.004, 1.5), (0.01, 2.74), (0.1, 4.5)])
def test_view_agent_disks_follow_the_keep_out(
    browser: Any, tmp_path: Path, keep: float, radius: float
) -> None:
    from dataclasses import replace

    from test_animation import synthetic

    from ergocover.sim.results import save_result

    res = synthetic()
    save_result(replace(res, summary=replace(res.summary, agent_keepout=keep)), tmp_path / "r")
    page, errors, _ = _open(browser, write_view(tmp_path / "r"))
    assert page.evaluate("window.ergocoverView.agentRadius") == pytest.approx(radius)
    assert errors == []


def test_report_names_engines_shows_few_runs_as_points_and_the_safety_layer(
    browser: Any, tmp_path: Path
) -> None:
    """A constructed table of 3 runs per method (ours on numba, the peers on numpy, coverage
    just below 1): what the page shows, as a reader sees it."""
    from test_report import MIXED, sweep_folder

    page, errors, _ = _open(browser, write_report(sweep_folder(tmp_path / "s", MIXED)))
    head = page.locator("#summary-table thead th").all_inner_texts()
    engine = head.index("engine")
    assert head[engine + 1] == "time per step (us)"
    rows = page.locator("#summary-table tbody tr")
    cells = [rows.nth(i).locator("td").all_inner_texts() for i in range(rows.count())]
    assert [(c[0], c[engine]) for c in cells] == list(MIXED.items())
    coverage = head.index("coverage at T")
    assert all(not c[coverage].startswith("1 ") for c in cells)
    points = page.locator("svg#fig-phi-final circle.point")
    assert points.count() == 9 and page.locator("svg#fig-phi-final polygon.violin").count() == 0
    assert all(points.nth(i).is_visible() for i in range(points.count()))
    notes = page.locator(
        "svg#fig-time-per-step-us text.category-note"
    ).all_text_contents()  # SVG text has no innerText
    assert notes == list(MIXED.values())
    assert page.locator("#engine-note").is_visible()
    peer = page.locator("#peer-note")
    assert peer.is_visible() and "safety layer" in peer.inner_text()
    assert errors == []
