"""Animations (MP4 through imageio-ffmpeg, GIF through Pillow) and moving-obstacle snapshots."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import imageio.v2 as imageio
import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.patches import Circle
from PIL import Image
from PIL.GifImagePlugin import GifImageFile

import ergocover
from ergocover.core.errors import ErgocoverError
from ergocover.sim.results import Result, save_result
from ergocover.sim.summary import Summary
from ergocover.viz.animation import (
    AnimationError,
    _Scene,
    animate_folder,
    frame_indices,
    render_animation,
)
from ergocover.viz.figures import draw_snapshot

CLI = [sys.executable, "-m", "ergocover"]
SCENARIO_2D = "domain:\n  lengths: [1.0, 1.0]\n"


def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*CLI, *args], cwd=cwd, capture_output=True, text=True, timeout=300, check=False
    )


def mp4_frames(path: Path) -> tuple[int, tuple[int, int], dict[str, object]]:
    reader = imageio.get_reader(path, format="FFMPEG")
    with reader:  # (``as`` would type it as the base class, without these methods)
        meta = reader.get_meta_data()
        n = reader.count_frames()  # type: ignore[attr-defined]  # FFMPEG reader only, no stub
        first = reader.get_data(0)
    return n, (first.shape[1], first.shape[0]), meta


def overlaps(a: object, b: object, canvas: object) -> bool:
    """Whether the drawn extents (with tick labels) of artists ``a`` and ``b`` intersect."""
    renderer = canvas.get_renderer()  # type: ignore[attr-defined]
    box_a = a.get_tightbbox(renderer)  # type: ignore[attr-defined]
    box_b = b.get_window_extent(renderer)  # type: ignore[attr-defined]
    return bool(box_a.overlaps(box_b))


@pytest.fixture(scope="module")
def short_run() -> Result:
    return ergocover.run("paper-fig3", overrides=["simulation.duration=0.2"])


def synthetic(ndim: int = 2) -> Result:
    """Three agents on circles, one moving and one static obstacle; agent 1 fails at t = 0.5,
    agent 2 joins at t = 0.3 (its positions are NaN before)."""
    t = np.linspace(0.0, 1.0, 101)
    s1, n = len(t), 3
    pos = np.zeros((s1, n, ndim))
    for j in range(n):
        ang = 2 * np.pi * t + 2 * np.pi * j / n
        pos[:, j, 0] = 0.5 + 0.3 * np.cos(ang)
        pos[:, j, 1] = 0.5 + 0.3 * np.sin(ang)
    if ndim == 3:
        pos[:, :, 2] = 0.5
    active = np.ones((s1, n), dtype=bool)
    active[t >= 0.5, 1] = False
    active[t < 0.3, 2] = False
    pos[t < 0.3, 2] = np.nan
    centers = np.zeros((s1, 2, ndim))
    centers[:, 0, 0] = 0.2 + 0.6 * t  # moving along x
    centers[:, 0, 1] = 0.2
    centers[:, 1, :] = 0.8  # static
    phi = np.r_[np.nan, 0.5 / (1 + 20 * t[1:])]
    lengths = "[1.0, 1.0, 1.0]" if ndim == 3 else "[1.0, 1.0]"
    return Result(
        t=t,
        positions=pos,
        controls=np.zeros((s1 - 1, n, ndim)),
        phi=phi,
        obstacle_centers=centers,
        obstacle_radii=np.array([0.05, 0.08]),
        clearance=np.full(s1, 0.1),
        agent_active=active,
        density_grid=np.ones((20,) * ndim),
        summary=Summary(scenario=f"synthetic-{ndim}d"),
        scenario_yaml=f"domain:\n  lengths: {lengths}\n",
    )


def test_frame_rule() -> None:
    t = np.linspace(0.0, 5.0, 5001)
    idx = frame_indices(t, 20, 10.0)
    assert len(idx) == 200 and idx[0] == 0 and idx[-1] == 5000
    assert np.all(np.diff(idx) > 0)
    np.testing.assert_allclose(np.diff(t[idx]), 5.0 / 199, atol=1e-3)
    # fewer records than frames: one frame per record
    assert list(frame_indices(np.linspace(0, 1, 11), 20, 10.0)) == list(range(11))
    assert list(frame_indices(np.array([0.0]), 20, 1.0)) == [0]


def test_mp4_and_gif_read_back(short_run: Result, tmp_path: Path) -> None:
    info = render_animation(short_run, tmp_path, fps=10, duration=2.0, fmt="mp4")
    assert info.path == tmp_path / "animation.mp4"
    assert (info.frames, info.width, info.height) == (20, 640, 640)
    assert info.bytes == info.path.stat().st_size > 0 and info.seconds > 0
    n, size, meta = mp4_frames(info.path)
    assert n == 20 and size == (640, 640)
    assert meta["codec"] == "h264" and str(meta["pix_fmt"]).startswith("yuv420p")
    assert meta["fps"] == 10.0

    gif = render_animation(short_run, tmp_path / "a.gif", fps=5, duration=3.0, size=322)
    assert (gif.frames, gif.width, gif.height) == (15, 322, 322)
    with Image.open(gif.path) as im:
        assert im.format == "GIF" and isinstance(im, GifImageFile)
        assert im.n_frames == 15 and im.size == (322, 322)
        assert im.info["duration"] == 200
    # odd sizes are made even (yuv420p)
    odd = render_animation(short_run, tmp_path / "odd.mp4", fps=4, duration=1, size=333)
    assert odd.width % 2 == 0 and odd.height % 2 == 0
    assert mp4_frames(odd.path)[:2] == (4, (odd.width, odd.height))
    assert not list(tmp_path.glob(".*"))  # no temporary files left behind


def test_gif_fallback_without_video_extra(
    short_run: Result, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    monkeypatch.setitem(sys.modules, "imageio", None)  # the GIF path needs neither
    info = render_animation(short_run, tmp_path, fps=10, duration=1.0)
    assert info.path == tmp_path / "animation.gif"
    with Image.open(info.path) as im:
        assert isinstance(im, GifImageFile) and im.n_frames == 10 and im.size == (640, 640)
    with pytest.raises(AnimationError, match=r"pip install ergocover\[video\]"):
        render_animation(short_run, tmp_path, fmt="mp4")
    with pytest.raises(AnimationError, match="--format gif"):
        render_animation(short_run, tmp_path / "x.mp4")


def test_bad_settings(short_run: Result, tmp_path: Path) -> None:
    for kwargs in ({"fps": 0}, {"fps": -1}, {"duration": 0.0}, {"trail": -1.0}, {"fmt": "avi"}):
        with pytest.raises(ErgocoverError):
            render_animation(short_run, tmp_path, **kwargs)
    with pytest.raises(ErgocoverError, match="does not match"):
        render_animation(short_run, tmp_path / "a.gif", fmt="mp4")
    with pytest.raises(ErgocoverError, match=r"no result\.npz"):
        animate_folder(tmp_path)
    assert not list(tmp_path.iterdir())


def test_moving_obstacles_and_agent_events(tmp_path: Path) -> None:
    res = synthetic()
    active = res.agent_active
    assert active is not None
    scene = _Scene(res, trail=0.2, size=400)
    assert not scene.ax.images and scene.colorbar is None  # a uniform target is not drawn
    # the phi(t) panel is beside the domain, so it cannot hide the obstacle at (0.8, 0.8)
    assert not overlaps(scene.inset, scene.ax, scene.canvas)
    for i in (0, 20, 40, 70, 100):
        scene.update(i)
        frame = scene.render()
        assert frame.shape == (400, 400, 3) and frame.dtype == np.uint8
        for m, c in enumerate(scene.circles):
            np.testing.assert_allclose(c.center, res.obstacle_centers[i, m, :2])
        face = scene.agents.get_facecolors()
        edge = scene.agents.get_edgecolors()
        assert face[0, 3] == 1.0  # always active
        assert (face[1, 3] == 1.0) == bool(active[i, 1])  # failed: hollow...
        if not active[i, 1]:
            assert edge[1, 3] == 1.0 and np.allclose(edge[1, :3], 0.5)  # ...and grey
        if not active[i, 2]:  # not yet joined: hidden
            assert face[2, 3] == 0.0 and edge[2, 3] == 0.0
        segs = scene.trails.get_segments()
        alphas = scene.trails.get_colors()[:, 3]
        if i > 0:
            assert len(segs) == len(alphas) > 0
            assert 0.0 <= alphas.min() < alphas.max() <= 0.9  # fading with age
        assert scene.stamp.get_text() == f"t = {res.t[i]:.3f} s"
        x = np.asarray(scene.phi_line.get_data()[0])
        assert len(x) == i and (i == 0 or x[-1] == res.t[i])
    # the frames differ as the obstacle moves
    scene.update(10)
    a = scene.render().copy()
    scene.update(90)
    assert np.any(a != scene.render())
    info = render_animation(res, tmp_path, fps=10, duration=1.5, fmt="gif", size=256)
    with Image.open(info.path) as im:
        assert isinstance(im, GifImageFile) and im.n_frames == 15 and im.size == (256, 256)


def test_3d_result_is_projected(tmp_path: Path) -> None:
    res = synthetic(ndim=3)
    scene = _Scene(res, trail=0.3, size=300)
    assert len(scene.ax.images) == 0  # no density background in 3-D
    assert "x-y projection" in scene.ax.get_title()
    save_result(res, tmp_path / "r3")
    info = animate_folder(tmp_path / "r3", fps=8, duration=1.0, fmt="mp4")
    assert mp4_frames(info.path)[:2] == (8, (640, 640))


def test_snapshot_of_moving_obstacles() -> None:
    res = synthetic()
    for index in (0, 60, 100):
        fig, ax = plt.subplots()
        draw_snapshot(ax, res, index)
        circles = [p for p in ax.patches if isinstance(p, Circle)]
        assert len(circles) == 2
        for m, c in enumerate(circles):
            np.testing.assert_allclose(c.center, res.obstacle_centers[index, m, :2])
        faint = [ln for ln in ax.lines if (ln.get_alpha() or 1.0) < 0.5]
        if index == 0:
            assert not faint  # no past yet
        else:
            assert len(faint) == 1  # one faint path: the moving obstacle only
            x, y = map(np.asarray, faint[0].get_data())
            np.testing.assert_allclose(x, res.obstacle_centers[: index + 1, 0, 0])
            np.testing.assert_allclose(y, res.obstacle_centers[: index + 1, 0, 1])
        assert len(ax.lines) - len(faint) == 3  # one trajectory per agent
        plt.close(fig)


@pytest.mark.long
def test_cli_animate_and_run_animate(tmp_path: Path) -> None:
    r = run_cli(
        "run", "paper-fig3", "--set", "simulation.duration=0.2", "--animate", "-q", cwd=tmp_path
    )
    assert r.returncode == 0, r.stderr
    out = tmp_path / "out" / "paper-fig3"
    n, size, _ = mp4_frames(out / "animation.mp4")
    assert n == 200 and size == (640, 640)
    for name in ("result.npz", "snapshots.png", "metric.png"):
        assert (out / name).exists()

    r = run_cli(
        "animate", str(out), "--fps", "5", "--duration", "2", "--format", "gif",
        "--out", "clip.gif", cwd=tmp_path,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "clip.gif: 10 frames 640x640" in r.stdout and len(r.stdout.splitlines()) == 1
    with Image.open(tmp_path / "clip.gif") as im:
        assert isinstance(im, GifImageFile) and im.n_frames == 10

    (tmp_path / "empty").mkdir()
    for args in (["animate", "empty"], ["animate", str(out), "--fps", "0"]):
        r = run_cli(*args, cwd=tmp_path)
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        assert r.stderr.startswith("error: ") and "Traceback" not in r.stderr


def test_import_does_not_need_matplotlib() -> None:
    code = (
        "import sys, ergocover, ergocover.viz.animation; "
        "assert 'matplotlib' not in sys.modules and 'PIL' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
